"""Wrappers that keep the env contract: episode statistics and action clipping.

A wrapper is an `Env` that holds an inner env; its state wraps the inner state, so it stays a
fixed-shape pytree that vmaps and scans like any other.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Box, Env


class Wrapper(Env):
    def __init__(self, env: Env):
        self.env = env
        self.id = env.id

    @property
    def default_params(self):
        return self.env.default_params

    def observation_space(self, params):
        return self.env.observation_space(params)

    def action_space(self, params):
        return self.env.action_space(params)

    def reset(self, key, params=None):
        return self.env.reset(key, params)

    def step(self, key, state, action, params=None):
        return self.env.step(key, state, action, params)

    def step_no_reset(self, key, state, action, params=None):
        return self.env.step_no_reset(key, state, action, params)

    def success_rule(self, params):
        return self.env.success_rule(params)

    def endings(self, params):
        return self.env.endings(params)

    def make_renderer(self, params):
        return self.env.make_renderer(params)

    def __getattr__(self, name):
        # Reached only for attributes the wrapper lacks: delegate (e.g. `render`, `get_obs`).
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)


def count_episode(episode_return, episode_length, reward, done, valid=None):
    """The one place episodes are counted. Returns (return, length) of the episode so far,
    including this step (the finished episode's totals where `done`), and (return, length) to
    carry into the next step (0 where `done`). `valid` [N]: False on a step that is not a
    transition (a batch env's reset step), which starts the count afresh at 0."""
    ret = episode_return + reward
    length = episode_length + 1
    if valid is not None:
        ret = jnp.where(valid, ret, 0.0)
        length = jnp.where(valid, length, 0)
    return ret, length, jnp.where(done, 0.0, ret), jnp.where(done, 0, length)


@struct.dataclass
class EpisodeStatsState:
    env_state: object
    episode_return: jax.Array
    episode_length: jax.Array


class EpisodeStats(Wrapper):
    """Adds running episode return and length, and puts the finished episode's in `info`.

    `info["episode_done"]` marks the steps that end an episode; on those steps
    `info["episode_return"]` / `info["episode_length"]` are the finished episode's totals
    (elsewhere they are the running totals).
    """

    def reset(self, key, params=None):
        obs, env_state = self.env.reset(key, params)
        return obs, EpisodeStatsState(env_state, jnp.float32(0.0), jnp.int32(0))

    def step(self, key, state, action, params=None):
        return self._count(state, *self.env.step(key, state.env_state, action, params))

    def step_no_reset(self, key, state, action, params=None):
        return self._count(state, *self.env.step_no_reset(key, state.env_state, action, params))

    @staticmethod
    def _count(state, obs, env_state, reward, terminated, truncated, info):
        done = terminated | truncated
        ret, length, next_ret, next_length = count_episode(
            state.episode_return, state.episode_length, reward, done)
        info = dict(info)
        info["episode_done"] = done
        info["episode_return"] = ret
        info["episode_length"] = length
        new_state = EpisodeStatsState(env_state, next_ret, next_length)
        return obs, new_state, reward, terminated, truncated, info


class ClipAction(Wrapper):
    """Clips continuous actions into the action space's bounds before the env sees them."""

    def step(self, key, state, action, params=None):
        return self.env.step(key, state, self._clip(action, params), params)

    def step_no_reset(self, key, state, action, params=None):
        return self.env.step_no_reset(key, state, self._clip(action, params), params)

    def _clip(self, action, params):
        space = self.env.action_space(self.default_params if params is None else params)
        if isinstance(space, Box):
            return jnp.clip(action, space.low, space.high)
        return action
