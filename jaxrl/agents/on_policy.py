"""What the on-policy actor-critic agents share (A2C, A3C, PPO, REINFORCE): the options they
all take, their training state and its initialisation, reward normalisation, GAE advantages
under the value net, and the actor-critic loss."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl import losses
from jaxrl.agents.common import GRAD_CLIPS, ActorCritic
from jaxrl.algorithm import field, hyperparams
from jaxrl.rollout import EnvCarry, Transition


@dataclasses.dataclass(frozen=True)
class OnPolicyOptions:
    """Fields every on-policy agent's config has (its own fields follow them in `--help`)."""

    grad_clip: str = field("per_network", "per_network (actor and critic each clipped by its "
                                          "own norm) or global (one norm over both)",
                           choices=GRAD_CLIPS)
    opt_eps: float = field(1e-5, "epsilon of Adam / RMSProp", low=0.0)
    normalize_rewards: bool = field(False, "divide rewards by the running std of each env's "
                                           "discounted return (training only)")
    init_log_std: float = field(0.0, "initial log-std of a Gaussian policy", static=True)
    squash: bool = field(False, "tanh-squashed Gaussian policy (continuous actions)")


@struct.dataclass
class OnPolicyState:
    params: dict
    opt_state: object
    env: EnvCarry
    key: jax.Array
    hp: dict
    updates: jax.Array
    reward_norm: dict | None = None  # reward_norm_init's statistics with normalize_rewards


def init_state(ac: ActorCritic, vec_env, tx, config, key, hp=None) -> OnPolicyState:
    """The initial state of an on-policy actor-critic agent (A2C, PPO, REINFORCE)."""
    hp = hyperparams(config) if hp is None else hp
    k_net, k_env, key = jax.random.split(key, 3)
    params = ac.init(k_net)
    obs, env_state = vec_env.reset(k_env)
    norm = reward_norm_init(vec_env.num_envs) if getattr(config, "normalize_rewards", False) \
        else None
    return OnPolicyState(params, tx(hp).init(params), EnvCarry(env_state, obs), key, hp,
                         jnp.int32(0), norm)


def reward_norm_init(num_envs: int) -> dict:
    """Reward-normaliser statistics before any data: each env's discounted return 0, and the
    returns' running mean 0, variance 1, a tiny count."""
    return {"return": jnp.zeros(num_envs, jnp.float32), "mean": jnp.float32(0.0),
            "var": jnp.float32(1.0), "count": jnp.float32(1e-4)}


def reward_norm_apply(stats: dict, reward, done, gamma):
    """(stats, scaled reward [T, N]): rewards divided by the running std of the discounted
    return, as PureJaxRL's `NormalizeVecReward` (and gym's `NormalizeReward`) do. Step by step:
    each env's return G <- gamma G (1 - done) + r, the batch of N returns folded into the
    running mean and variance (Chan et al.), and r / sqrt(var + 1e-8) with the updated
    variance. The mean is tracked but not subtracted."""

    def step(s, xs):
        r, d = xs
        ret = s["return"] * gamma * (1.0 - d) + r
        n = jnp.float32(ret.shape[0])
        total = s["count"] + n
        delta = ret.mean() - s["mean"]
        m2 = s["var"] * s["count"] + ret.var() * n + delta**2 * s["count"] * n / total
        s = {"return": ret, "mean": s["mean"] + delta * n / total, "var": m2 / total,
             "count": total}
        return s, r / jnp.sqrt(s["var"] + 1e-8)

    return jax.lax.scan(step, stats, (reward, done.astype(jnp.float32)))


def normalize_rewards(stats: dict | None, traj: Transition, gamma):
    """(stats, traj): the trajectory's rewards scaled by the reward normaliser `stats`
    (`reward_norm_apply`) and the statistics updated; both unchanged where `stats` is None
    (no normalize_rewards)."""
    if stats is None:
        return None, traj
    stats, reward = reward_norm_apply(stats, traj.reward, traj.terminated | traj.truncated, gamma)
    return stats, traj.replace(reward=reward)


def advantages(ac: ActorCritic, params, traj: Transition, hp):
    """GAE advantages and value targets of a trajectory [T, N] under the current value net."""
    value_tm1 = ac.values(params, traj.obs)
    value_t = ac.values(params, traj.next_obs)
    discount = hp["gamma"] * (1.0 - traj.terminated)
    cont = 1.0 - (traj.terminated | traj.truncated)
    reward = traj.reward * hp.get("reward_scale", 1.0)
    return losses.gae_advantages(reward, value_tm1, value_t, discount, cont, hp["gae_lambda"])


def actor_critic_loss(ac: ActorCritic, params, traj, adv, targets, hp, normalize_adv=False,
                      mask=None, key=None):
    """A2C / A3C loss of one batch. Returns (loss, metrics). `mask` [T, N]: the steps that
    count (a batch env's reset step, such as ale-py's after game over, does not). `key`: for
    an entropy with no closed form (a tanh-squashed Gaussian's one-sample estimate)."""
    if normalize_adv:
        adv = losses.normalize(adv, mask)
    dist = ac.dist(params, traj.obs)
    pg = losses.policy_gradient_loss(dist.log_prob(traj.action), adv, mask)
    vl = losses.value_loss(ac.values(params, traj.obs), targets, mask)
    ent = -losses.entropy_loss(dist.entropy(key), mask)
    loss = pg + hp["vf_coef"] * vl - hp["ent_coef"] * ent
    return loss, {"loss": loss, "policy_loss": pg, "value_loss": vl, "entropy": ent}
