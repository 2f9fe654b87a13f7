"""Vectorised env stepping and trajectories.

`VecEnv` runs `num_envs` copies of an env in lock-step under `vmap` (with episode statistics and,
for continuous actions, clipping into the action bounds). `rollout` scans a policy through it
and returns a time-major `Transition` batch [T, num_envs, ...].
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import BatchEnv, Box, Discrete, Env, EnvParams
from envs.wrappers import ClipAction, EpisodeStats


class VecEnv(BatchEnv):
    """`num_envs` copies of a JAX `env` stepped together under vmap (a `BatchEnv` without host
    state); every method is a pure function."""

    host_state = False

    def __init__(self, env: Env, params: EnvParams, num_envs: int):
        self.env = EpisodeStats(ClipAction(env))
        self.params = params
        self.num_envs = num_envs
        self.action_space = env.action_space(params)
        self.observation_space = env.observation_space(params)
        if not isinstance(self.action_space, (Discrete, Box)):
            raise TypeError(f"unsupported action space {self.action_space}")
        self._success_rule = env.success_rule(params)

    def success_rule(self, params=None):
        return self._success_rule

    def reset(self, key):
        keys = jax.random.split(key, self.num_envs)
        return jax.vmap(self.env.reset, in_axes=(0, None))(keys, self.params)

    def step(self, key, state, action):
        keys = jax.random.split(key, self.num_envs)
        return jax.vmap(self.env.step, in_axes=(0, 0, 0, None))(keys, state, action, self.params)


def vec_env_for(env, params, num_envs: int) -> BatchEnv:
    """`VecEnv(env, params, num_envs)`, or `env` itself where it is already a batch env
    (such as `envs.atari.AtariVecEnv`, which steps its own pool of `num_envs` games)."""
    if not isinstance(env, BatchEnv):
        return VecEnv(env, params, num_envs)
    if env.num_envs != num_envs:
        raise ValueError(f"{env.id} was built with {env.num_envs} envs but the agent's config "
                         f"asks for num_envs={num_envs}")
    return env


@struct.dataclass
class Transition:
    obs: jax.Array  # [T, N, *obs_shape]
    action: jax.Array  # [T, N] or [T, N, action_dim]
    reward: jax.Array  # [T, N]
    terminated: jax.Array  # [T, N]
    truncated: jax.Array  # [T, N]
    next_obs: jax.Array  # [T, N, *obs_shape], the final obs where the episode ended
    log_prob: jax.Array  # [T, N] (zeros for policies without one)
    episode_done: jax.Array  # [T, N]
    episode_return: jax.Array  # [T, N], the finished episode's return where episode_done
    episode_length: jax.Array  # [T, N]
    episode_success: jax.Array  # [T, N] the finished episode met the env's success rule
    valid: jax.Array = None  # [T, N] a transition of the game (False on a batch env's reset step)


@struct.dataclass
class EnvCarry:
    """What a rollout carries from one update to the next."""

    env_state: object
    obs: jax.Array  # [N, *obs_shape]


# policy_fn(key, obs [N, ...]) -> (action [N, ...], log_prob [N])
PolicyFn = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]


def rollout(vec_env: BatchEnv, policy_fn: PolicyFn, carry: EnvCarry, key, num_steps: int,
            to_env: Callable | None = None):
    """Step `num_steps` times with `policy_fn`. Returns (carry, Transition [T, N, ...]).
    `to_env`: maps the policy's action to the env's (a squashed Gaussian's u to its action); the
    transition keeps the policy's."""

    def body(carry, key):
        k_act, k_env = jax.random.split(key)
        action, log_prob = policy_fn(k_act, carry.obs)
        env_action = action if to_env is None else to_env(action)
        obs, env_state, reward, term, trunc, info = vec_env.step(k_env, carry.env_state,
                                                                 env_action)
        tr = Transition(
            obs=carry.obs,
            action=action,
            reward=reward,
            terminated=term,
            truncated=trunc,
            next_obs=info["final_obs"],
            log_prob=log_prob,
            episode_done=info["episode_done"],
            episode_return=info["episode_return"],
            episode_length=info["episode_length"],
            episode_success=info["episode_done"] & vec_env.episode_success(
                info["episode_return"], info["episode_length"], term, reward),
            valid=info["valid"] if "valid" in info else jnp.ones_like(term),
        )
        return EnvCarry(env_state, obs), tr

    return jax.lax.scan(body, carry, jax.random.split(key, num_steps))


# The training-time success report covers the first EARLY_EPISODES episodes of a run.
EARLY_EPISODES = 100
NO_SUCCESS = 2**30  # rank of "no successful episode" (an int32 that min() ignores)


def episode_metrics(traj: Transition) -> dict:
    """Sums over the finished episodes of a trajectory (the loop turns them into means), and the
    order in which they finished: episodes are ranked by step, then by env index. `success_seq`
    holds the success flags of the first EARLY_EPISODES of them (`success_seq_valid` marks the
    filled slots); `first_success_rank` is the rank of the first successful one (NO_SUCCESS if
    none). `compose_episode_order` joins these over consecutive updates."""
    done = traj.episode_done.astype(jnp.float32)
    flat_done = traj.episode_done.reshape(-1)
    flat_success = traj.episode_success.reshape(-1) & flat_done
    rank = jnp.cumsum(flat_done) - 1  # the rank of each finished episode
    slot = jnp.where(flat_done & (rank < EARLY_EPISODES), rank, EARLY_EPISODES)  # OOB: dropped
    seq = jnp.zeros(EARLY_EPISODES, bool).at[slot].set(flat_success, mode="drop")
    valid = jnp.arange(EARLY_EPISODES) < jnp.sum(flat_done)
    return {
        "episodes": jnp.sum(done),
        "return_sum": jnp.sum(done * traj.episode_return),
        "length_sum": jnp.sum(done * traj.episode_length),
        "successes": jnp.sum(flat_success),
        "success_seq": seq,
        "success_seq_valid": valid,
        "first_success_rank": jnp.min(jnp.where(flat_success, rank, NO_SUCCESS)).astype(jnp.int32),
    }


ORDER_METRICS = ("success_seq", "success_seq_valid", "first_success_rank")


def compose_episode_order(episodes, seq, valid, first_rank):
    """Join the episode-order metrics of consecutive updates [U, ...] into one update's: the
    first EARLY_EPISODES finished episodes in order, and the first success's overall rank."""
    offsets = jnp.cumsum(episodes) - episodes  # episodes finished before each update
    order = jnp.argsort(~valid.reshape(-1), stable=True)[:EARLY_EPISODES]
    ranks = jnp.where(first_rank < NO_SUCCESS, offsets.astype(jnp.int32) + first_rank, NO_SUCCESS)
    return seq.reshape(-1)[order], valid.reshape(-1)[order], jnp.min(ranks)
