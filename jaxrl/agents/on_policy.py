"""What the on-policy actor-critic agents share (A2C, A3C, PPO, REINFORCE): their training
state, its initialisation, GAE advantages under the value net, and the actor-critic loss."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl import losses
from jaxrl.agents.common import ActorCritic
from jaxrl.algorithm import hyperparams
from jaxrl.rollout import EnvCarry, Transition


@struct.dataclass
class OnPolicyState:
    params: dict
    opt_state: object
    env: EnvCarry
    key: jax.Array
    hp: dict
    updates: jax.Array


def init_state(ac: ActorCritic, vec_env, tx, config, key, hp=None) -> OnPolicyState:
    """The initial state of an on-policy actor-critic agent (A2C, PPO, REINFORCE)."""
    hp = hyperparams(config) if hp is None else hp
    k_net, k_env, key = jax.random.split(key, 3)
    params = ac.init(k_net)
    obs, env_state = vec_env.reset(k_env)
    return OnPolicyState(params, tx(hp).init(params), EnvCarry(env_state, obs), key, hp,
                         jnp.int32(0))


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
