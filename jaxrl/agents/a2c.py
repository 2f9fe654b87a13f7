"""A2C: synchronous advantage actor-critic (Mnih et al. 2016, the synchronous variant).

Every update rolls out `rollout_len` steps in `num_envs` envs, computes n-step / GAE advantages
(bootstrapping from the final observation on truncation, not on termination), and takes one
gradient step on  policy-gradient loss + vf_coef * value loss - ent_coef * entropy.
Deviations from the paper: separate policy and value networks; Adam by default (RMSProp
available); GAE(lambda) generalises the paper's n-step returns (lambda = 1 gives them exactly).
"""

from __future__ import annotations

import dataclasses

import jax

from jaxrl.agents.common import (
    ActorCritic,
    apply_gradients,
    learning_rate,
    num_updates_for,
    optimizer_fn,
)
from jaxrl.agents.on_policy import (  # noqa: F401  (A2CState, advantages: this agent's names)
    OnPolicyState as A2CState,
    actor_critic_loss,
    advantages,
    init_state,
)
from jaxrl.algorithm import Algorithm, field, make_algorithm
from jaxrl.rollout import episode_metrics, rollout, vec_env_for


@dataclasses.dataclass(frozen=True)
class A2CConfig:
    num_envs: int = field(16, "parallel environments")
    rollout_len: int = field(8, "env steps per env between updates (n of the n-step return)")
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
    max_grad_norm: float = field(0.5, "global gradient-norm clip", low=0.0, low_open=True)


def make(env, env_params, config: A2CConfig = A2CConfig(), total_steps: int | None = None) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    ac = ActorCritic(vec_env, config.hidden, config.activation, config.normalize_obs)
    num_updates = num_updates_for(total_steps, config.num_envs * config.rollout_len)

    tx = optimizer_fn(config)

    def init(key, hp=None):
        return init_state(ac, vec_env, tx, config, key, hp)

    def update(state: A2CState):
        key, k_roll = jax.random.split(state.key)
        policy = lambda k, obs: ac.sample(state.params, k, obs)  # noqa: E731
        env_carry, traj = rollout(vec_env, policy, state.env, k_roll, config.rollout_len)
        params = ac.update_obs_norm(state.params, traj.obs)  # identity unless normalize_obs
        adv, targets = advantages(ac, params, traj, state.hp)
        grad_fn = jax.grad(actor_critic_loss, argnums=1, has_aux=True)
        grads, metrics = grad_fn(
            ac, params, traj, adv, targets, state.hp, config.normalize_advantages,
            traj.valid if vec_env.masks_steps else None,
        )
        params, opt_state = apply_gradients(
            tx(state.hp), grads, state.opt_state, params,
            learning_rate(state.hp["lr"], state.updates, num_updates, config.anneal_lr),
        )
        metrics = {**metrics, **episode_metrics(traj)}
        state = state.replace(
            params=params, opt_state=opt_state, env=env_carry, key=key, updates=state.updates + 1
        )
        return state, metrics

    return make_algorithm("a2c", config, vec_env, init=init, update=update, act=ac.act,
                          policy_params=lambda state: state.params,
                          steps_per_update=config.num_envs * config.rollout_len)
