"""Our JAX envs as gymnasium envs: a single `gymnasium.Env` and a `gymnasium.vector.VectorEnv`.

Numpy in, numpy out, jitted inside. Both keep a JAX key that `reset(seed=...)` sets, so a seeded
episode is reproducible::

    env = envs.to_gym.GymEnv("CartPole-v1")                      # one env, no auto-reset
    venv = envs.to_gym.GymVectorEnv("CartPole-v1", num_envs=1024)  # auto-resets in the same step

The vector env auto-resets like our envs do, in the same step (gymnasium's
`AutoresetMode.SAME_STEP`): when an episode ends, the returned observation already belongs to
the next episode, and `info["final_obs"]` (with the mask `info["_final_obs"]`) holds the last
observation of the finished one. The single env follows `gymnasium.Env`: after an episode ends
the caller resets it. Needs gymnasium (`pip install gymnasium`).
"""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import envs
from envs.core import Box, Discrete, Env, EnvParams


def to_gym_space(space) -> gymnasium.spaces.Space:
    """Our `Discrete` / `Box` as gymnasium's."""
    if isinstance(space, Discrete):
        return gymnasium.spaces.Discrete(space.n)
    if isinstance(space, Box):
        return gymnasium.spaces.Box(np.asarray(space.low, np.float32),
                                    np.asarray(space.high, np.float32), space.shape, np.float32)
    raise TypeError(f"no gymnasium space for {space!r}")


def _resolve(env: str | Env, params: EnvParams | None, overrides: dict):
    if isinstance(env, str):
        env, default = envs.make(env, **overrides)
        return env, default if params is None else params
    if overrides:
        raise ValueError("param overrides need an env id; pass params= for an Env object")
    return env, env.default_params if params is None else params


def _key_from(seed: int | None, np_random: np.random.Generator) -> jax.Array:
    if seed is None:  # gymnasium's own RNG, itself seeded from entropy on first use
        seed = int(np_random.integers(0, 2**31 - 1))
    return jax.random.key(int(seed))


def _to_numpy_info(info: dict) -> dict:
    return {k: np.asarray(v) for k, v in info.items()}


class _Keyed:
    """The JAX key both exports keep: `reset(seed=s)` restarts it from s (gymnasium's own RNG
    picks one on the first unseeded reset); every reset and step splits off a fresh subkey."""

    _key = None
    _state = None

    def _seeded_reset(self, seed, reset_fn):
        super().reset(seed=seed)
        if seed is not None or self._key is None:
            self._key = _key_from(seed, self.np_random)
        obs, self._state = reset_fn(self._next_key())
        return np.asarray(obs, np.float32), {}

    def _next_key(self):
        self._key, key = jax.random.split(self._key)
        return key

    def _check_reset(self):
        if self._state is None:
            raise RuntimeError("call reset() before step()")


class GymEnv(_Keyed, gymnasium.Env):
    """One of our envs as a `gymnasium.Env` (terminated/truncated kept apart, no auto-reset)."""

    # On the class too: gymnasium.make reads the render modes of the entry point's class.
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, env: str | Env, params: EnvParams | None = None,
                 render_mode: str | None = None, **param_overrides):
        self.env, self.params = _resolve(env, params, param_overrides)
        self.spec_id = self.env.id
        self.observation_space = to_gym_space(self.env.observation_space(self.params))
        self.action_space = to_gym_space(self.env.action_space(self.params))
        self._discrete = isinstance(self.action_space, gymnasium.spaces.Discrete)
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array'")
        self.render_mode = render_mode
        self._renderer = None
        env_, p = self.env, self.params

        def step(key, state, action):
            obs, state, reward, terminated, info = env_.step_env(key, state, action, p)
            truncated = state.time >= p.max_steps_in_episode
            return obs, state, jnp.asarray(reward, jnp.float32), terminated, truncated, info

        self._reset = jax.jit(lambda key: env_.reset_env(key, p))
        self._step = jax.jit(step)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self._seeded_reset(seed, self._reset)

    def step(self, action):
        self._check_reset()
        if not self.action_space.contains(np.asarray(action, self.action_space.dtype)):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        key = self._next_key()
        action = jnp.asarray(action, jnp.int32 if self._discrete else jnp.float32)
        obs, self._state, reward, terminated, truncated, info = self._step(key, self._state, action)
        return (np.asarray(obs, np.float32), float(reward), bool(terminated), bool(truncated),
                _to_numpy_info(info))

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without render_mode='rgb_array'")
            return None
        if self._renderer is None:
            from envs.render import Renderer

            self._renderer = Renderer(self.env, self.params)
        return self._renderer(self._state)


class GymVectorEnv(_Keyed, gymnasium.vector.VectorEnv):
    """`num_envs` copies of one of our envs, stepped together in one jitted call."""

    def __init__(self, env: str | Env, num_envs: int, params: EnvParams | None = None,
                 **param_overrides):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be positive, got {num_envs}")
        self.env, self.params = _resolve(env, params, param_overrides)
        self.num_envs = int(num_envs)
        self.single_observation_space = to_gym_space(self.env.observation_space(self.params))
        self.single_action_space = to_gym_space(self.env.action_space(self.params))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}
        self._discrete = isinstance(self.single_action_space, gymnasium.spaces.Discrete)
        env_, p, n = self.env, self.params, self.num_envs

        def reset(key):
            return jax.vmap(env_.reset, in_axes=(0, None))(jax.random.split(key, n), p)

        def step(key, state, action):
            keys = jax.random.split(key, n)
            return jax.vmap(env_.step, in_axes=(0, 0, 0, None))(keys, state, action, p)

        self._reset_fn = jax.jit(reset)
        self._step_fn = jax.jit(step)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self._seeded_reset(seed, self._reset_fn)

    def step(self, actions):
        self._check_reset()
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {actions.shape}; expected "
                             f"{self.action_space.shape}")
        key = self._next_key()
        actions = jnp.asarray(actions, jnp.int32 if self._discrete else jnp.float32)
        obs, self._state, reward, terminated, truncated, info = self._step_fn(
            key, self._state, actions)
        info = _to_numpy_info(info)
        done = np.asarray(terminated) | np.asarray(truncated)
        info["_final_obs"] = done
        return (np.asarray(obs, np.float32), np.asarray(reward, np.float64),
                np.asarray(terminated), np.asarray(truncated), info)


def register_gymnasium(prefix: str = "jaxrl/") -> list[str]:
    """Register every env of ours with gymnasium as `<prefix><id>`, so that
    `gymnasium.make("jaxrl/CartPole-v1")` and `gymnasium.make_vec(..., vectorization_mode=
    "vector_entry_point")` build `GymEnv` / `GymVectorEnv`. Returns the registered ids."""
    ids = []
    for env_id in envs.list_envs():
        gym_id = prefix + env_id
        if gym_id not in gymnasium.registry:
            gymnasium.register(gym_id, entry_point=GymEnv, vector_entry_point=GymVectorEnv,
                               kwargs={"env": env_id}, disable_env_checker=False)
        ids.append(gym_id)
    return ids
