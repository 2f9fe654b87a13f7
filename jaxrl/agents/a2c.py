"""A2C: synchronous advantage actor-critic (Mnih et al. 2016, the synchronous variant).

Every update rolls out `rollout_len` steps in `num_envs` envs, computes n-step / GAE advantages
(bootstrapping from the final observation on truncation, not on termination), and takes one
gradient step on  policy-gradient loss + vf_coef * value loss - ent_coef * entropy.
Deviations from the paper: separate policy and value networks; Adam by default (RMSProp
available); GAE(lambda) generalises the paper's n-step returns (lambda = 1 gives them exactly);
each network's gradient clipped by its own norm by default (`grad_clip`).

`num_minibatches` > 1 splits the batch into shuffled minibatches and takes one optimizer step on
each, in one pass (no epochs, no clipping: advantages are computed once, before the first step,
so the later minibatches are slightly off-policy). A wide batch (thousands of envs) then still
takes enough optimizer steps.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxrl.agents.common import (
    ActorCritic,
    apply_gradients,
    learning_rate,
    num_updates_for,
    optimizer_fn,
)
from jaxrl.agents.on_policy import (  # noqa: F401  (A2CState, advantages: this agent's names)
    OnPolicyOptions,
    OnPolicyState as A2CState,
    actor_critic_loss,
    advantages,
    init_state,
    normalize_rewards,
)
from jaxrl.algorithm import Algorithm, field, make_algorithm
from jaxrl.rollout import episode_metrics, rollout, vec_env_for


@dataclasses.dataclass(frozen=True)
class A2CConfig(OnPolicyOptions):
    num_envs: int = field(16, "parallel environments")
    rollout_len: int = field(8, "env steps per env between updates (n of the n-step return)")
    num_minibatches: int = field(1, "optimizer steps per update, each on a shuffled share of "
                                    "the batch (one pass)")
    hidden: tuple[int, ...] = field((64, 64), "hidden layer widths of both networks")
    activation: str = field("tanh", "activation: tanh, relu, elu, gelu or silu")
    normalize_obs: bool = field(False, "standardise observations by running statistics")
    anneal_lr: bool = field(False, "decay the learning rate linearly to 0 over the run")
    optimizer: str = field("adam", "adam, rmsprop or sgd")
    normalize_advantages: bool = field(False, "standardise advantages per batch")
    lr: float = field(7e-4, "learning rate", low=0.0, low_open=True)
    gamma: float = field(0.99, "discount factor", low=0.0, low_open=True, high=1.0)
    reward_scale: float = field(1.0, "rewards are multiplied by this in the loss",
                                low=0.0, low_open=True)
    gae_lambda: float = field(1.0, "GAE lambda (1.0 = n-step returns)", low=0.0, high=1.0)
    ent_coef: float = field(0.01, "entropy bonus coefficient", low=0.0)
    vf_coef: float = field(0.5, "value loss coefficient", low=0.0)
    max_grad_norm: float = field(0.5, "gradient-norm clip (see grad_clip)", low=0.0,
                                 low_open=True)


def make(env, env_params, config: A2CConfig = A2CConfig(), total_steps: int | None = None) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    ac = ActorCritic.for_config(vec_env, config)
    batch_size = config.num_envs * config.rollout_len
    num_updates = num_updates_for(total_steps, batch_size)
    if batch_size % config.num_minibatches:
        raise ValueError(f"num_envs * rollout_len ({batch_size}) must be divisible by "
                         f"num_minibatches ({config.num_minibatches})")

    tx = optimizer_fn(config)

    def init(key, hp=None):
        return init_state(ac, vec_env, tx, config, key, hp)

    def update(state: A2CState):
        key, k_roll = jax.random.split(state.key)
        k_perm, k_ent = jax.random.split(jax.random.fold_in(k_roll, 1))
        policy = lambda k, obs: ac.sample(state.params, k, obs)  # noqa: E731
        env_carry, traj = rollout(vec_env, policy, state.env, k_roll, config.rollout_len,
                                  ac.to_env)
        # identity unless normalize_rewards
        reward_norm, traj = normalize_rewards(state.reward_norm, traj, state.hp["gamma"])
        params = ac.update_obs_norm(state.params, traj.obs)  # identity unless normalize_obs
        adv, targets = advantages(ac, params, traj, state.hp)
        mask = traj.valid if vec_env.masks_steps else None
        lr = learning_rate(state.hp["lr"], state.updates, num_updates, config.anneal_lr)
        grad_fn = jax.grad(actor_critic_loss, argnums=1, has_aux=True)
        if config.num_minibatches == 1:
            grads, metrics = grad_fn(ac, params, traj, adv, targets, state.hp,
                                     config.normalize_advantages, mask, k_ent)
            params, opt_state = apply_gradients(tx(state.hp), grads, state.opt_state, params, lr)
        else:
            params, opt_state, metrics = minibatch_pass(
                grad_fn, ac, tx(state.hp), params, state.opt_state, (traj, adv, targets, mask),
                state.hp, config, lr, k_perm, k_ent)
        metrics = {**metrics, **episode_metrics(traj)}
        state = state.replace(
            params=params, opt_state=opt_state, env=env_carry, key=key, updates=state.updates + 1,
            reward_norm=reward_norm,
        )
        return state, metrics

    return make_algorithm("a2c", config, vec_env, init=init, update=update, act=ac.act,
                          policy_params=lambda state: state.params,
                          steps_per_update=batch_size)


def minibatch_pass(grad_fn, ac, tx, params, opt_state, batch, hp, config, lr, k_perm, k_ent):
    """One optimizer step on each of `num_minibatches` shuffled shares of the batch
    (traj, adv, targets, mask [T, N]), in one pass. Returns (params, opt_state, mean metrics)."""
    traj, adv, targets, mask = batch
    if mask is None:
        mask = jnp.ones_like(adv, dtype=bool)
    size = adv.size
    flat = jax.tree.map(lambda x: x.reshape((size, *x.shape[2:])), (traj, adv, targets, mask))
    idx = jax.random.permutation(k_perm, size).reshape(config.num_minibatches, -1)

    def step(carry, xs):
        params, opt_state = carry
        i, k = xs
        mb_traj, mb_adv, mb_targets, mb_mask = jax.tree.map(lambda x: x[i], flat)
        grads, metrics = grad_fn(ac, params, mb_traj, mb_adv, mb_targets, hp,
                                 config.normalize_advantages, mb_mask, k)
        params, opt_state = apply_gradients(tx, grads, opt_state, params, lr)
        return (params, opt_state), metrics

    keys = jax.random.split(k_ent, config.num_minibatches)
    (params, opt_state), metrics = jax.lax.scan(step, (params, opt_state), (idx, keys))
    return params, opt_state, jax.tree.map(jnp.mean, metrics)
