"""DDPG (Lillicrap et al. 2016): a deterministic actor and a Q critic, both with Polyak targets.

Every update steps all `num_envs` envs once — uniformly random actions for the first
`learning_starts` transitions, then the actor's action plus Gaussian (or Ornstein-Uhlenbeck)
noise scaled to the action bounds — stores the transitions, and takes `gradient_steps` steps of
critic (TD to r + gamma (1 - terminated) Q'(s', mu'(s'))) and actor (-Q(s, mu(s))) learning,
each followed by Polyak updates of both targets. Deviations from the paper: no batch norm;
Gaussian noise by default (OU optional); the final obs is used to bootstrap on truncation;
`n_step` > 1 sums n rewards of one env before bootstrapping (stopping where its episode ended).
With `normalize_obs`, actor and critic see observations standardised by running statistics
(folded in from every rollout, kept in the state and in the policy params); the replay keeps the
raw observations, standardised when sampled by the statistics of that moment (as Brax's SAC).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl import losses, replay
from jaxrl.agents import off_policy
from jaxrl.agents.common import (
    apply_gradients,
    obs_norm_apply,
    obs_norm_init,
    optimizer_fn,
    replay_batch,
    replay_plan,
)
from jaxrl.algorithm import Algorithm, field, hyperparams, make_algorithm
from jaxrl.networks import DeterministicActor
from jaxrl.rollout import EnvCarry, episode_metrics, vec_env_for

NOISES = ("gaussian", "ou")


@dataclasses.dataclass(frozen=True)
class DDPGConfig(off_policy.OffPolicyConfig):
    noise: str = field("gaussian", "exploration noise: gaussian or ou")
    exploration_noise: float = field(0.1, "noise std as a fraction of the half action range "
                                     "(per_env_noise: the largest)", low=0.0)
    per_env_noise: bool = field(False, "each env its own noise std, drawn uniformly from "
                                "[exploration_noise_min, exploration_noise] at the start and "
                                "at each of its episode ends (FastTD3)")
    exploration_noise_min: float = field(0.001, "the smallest per-env noise std", low=0.0)
    ou_theta: float = field(0.15, "OU mean reversion (noise=ou)")
    # TD3's three changes (Fujimoto et al. 2018; jaxrl/agents/td3.py turns them on):
    twin_critics: bool = field(False, "two critics; targets take their minimum (TD3)")
    policy_delay: int = field(1, "critic steps per actor and target update (TD3: 2)")
    target_noise: float = field(0.0, "std of the target action's smoothing noise, fraction of "
                                "the half range (TD3: 0.2)", low=0.0)
    target_noise_clip: float = field(0.5, "clip of the smoothing noise, fraction of the half range")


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
    obs_norm: dict | None = None  # running observation statistics (normalize_obs)
    noise_scale: jax.Array | None = None  # [num_envs, 1] each env's noise std (per_env_noise)


# TD3's grouped delayed update (see `make`); off only for the test that compares it with the
# masked one.
GROUP_DELAYED = True


def actor_loss(actor, critics: off_policy.Critics, actor_params, critic_params, obs):
    loss = -jnp.mean(critics.first(critic_params, obs, actor.apply(actor_params, obs)))
    return loss, {"actor_loss": loss}


def make(env, env_params, config: DDPGConfig = DDPGConfig(), total_steps: int | None = None
         ) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    if vec_env.discrete:
        raise ValueError("ddpg needs a continuous action space")
    if config.noise not in NOISES:
        raise ValueError(f"unknown noise {config.noise!r}; choose gaussian or ou")
    off_policy.check_config(config)
    if config.per_env_noise and config.exploration_noise_min > config.exploration_noise:
        raise ValueError("exploration_noise_min must not exceed exploration_noise")
    space = vec_env.action_space
    low, high = space.low, space.high
    half_range = (high - low) / 2.0
    actor = DeterministicActor(vec_env.action_dim, tuple(low.tolist()), tuple(high.tolist()),
                               tuple(config.hidden), config.activation)
    critics = off_policy.critics_for(config, config.twin_critics)
    if config.policy_delay < 1:
        raise ValueError(f"policy_delay must be at least 1, got {config.policy_delay}")
    plan = replay_plan(config)

    tx = optimizer_fn(config, "adam")

    def norm(stats, obs):  # identity unless normalize_obs
        return obs_norm_apply(stats, obs) if config.normalize_obs else obs

    def policy_params(state):
        if config.normalize_obs:  # the statistics travel with the actor (evaluation, export)
            return {"actor": state.actor, "obs_norm": state.obs_norm}
        return state.actor

    def act(params, obs, key, greedy=False):
        if config.normalize_obs:
            params, obs = params["actor"], norm(params["obs_norm"], obs)
        a = actor.apply(params, obs)
        if greedy:
            return a
        noise = config.exploration_noise * half_range * jax.random.normal(key, a.shape)
        return jnp.clip(a + noise, low, high)

    def noise_scales(key, hp):  # [num_envs, 1]: per_env_noise's draw, else None
        if not config.per_env_noise:
            return None
        return jax.random.uniform(key, (config.num_envs, 1), minval=hp["exploration_noise_min"],
                                  maxval=hp["exploration_noise"])

    def init(key, hp=None):
        hp = hyperparams(config) if hp is None else hp
        k_a, k_c, k_env, key = jax.random.split(key, 4)
        k_noise = jax.random.fold_in(k_env, 1)
        obs, env_state = vec_env.reset(k_env)
        a_params = actor.init(k_a, obs[0])
        c_params = critics.init(k_c, obs[0], jnp.zeros(vec_env.action_dim))
        example = replay.transition_item(obs[0], jnp.zeros(vec_env.action_dim),
                                         done=plan.store_done)
        return DDPGState(
            a_params, c_params, a_params, c_params, tx(hp).init(a_params), tx(hp).init(c_params),
            replay.init(example, plan.capacity), EnvCarry(env_state, obs),
            jnp.zeros((config.num_envs, vec_env.action_dim)), key, hp, jnp.int32(0),
            obs_norm_init(vec_env.obs_shape) if config.normalize_obs else None,
            noise_scales(k_noise, hp),
        )

    def target_action(params, next_obs, key, hp):
        a = actor.apply(params, next_obs)
        if config.target_noise <= 0:  # DDPG (the config decides the structure, hp the values)
            return a
        clip = hp["target_noise_clip"] * half_range
        noise = jnp.clip(hp["target_noise"] * half_range * jax.random.normal(key, a.shape),
                         -clip, clip)
        return jnp.clip(a + noise, low, high)

    def learn(state: DDPGState, xs, move=None):
        """One critic step, and the actor's and the targets' (all with `move` True; none with
        False; None: at steps that are multiples of policy_delay, masked at run time)."""
        key, step = xs
        hp = state.hp
        k_batch, k_target = jax.random.split(key) if config.target_noise > 0 else (key, key)
        batch = replay_batch(state.buffer, k_batch, config.batch_size, config.n_step,
                             config.num_envs, hp["gamma"])
        batch = {**batch, "obs": norm(state.obs_norm, batch["obs"]),
                 "next_obs": norm(state.obs_norm, batch["next_obs"])}
        next_action = target_action(state.actor_target, batch["next_obs"], k_target, hp)
        target = critics.target(critics.apply(state.critic_target, batch["next_obs"], next_action),
                                batch["reward"], batch["discount"])
        c_grads, c_metrics = jax.grad(critics.loss, has_aux=True)(state.critic, batch, target)
        critic_params, critic_opt = apply_gradients(
            tx(hp), c_grads, state.critic_opt, state.critic, hp["critic_lr"]
        )
        if move is False:  # TD3 between its delayed steps: the critic alone
            return state.replace(critic=critic_params, critic_opt=critic_opt), c_metrics
        a_grads, a_metrics = jax.grad(actor_loss, argnums=2, has_aux=True)(
            actor, critics, state.actor, critic_params, batch["obs"]
        )
        actor_params, actor_opt = apply_gradients(
            tx(hp), a_grads, state.actor_opt, state.actor, hp["actor_lr"]
        )
        new = dict(
            actor=actor_params, actor_opt=actor_opt,
            actor_target=losses.polyak(state.actor_target, actor_params, hp["tau"]),
            critic_target=losses.polyak(state.critic_target, critic_params, hp["tau"]),
        )
        if config.policy_delay > 1 and move is None:  # TD3: the actor and targets move
            move = step % config.policy_delay == 0    # every d-th step
            new = {k: jax.tree.map(lambda a, b: jnp.where(move, a, b), v, getattr(state, k))
                   for k, v in new.items()}
        state = state.replace(critic=critic_params, critic_opt=critic_opt, **new)
        return state, {**c_metrics, **a_metrics}

    # TD3 with gradient_steps a multiple of policy_delay d: the scan runs over groups of d
    # steps whose first moves the actor and the targets and whose others the critic alone: the
    # states of masking every step's actor update, up to XLA's last-bit rounding
    # (tests/test_td3.py), without computing the d - 1 moves in d that the mask throws away.
    delay = config.policy_delay
    group = delay if delay > 1 and GROUP_DELAYED and config.gradient_steps % delay == 0 else 1

    def learn_group(state: DDPGState, xs):
        keys, steps = xs
        ms = []
        for j in range(group):
            state, m = learn(state, (keys[j], steps[j]), move=j == 0)
            ms.append(m)
        # The critics' metrics over every step, the actor's over the step it moved.
        critic_keys = ms[1].keys()
        return state, {**{k: jnp.stack([m[k] for m in ms]) for k in critic_keys},
                       **{k: v for k, v in ms[0].items() if k not in critic_keys}}

    learn_fn = learn if group == 1 else learn_group

    def update(state: DDPGState):
        hp = state.hp
        key, k_noise, k_roll, k_learn = jax.random.split(state.key, 4)
        eps = jax.random.normal(k_noise, state.noise.shape)
        scale = state.noise_scale if config.per_env_noise else hp["exploration_noise"]
        if config.noise == "ou":  # dx = -theta x + sigma dW (dt = 1)
            noise = state.noise - hp["ou_theta"] * state.noise + scale * eps
        else:
            noise = scale * eps
        warm = state.buffer.size < plan.learning_starts

        def policy(k, obs):
            a = actor.apply(state.actor, norm(state.obs_norm, obs))
            a = jnp.clip(a + noise * half_range, low, high)
            a = jnp.where(warm, vec_env.sample_actions(k), a)
            return a, jnp.zeros(obs.shape[0])

        state, traj = off_policy.collect(state, vec_env, policy, k_roll, plan.store_done,
                                         config.normalize_obs)
        # OU noise restarts with each episode; a per-env noise std is drawn anew.
        done = (traj.terminated[0] | traj.truncated[0])[:, None]
        state = state.replace(key=key, noise=jnp.where(done, 0.0, noise))
        if config.per_env_noise:
            fresh = noise_scales(jax.random.fold_in(k_noise, 1), hp)
            state = state.replace(noise_scale=jnp.where(done, fresh, scale))
        state, metrics = off_policy.learn_steps(state, learn_fn, k_learn, config.gradient_steps,
                                                plan.learning_starts,
                                                config.unroll_gradient_steps, group)
        metrics.update(episode_metrics(traj))
        return state.replace(updates=state.updates + 1), metrics

    return make_algorithm("ddpg", config, vec_env, init=init, update=update, act=act,
                          policy_params=policy_params, steps_per_update=config.num_envs)
