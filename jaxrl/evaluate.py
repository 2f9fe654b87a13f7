"""Greedy evaluation episodes and per-env success definitions.

Success, per env (written in the README too):
  CartPole-v1               the episode reaches the 500-step limit (return 500)
  Acrobot-v1                the goal is reached (terminated) before the 500-step limit
  MountainCar-v0            the flag is reached (terminated) before the 200-step limit
  MountainCarContinuous-v0  the flag is reached (terminated) before the 999-step limit
  Pendulum-v1               episode return >= -200
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Env, EnvParams
from envs.wrappers import ClipAction


@struct.dataclass
class EpisodeResult:
    returns: jax.Array  # [num_episodes]
    lengths: jax.Array  # [num_episodes]
    terminated: jax.Array  # [num_episodes] the episode ended by termination, not the limit


def success(env_id: str, result: EpisodeResult, max_steps: int):
    """Per-episode success flags under the env's definition (None if the env has none)."""
    if env_id == "CartPole-v1":
        return result.lengths >= max_steps
    if env_id in ("Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0"):
        return result.terminated
    if env_id == "Pendulum-v1":
        return result.returns >= -200.0
    return None


def run_episodes(env: Env, env_params: EnvParams, act, policy_params, key, num_episodes: int,
                 greedy: bool = True, max_steps: int | None = None) -> EpisodeResult:
    """Play `num_episodes` episodes in parallel with `act(params, obs, key, greedy)`.

    Each env plays exactly one episode (steps after its end are ignored); the scan runs for
    `max_steps` (default: the env's episode limit, which must then be a concrete number).
    """
    if max_steps is None:
        max_steps = int(env_params.max_steps_in_episode)
    return _run_episodes(env, env_params, act, policy_params, key, num_episodes, greedy, max_steps)


@functools.partial(jax.jit, static_argnums=(0, 2, 5, 6, 7))
def _run_episodes(env, env_params, act, policy_params, key, num_episodes, greedy, max_steps):
    env = ClipAction(env)
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(k_reset, num_episodes), env_params
    )

    def body(carry, key):
        obs, state, alive, ret, length, term_flag = carry
        k_act, k_env = jax.random.split(key)
        action = jax.vmap(act, in_axes=(None, 0, 0, None))(
            policy_params, obs, jax.random.split(k_act, num_episodes), greedy
        )
        obs, state, reward, term, trunc, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k_env, num_episodes), state, action, env_params
        )
        ret = ret + jnp.where(alive, reward, 0.0)
        length = length + alive.astype(jnp.int32)
        term_flag = term_flag | (alive & term)
        alive = alive & ~(term | trunc)
        return (obs, state, alive, ret, length, term_flag), None

    init = (
        obs,
        state,
        jnp.ones(num_episodes, bool),
        jnp.zeros(num_episodes),
        jnp.zeros(num_episodes, jnp.int32),
        jnp.zeros(num_episodes, bool),
    )
    (_, _, _, ret, length, term), _ = jax.lax.scan(body, init, jax.random.split(k_run, max_steps))
    return EpisodeResult(ret, length, term)


def evaluate_seeds(algo, env, env_params, states, key, num_episodes: int = 32, greedy=True):
    """Greedy episodes for every seed of a vmapped training state: EpisodeResult [S, episodes]."""
    params = jax.vmap(algo.policy_params)(states)
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    keys = jax.random.split(key, num_seeds)
    max_steps = int(env_params.max_steps_in_episode)
    return jax.vmap(
        lambda p, k: _run_episodes(
            env, env_params, algo.act, p, k, num_episodes, greedy, max_steps
        )
    )(params, keys)
