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
import jax.numpy as jnp
from flax import struct

from jaxrl import losses
from jaxrl.agents.common import (
    ActorCritic,
    Algorithm,
    apply_gradients,
    learning_rate,
    num_updates_for,
    field,
    hyperparams,
    make_optimizer,
)
from jaxrl.rollout import EnvCarry, Transition, VecEnv, episode_metrics, rollout, vec_env_for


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
    lr: float = field(7e-4, "learning rate")
    gamma: float = field(0.99, "discount factor")
    reward_scale: float = field(1.0, "rewards are multiplied by this in the loss")
    gae_lambda: float = field(1.0, "GAE lambda (1.0 = n-step returns)")
    ent_coef: float = field(0.01, "entropy bonus coefficient")
    vf_coef: float = field(0.5, "value loss coefficient")
    max_grad_norm: float = field(0.5, "global gradient-norm clip")


@struct.dataclass
class A2CState:
    params: dict
    opt_state: object
    env: EnvCarry
    key: jax.Array
    hp: dict
    updates: jax.Array


def init_state(ac: ActorCritic, vec_env: VecEnv, tx, config, key, hp=None) -> A2CState:
    """The initial state of an on-policy actor-critic agent (A2C, PPO, REINFORCE)."""
    hp = hyperparams(config) if hp is None else hp
    k_net, k_env, key = jax.random.split(key, 3)
    params = ac.init(k_net)
    obs, env_state = vec_env.reset(k_env)
    return A2CState(params, tx(hp).init(params), EnvCarry(env_state, obs), key, hp, jnp.int32(0))


def advantages(ac: ActorCritic, params, traj: Transition, hp):
    """GAE advantages and value targets of a trajectory [T, N] under the current value net."""
    value_tm1 = ac.values(params, traj.obs)
    value_t = ac.values(params, traj.next_obs)
    discount = hp["gamma"] * (1.0 - traj.terminated)
    cont = 1.0 - (traj.terminated | traj.truncated)
    reward = traj.reward * hp.get("reward_scale", 1.0)
    return losses.gae_advantages(reward, value_tm1, value_t, discount, cont, hp["gae_lambda"])


def actor_critic_loss(ac: ActorCritic, params, traj, adv, targets, hp, normalize_adv=False,
                      mask=None):
    """A2C / A3C loss of one batch. Returns (loss, metrics). `mask` [T, N]: the steps that
    count (a batch env's reset step, such as ale-py's after game over, does not)."""
    if normalize_adv:
        adv = losses.normalize(adv, mask)
    dist = ac.dist(params, traj.obs)
    pg = losses.policy_gradient_loss(dist.log_prob(traj.action), adv, mask)
    vl = losses.value_loss(ac.values(params, traj.obs), targets, mask)
    ent = -losses.entropy_loss(dist.entropy(), mask)
    loss = pg + hp["vf_coef"] * vl - hp["ent_coef"] * ent
    return loss, {"loss": loss, "policy_loss": pg, "value_loss": vl, "entropy": ent}


def make(env, env_params, config: A2CConfig = A2CConfig(), total_steps: int | None = None) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    ac = ActorCritic(vec_env, config.hidden, config.activation, config.normalize_obs)
    num_updates = num_updates_for(total_steps, config.num_envs * config.rollout_len)

    def tx(hp):
        return make_optimizer(config.optimizer, hp["max_grad_norm"])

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

    return Algorithm(
        name="a2c",
        config=config,
        init=init,
        update=update,
        act=ac.act,
        policy_params=lambda state: state.params,
        steps_per_update=config.num_envs * config.rollout_len,
        vmap_seeds=not getattr(vec_env, "is_batch_env", False),
    )
