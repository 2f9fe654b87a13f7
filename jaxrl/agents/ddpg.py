"""DDPG (Lillicrap et al. 2016): a deterministic actor and a Q critic, both with Polyak targets.

Every update steps all `num_envs` envs once — uniformly random actions for the first
`learning_starts` transitions, then the actor's action plus Gaussian (or Ornstein-Uhlenbeck)
noise scaled to the action bounds — stores the transitions, and takes `gradient_steps` steps of
critic (TD to r + gamma (1 - terminated) Q'(s', mu'(s'))) and actor (-Q(s, mu(s))) learning,
each followed by Polyak updates of both targets. Deviations from the paper: no batch norm;
Gaussian noise by default (OU optional); the final obs is used to bootstrap on truncation.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl import losses, replay
from jaxrl.agents.common import Algorithm, apply_gradients, field, hyperparams, make_optimizer
from jaxrl.networks import DeterministicActor, QCritic
from jaxrl.rollout import EnvCarry, VecEnv, episode_metrics, rollout

NOISES = ("gaussian", "ou")


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    num_envs: int = field(4, "parallel environments (each update steps every one once)")
    buffer_size: int = field(100_000, "replay capacity (transitions)")
    batch_size: int = field(256, "minibatch size")
    learning_starts: int = field(2_000, "random-action transitions before learning starts")
    gradient_steps: int = field(1, "critic + actor steps per update")
    hidden: tuple[int, ...] = field((256, 256), "hidden layer widths of actor and critic")
    activation: str = field("relu", "activation: tanh, relu, elu, gelu or silu")
    noise: str = field("gaussian", "exploration noise: gaussian or ou")
    actor_lr: float = field(1e-3, "actor learning rate")
    critic_lr: float = field(1e-3, "critic learning rate")
    gamma: float = field(0.99, "discount factor")
    tau: float = field(0.005, "Polyak coefficient of the target networks")
    exploration_noise: float = field(0.1, "noise std as a fraction of the half action range")
    ou_theta: float = field(0.15, "OU mean reversion (noise=ou)")
    max_grad_norm: float = field(10.0, "global gradient-norm clip")


@struct.dataclass
class DDPGState:
    actor: dict
    critic: dict
    actor_target: dict
    critic_target: dict
    actor_opt: object
    critic_opt: object
    buffer: replay.ReplayState
    env: EnvCarry
    noise: jax.Array  # [num_envs, action_dim] OU state
    key: jax.Array
    hp: dict
    updates: jax.Array


def critic_loss(critic, critic_params, batch, target_q):
    q = critic.apply(critic_params, batch["obs"], batch["action"])
    loss = losses.value_loss(q, target_q)
    return loss, {"critic_loss": loss, "q_mean": jnp.mean(q)}


def actor_loss(actor, critic, actor_params, critic_params, obs):
    loss = -jnp.mean(critic.apply(critic_params, obs, actor.apply(actor_params, obs)))
    return loss, {"actor_loss": loss}


def make(env, env_params, config: DDPGConfig = DDPGConfig(), total_steps: int | None = None
         ) -> Algorithm:
    vec_env = VecEnv(env, env_params, config.num_envs)
    if vec_env.discrete:
        raise ValueError("ddpg needs a continuous action space")
    if config.noise not in NOISES:
        raise ValueError(f"unknown noise {config.noise!r}; choose gaussian or ou")
    if config.batch_size > config.buffer_size or config.num_envs > config.buffer_size:
        raise ValueError("buffer_size must be at least batch_size and num_envs")
    space = vec_env.action_space
    low, high = space.low, space.high
    half_range = (high - low) / 2.0
    actor = DeterministicActor(vec_env.action_dim, tuple(low.tolist()), tuple(high.tolist()),
                               tuple(config.hidden), config.activation)
    critic = QCritic(tuple(config.hidden), config.activation)

    def tx(hp):
        return make_optimizer("adam", hp["max_grad_norm"])

    def act(params, obs, key, greedy=False):
        a = actor.apply(params, obs)
        if greedy:
            return a
        noise = config.exploration_noise * half_range * jax.random.normal(key, a.shape)
        return jnp.clip(a + noise, low, high)

    def init(key, hp=None):
        hp = hyperparams(config) if hp is None else hp
        k_a, k_c, k_env, key = jax.random.split(key, 4)
        obs, env_state = vec_env.reset(k_env)
        a_params = actor.init(k_a, obs[0])
        c_params = critic.init(k_c, obs[0], jnp.zeros(vec_env.action_dim))
        example = replay.transition_item(obs[0], jnp.zeros(vec_env.action_dim))
        return DDPGState(
            a_params, c_params, a_params, c_params, tx(hp).init(a_params), tx(hp).init(c_params),
            replay.init(example, config.buffer_size), EnvCarry(env_state, obs),
            jnp.zeros((config.num_envs, vec_env.action_dim)), key, hp, jnp.int32(0),
        )

    def learn(state: DDPGState, key):
        hp = state.hp
        batch = replay.sample(state.buffer, key, config.batch_size)
        next_action = actor.apply(state.actor_target, batch["next_obs"])
        target_q = batch["reward"] + hp["gamma"] * (1.0 - batch["terminated"]) * critic.apply(
            state.critic_target, batch["next_obs"], next_action
        )
        c_grads, c_metrics = jax.grad(critic_loss, argnums=1, has_aux=True)(
            critic, state.critic, batch, target_q
        )
        critic_params, critic_opt = apply_gradients(
            tx(hp), c_grads, state.critic_opt, state.critic, hp["critic_lr"]
        )
        a_grads, a_metrics = jax.grad(actor_loss, argnums=2, has_aux=True)(
            actor, critic, state.actor, critic_params, batch["obs"]
        )
        actor_params, actor_opt = apply_gradients(
            tx(hp), a_grads, state.actor_opt, state.actor, hp["actor_lr"]
        )
        state = state.replace(
            actor=actor_params, critic=critic_params, actor_opt=actor_opt, critic_opt=critic_opt,
            actor_target=losses.polyak(state.actor_target, actor_params, hp["tau"]),
            critic_target=losses.polyak(state.critic_target, critic_params, hp["tau"]),
        )
        return state, {**c_metrics, **a_metrics}

    def update(state: DDPGState):
        hp = state.hp
        key, k_noise, k_roll, k_learn = jax.random.split(state.key, 4)
        eps = jax.random.normal(k_noise, state.noise.shape)
        if config.noise == "ou":  # dx = -theta x + sigma dW (dt = 1)
            noise = state.noise - hp["ou_theta"] * state.noise + hp["exploration_noise"] * eps
        else:
            noise = hp["exploration_noise"] * eps
        warm = state.buffer.size < config.learning_starts

        def policy(k, obs):
            a = jnp.clip(actor.apply(state.actor, obs) + noise * half_range, low, high)
            a = jnp.where(warm, vec_env.sample_actions(k), a)
            return a, jnp.zeros(obs.shape[0])

        env_carry, traj = rollout(vec_env, policy, state.env, k_roll, 1)
        items = replay.transitions(traj)
        # OU noise restarts with each episode.
        done = (traj.terminated[0] | traj.truncated[0])[:, None]
        state = state.replace(buffer=replay.add(state.buffer, items), env=env_carry, key=key,
                              noise=jnp.where(done, 0.0, noise))

        def train(state):
            state, m = jax.lax.scan(learn, state, jax.random.split(k_learn, config.gradient_steps))
            return state, jax.tree.map(jnp.mean, m)

        def skip(state):
            zero = jnp.float32(0.0)
            return state, {"critic_loss": zero, "q_mean": zero, "actor_loss": zero}

        state, metrics = jax.lax.cond(state.buffer.size >= config.learning_starts, train, skip,
                                      state)
        metrics.update(episode_metrics(traj))
        return state.replace(updates=state.updates + 1), metrics

    return Algorithm(
        name="ddpg",
        config=config,
        init=init,
        update=update,
        act=act,
        policy_params=lambda state: state.actor,
        steps_per_update=config.num_envs,
    )
