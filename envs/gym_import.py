"""Any gymnasium vector env (not JAX: BipedalWalker on Box2D, MuJoCo's own envs, ...) as a
batch-level env of the trainer, stepped from inside the jitted loop through host callbacks.

    python -m jaxrl.train --algo ddpg --env gym:BipedalWalker-v3 --num-envs 8

`HostVecEnv` is an `envs.core.BatchEnv`, so every agent's update function runs
on it unchanged: each env step leaves the compiled program for a `jax.experimental.io_callback`
into gymnasium (numpy on the host), so it is as slow as gymnasium itself — thousands, not
millions, of steps per second — and one seed runs per process (the env is host state). Use it
for envs that have no JAX port; our JAX envs (`envs.make`) are the fast path.

The vector env is built with gymnasium's same-step auto-reset (`AutoresetMode.SAME_STEP`),
which is our contract: on the step that ends an episode the returned observation is the next
episode's first and `info["final_obs"]` the finished one's last, so truncated episodes
bootstrap and terminated ones do not, with no step to mask.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import BatchEnv, Box, Discrete
from envs.wrappers import count_episode

PREFIX = "gym:"


def is_gym_import(env_id: str) -> bool:
    return env_id.startswith(PREFIX)


@struct.dataclass
class HostParams:
    max_steps_in_episode: int


@struct.dataclass
class HostState:
    episode_return: jax.Array  # [N]
    episode_length: jax.Array  # [N]


def _space(space):
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return Discrete(int(space.n))
    if isinstance(space, gym.spaces.Box):
        return Box(np.asarray(space.low, np.float32), np.asarray(space.high, np.float32),
                   tuple(space.shape))
    raise ValueError(f"unsupported gymnasium space {space}; Discrete and Box work")


class HostVecEnv(BatchEnv):
    """`num_envs` copies of a gymnasium env (`gymnasium.make_vec`), stepped by host callbacks
    (a batch env with host state: one seed per process; every step is a transition)."""

    kind = "a gymnasium env"

    def __init__(self, env_id: str, num_envs: int = 8, vectorization: str = "sync",
                 **make_kwargs):
        import gymnasium as gym

        name = env_id[len(PREFIX):] if is_gym_import(env_id) else env_id
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if vectorization not in ("sync", "async"):
            raise ValueError(f"vectorization must be sync or async, got {vectorization!r}")
        try:
            self.venv = gym.make_vec(
                name, num_envs, vectorization_mode=vectorization,
                vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
                **make_kwargs)
        except Exception as e:  # gymnasium raises many kinds, often with long texts
            text = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ValueError(f"cannot make gymnasium env {name!r}: {text}") from e
        self.id = env_id
        self.num_envs = num_envs
        self.action_space = _space(self.venv.single_action_space)
        self.observation_space = _space(self.venv.single_observation_space)
        spec = self.venv.spec
        limit = getattr(spec, "max_episode_steps", None) if spec else None
        self.max_steps_in_episode = int(limit or 1000)
        action_dtype = jnp.int32 if self.discrete else jnp.float32
        n, obs = num_envs, jax.ShapeDtypeStruct((num_envs, *self.obs_shape), jnp.float32)
        self._reset_shapes = obs
        self._step_shapes = (obs, jax.ShapeDtypeStruct((n,), jnp.float32),
                             jax.ShapeDtypeStruct((n,), jnp.bool_),
                             jax.ShapeDtypeStruct((n,), jnp.bool_), obs)
        self._action_dtype = action_dtype

    # -- host side ------------------------------------------------------------------------
    def _host_reset(self, seeds):
        obs, _ = self.venv.reset(seed=[int(s) for s in np.asarray(seeds)])
        return np.asarray(obs, np.float32)

    def _host_step(self, action):
        action = np.asarray(action)
        obs, reward, term, trunc, info = self.venv.step(action)
        final = np.array(obs, np.float32)
        if "final_obs" in info:
            for i in np.nonzero(info["_final_obs"])[0]:
                final[i] = info["final_obs"][i]
        return (np.asarray(obs, np.float32), np.asarray(reward, np.float32),
                np.asarray(term, bool), np.asarray(trunc, bool), final)

    # -- the VecEnv interface (traced) ----------------------------------------------------
    def reset(self, key):
        from jax.experimental import io_callback

        seeds = jax.random.randint(key, (self.num_envs,), 0, 2**31 - 1, jnp.int32)
        obs = io_callback(self._host_reset, self._reset_shapes, seeds, ordered=True)
        zeros = jnp.zeros(self.num_envs)
        return obs, HostState(zeros, zeros.astype(jnp.int32))

    def step(self, key, state: HostState, action):
        from jax.experimental import io_callback

        del key  # gymnasium's envs draw from their own seeded generators
        if not self.discrete:
            action = jnp.clip(action, self.action_space.low, self.action_space.high)
        obs, reward, term, trunc, final = io_callback(
            self._host_step, self._step_shapes, action.astype(self._action_dtype), ordered=True)
        done = term | trunc
        ep_return, ep_length, next_return, next_length = count_episode(
            state.episode_return, state.episode_length, reward, done)
        info = {"final_obs": final, "episode_done": done, "episode_return": ep_return,
                "episode_length": ep_length}
        new = HostState(next_return, next_length)
        return obs, new, reward, term, trunc, info

    def close(self):
        self.venv.close()


# The options of `HostVecEnv` a run may set (`--env-param NAME=VALUE`); the rest go to
# `gymnasium.make` (e.g. `hardcore=True` for BipedalWalker).
def make(env_id: str, num_envs: int, **options) -> tuple[HostVecEnv, HostParams]:
    env = HostVecEnv(env_id, num_envs, **options)
    return env, HostParams(env.max_steps_in_episode)
