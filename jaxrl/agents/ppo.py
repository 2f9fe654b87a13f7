"""PPO: proximal policy optimisation with the clipped surrogate (Schulman et al. 2017).

A2C's rollout and GAE, then `num_epochs` passes of `num_minibatches` shuffled minibatches over the
batch, minimising  clip loss + vf_coef * value loss - ent_coef * entropy. Deviations: separate
policy and value networks; the value loss is not clipped; advantages are standardised per
minibatch (as CleanRL and PureJaxRL do).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxrl import losses
from jaxrl.agents.common import (
    ActorCritic,
    apply_gradients,
    learning_rate,
    num_updates_for,
    optimizer_fn,
)
from jaxrl.agents.on_policy import OnPolicyOptions, advantages, init_state, normalize_rewards
from jaxrl.algorithm import Algorithm, field, make_algorithm
from jaxrl.rollout import episode_metrics, rollout, vec_env_for


@dataclasses.dataclass(frozen=True)
class PPOConfig(OnPolicyOptions):
    num_envs: int = field(8, "parallel environments")
    rollout_len: int = field(128, "env steps per env between updates")
    num_epochs: int = field(4, "passes over each batch")
    num_minibatches: int = field(4, "minibatches per pass")
    hidden: tuple[int, ...] = field((64, 64), "hidden layer widths of both networks")
    activation: str = field("tanh", "activation: tanh, relu, elu, gelu or silu")
    normalize_obs: bool = field(False, "standardise observations by running statistics")
    anneal_lr: bool = field(False, "decay the learning rate linearly to 0 over the run")
    lr: float = field(2.5e-3, "learning rate", low=0.0, low_open=True)
    gamma: float = field(0.99, "discount factor", low=0.0, low_open=True, high=1.0)
    reward_scale: float = field(1.0, "rewards are multiplied by this in the loss",
                                low=0.0, low_open=True)
    gae_lambda: float = field(0.95, "GAE lambda", low=0.0, high=1.0)
    clip_eps: float = field(0.2, "surrogate clipping range", low=0.0)
    ent_coef: float = field(0.01, "entropy bonus coefficient", low=0.0)
    vf_coef: float = field(0.5, "value loss coefficient", low=0.0)
    max_grad_norm: float = field(0.5, "gradient-norm clip (see grad_clip)", low=0.0,
                                 low_open=True)


def ppo_loss(ac, params, batch, adv, targets, hp, key=None):
    dist = ac.dist(params, batch.obs)
    log_prob = dist.log_prob(batch.action)
    ratio = jnp.exp(log_prob - batch.log_prob)
    adv = losses.normalize(adv)
    pg = losses.ppo_clip_loss(ratio, adv, hp["clip_eps"])
    vl = losses.value_loss(ac.values(params, batch.obs), targets)
    ent = -losses.entropy_loss(dist.entropy(key))
    loss = pg + hp["vf_coef"] * vl - hp["ent_coef"] * ent
    approx_kl = jnp.mean((ratio - 1.0) - jnp.log(ratio))
    return loss, {"loss": loss, "policy_loss": pg, "value_loss": vl, "entropy": ent,
                  "approx_kl": approx_kl}


def make(env, env_params, config: PPOConfig = PPOConfig(), total_steps: int | None = None) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    ac = ActorCritic.for_config(vec_env, config)
    num_updates = num_updates_for(total_steps, config.num_envs * config.rollout_len)
    batch_size = config.num_envs * config.rollout_len
    if batch_size % config.num_minibatches:
        raise ValueError(
            f"num_envs * rollout_len ({batch_size}) must be divisible by num_minibatches "
            f"({config.num_minibatches})"
        )

    tx = optimizer_fn(config, "adam")

    def init(key, hp=None):
        return init_state(ac, vec_env, tx, config, key, hp)

    def update(state):
        key, k_roll, k_perm = jax.random.split(state.key, 3)
        policy = lambda k, obs: ac.sample(state.params, k, obs)  # noqa: E731
        env_carry, traj = rollout(vec_env, policy, state.env, k_roll, config.rollout_len,
                                  ac.to_env)
        # identity unless normalize_rewards
        reward_norm, traj = normalize_rewards(state.reward_norm, traj, state.hp["gamma"])
        params = ac.update_obs_norm(state.params, traj.obs)  # identity unless normalize_obs
        adv, targets = advantages(ac, params, traj, state.hp)
        flat = jax.tree.map(lambda x: x.reshape((batch_size, *x.shape[2:])), (traj, adv, targets))
        grad_fn = jax.grad(ppo_loss, argnums=1, has_aux=True)

        def minibatch_step(carry, xs):
            params, opt_state = carry
            idx, k_ent = xs
            mb_traj, mb_adv, mb_targets = jax.tree.map(lambda x: x[idx], flat)
            grads, metrics = grad_fn(ac, params, mb_traj, mb_adv, mb_targets, state.hp, k_ent)
            params, opt_state = apply_gradients(
                tx(state.hp), grads, opt_state, params,
                learning_rate(state.hp["lr"], state.updates, num_updates, config.anneal_lr),
            )
            return (params, opt_state), metrics

        perms = jax.vmap(lambda k: jax.random.permutation(k, batch_size))(
            jax.random.split(k_perm, config.num_epochs)
        )
        idx = perms.reshape(config.num_epochs * config.num_minibatches, -1)
        ent_keys = jax.random.split(jax.random.fold_in(k_perm, 1), idx.shape[0])
        (params, opt_state), metrics = jax.lax.scan(
            minibatch_step, (params, state.opt_state), (idx, ent_keys)
        )
        metrics = {k: v.mean() for k, v in metrics.items()}
        metrics.update(episode_metrics(traj))
        state = state.replace(
            params=params, opt_state=opt_state, env=env_carry, key=key, updates=state.updates + 1,
            reward_norm=reward_norm,
        )
        return state, metrics

    return make_algorithm("ppo", config, vec_env, init=init, update=update, act=ac.act,
                          policy_params=lambda state: state.params,
                          steps_per_update=batch_size)
