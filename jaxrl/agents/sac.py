"""SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"): a tanh-squashed
Gaussian actor, twin Q critics with Polyak targets, and an entropy temperature alpha tuned
automatically toward a target entropy.

Every update steps all `num_envs` envs once (uniformly random actions for the first
`learning_starts` transitions, then samples of the actor), stores the transitions, and takes
`gradient_steps` steps, each of:
- the critics, toward r + discount (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(s');
- the actor, minimising E[alpha log pi(a|s) - min_i Q_i(s, a)] with a reparameterised sample;
- the temperature, minimising -log(alpha) E[log pi(a|s) + target_entropy] (Stable-Baselines3's
  form), where target_entropy = target_entropy_scale * action_dim (SB3's "auto": -1 per dim);
- a Polyak step of the target critics.
Log-probabilities are those of the squashed action in (-1, 1) (as SB3's), the env's action is
its affine image in [low, high]; the critics see the env's action. The replay, n-step targets
(`n_step` > 1 sums n rewards before the soft bootstrap), observation normalisation, the
gradient-step loop and the warm-up are DDPG's (`jaxrl.agents.off_policy`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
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
from jaxrl.networks import SquashedGaussianActor
from jaxrl.rollout import EnvCarry, episode_metrics, vec_env_for


@dataclasses.dataclass(frozen=True)
class SACConfig(off_policy.OffPolicyConfig):
    actor_lr: float = field(3e-4, "actor learning rate", low=0.0, low_open=True)
    critic_lr: float = field(3e-4, "critic learning rate", low=0.0, low_open=True)
    alpha_lr: float = field(3e-4, "temperature learning rate", low=0.0)
    init_alpha: float = field(1.0, "initial entropy temperature", low=0.0, low_open=True)
    autotune: bool = field(True, "tune the temperature toward the target entropy (off: "
                                 "alpha stays init_alpha)")
    target_entropy_scale: float = field(-1.0, "target entropy per action dimension")
    opt_eps: float = field(1e-8, "epsilon of Adam", low=0.0)


@struct.dataclass
class SACState:
    actor: dict
    critic: dict  # twin critics, one stacked pytree [2, ...]
    critic_target: dict
    log_alpha: jax.Array
    actor_opt: object
    critic_opt: object
    alpha_opt: object
    buffer: replay.ReplayState
    env: EnvCarry
    key: jax.Array
    hp: dict
    updates: jax.Array
    obs_norm: dict | None = None


def temperature_loss(log_alpha, log_prob, target_entropy):
    """-log(alpha) E[log pi + target_entropy]: alpha grows while the policy's entropy (-log pi)
    is below the target. No gradient reaches the policy."""
    return -log_alpha * jnp.mean(jax.lax.stop_gradient(log_prob) + target_entropy)


def squashed_action(u, low, high):
    """The env's action for a pre-squash sample u: low + (tanh(u) + 1) (high - low) / 2."""
    return low + (jnp.tanh(u) + 1.0) * (high - low) / 2.0


def sample_action(actor, actor_params, obs, key, low, high):
    """A reparameterised action for the env and its log-prob (that of tanh(u) in (-1, 1))."""
    dist = actor.apply(actor_params, obs)
    u = dist.sample(key)
    return squashed_action(u, low, high), dist.log_prob(u)


def make(env, env_params, config: SACConfig = SACConfig(), total_steps: int | None = None
         ) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    if vec_env.discrete:
        raise ValueError("sac needs a continuous action space")
    off_policy.check_config(config)
    space = vec_env.action_space
    low, high = space.low, space.high
    actor = SquashedGaussianActor(vec_env.action_dim, tuple(config.hidden), config.activation)
    critics = off_policy.critics_for(config, twin=True)
    plan = replay_plan(config)
    tx = optimizer_fn(config, "adam")  # one per network: each clipped by its own norm
    alpha_tx = lambda hp: optax.scale_by_adam(eps=hp["opt_eps"])  # noqa: E731

    def norm(stats, obs):
        return obs_norm_apply(stats, obs) if config.normalize_obs else obs

    def sample(actor_params, obs, key):
        return sample_action(actor, actor_params, obs, key, low, high)

    def policy_params(state):
        if config.normalize_obs:
            return {"actor": state.actor, "obs_norm": state.obs_norm}
        return state.actor

    def act(params, obs, key, greedy=False):
        if config.normalize_obs:
            params, obs = params["actor"], norm(params["obs_norm"], obs)
        dist = actor.apply(params, obs)
        return squashed_action(dist.mode() if greedy else dist.sample(key), low, high)

    def init(key, hp=None):
        hp = hyperparams(config) if hp is None else hp
        k_a, k_c, k_env, key = jax.random.split(key, 4)
        obs, env_state = vec_env.reset(k_env)
        a_params = actor.init(k_a, obs[0])
        c_params = critics.init(k_c, obs[0], jnp.zeros(vec_env.action_dim))
        log_alpha = jnp.log(hp["init_alpha"])
        example = replay.transition_item(obs[0], jnp.zeros(vec_env.action_dim),
                                         done=plan.store_done)
        return SACState(
            a_params, c_params, c_params, log_alpha, tx(hp).init(a_params),
            tx(hp).init(c_params), alpha_tx(hp).init(log_alpha),
            replay.init(example, plan.capacity), EnvCarry(env_state, obs), key, hp,
            jnp.int32(0), obs_norm_init(vec_env.obs_shape) if config.normalize_obs else None)

    def actor_loss(actor_params, critic_params, obs, key, alpha):
        action, log_prob = sample(actor_params, obs, key)
        q = jnp.min(critics.all(critic_params, obs, action), axis=0)
        loss = jnp.mean(alpha * log_prob - q)
        return loss, ({"actor_loss": loss, "entropy": -jnp.mean(log_prob)}, log_prob)

    def learn(state: SACState, xs):
        key, _ = xs
        hp = state.hp
        k_batch, k_next, k_pi = jax.random.split(key, 3)
        batch = replay_batch(state.buffer, k_batch, config.batch_size, config.n_step,
                             config.num_envs, hp["gamma"])
        batch = {**batch, "obs": norm(state.obs_norm, batch["obs"]),
                 "next_obs": norm(state.obs_norm, batch["next_obs"])}
        alpha = jnp.exp(state.log_alpha)
        next_action, next_log_prob = sample(state.actor, batch["next_obs"], k_next)
        next_out = critics.apply(state.critic_target, batch["next_obs"], next_action)
        target = critics.target(next_out, batch["reward"], batch["discount"],  # the soft target
                                bonus=-alpha * next_log_prob)
        c_grads, c_metrics = jax.grad(critics.loss, has_aux=True)(state.critic, batch, target)
        critic_params, critic_opt = apply_gradients(
            tx(hp), c_grads, state.critic_opt, state.critic, hp["critic_lr"])
        a_grads, (a_metrics, log_prob) = jax.grad(actor_loss, has_aux=True)(
            state.actor, critic_params, batch["obs"], k_pi, alpha)
        actor_params, actor_opt = apply_gradients(
            tx(hp), a_grads, state.actor_opt, state.actor, hp["actor_lr"])
        log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
        if config.autotune:
            target_entropy = hp["target_entropy_scale"] * vec_env.action_dim
            g = jax.grad(temperature_loss)(state.log_alpha, log_prob, target_entropy)
            log_alpha, alpha_opt = apply_gradients(alpha_tx(hp), g, state.alpha_opt,
                                                   state.log_alpha, hp["alpha_lr"])
        state = state.replace(
            actor=actor_params, critic=critic_params, actor_opt=actor_opt, critic_opt=critic_opt,
            critic_target=losses.polyak(state.critic_target, critic_params, hp["tau"]),
            log_alpha=log_alpha, alpha_opt=alpha_opt)
        return state, {**c_metrics, **a_metrics, "alpha": alpha}

    def update(state: SACState):
        key, k_roll, k_learn = jax.random.split(state.key, 3)
        warm = state.buffer.size < plan.learning_starts

        def policy(k, obs):
            a, _ = sample(state.actor, norm(state.obs_norm, obs), k)
            a = jnp.where(warm, vec_env.sample_actions(k), a)
            return a, jnp.zeros(obs.shape[0])

        state, traj = off_policy.collect(state, vec_env, policy, k_roll, plan.store_done,
                                         config.normalize_obs)
        state, metrics = off_policy.learn_steps(state.replace(key=key), learn, k_learn,
                                                config.gradient_steps, plan.learning_starts,
                                                config.unroll_gradient_steps)
        metrics.update(episode_metrics(traj))
        return state.replace(updates=state.updates + 1), metrics

    return make_algorithm("sac", config, vec_env, init=init, update=update, act=act,
                          policy_params=policy_params, steps_per_update=config.num_envs)
