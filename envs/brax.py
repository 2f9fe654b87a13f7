"""Brax robots (Ant first) behind our env contract; the default physics backend is MJX.

    env, params = envs.make("brax-ant")                     # MuJoCo XLA
    env, params = envs.make("brax-ant", backend="positional")

What the adapter adds to a Brax env:
- **terminated vs truncated**: Brax's `done` (the robot became unhealthy) is `terminated`; the
  1000-step limit is `truncated`, from our base class, like gymnasium's TimeLimit;
- **a real auto-reset**: our `Env.step` draws a fresh initial state with the step's reset key
  (Brax's own AutoResetWrapper reuses one cached initial state per env) and keeps the last
  observation in `info["final_obs"]`;
- our keys: Brax takes raw uint32 keys, so typed keys are unwrapped.

brax and mujoco-mjx are dependencies of the project, imported only when one of these envs is
built (brax is slow to import). Brax's deprecation notice ("not actively being maintained") and jaxopt's
are filtered, and mujoco's notice that its optional warp backend is missing is silenced.
"""

from __future__ import annotations

import contextlib
import functools
import io
import warnings
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Box, Env, EnvParams, EnvState

# our id -> Brax's env name
BRAX_ENVS = {
    "brax-ant": "ant",
    "brax-halfcheetah": "halfcheetah",
    "brax-hopper": "hopper",
    "brax-humanoid": "humanoid",
    "brax-fast": "fast",  # Brax's trivial test env: cheap enough for CPU tests
}
BACKENDS = ("mjx", "generalized", "positional", "spring")


@contextlib.contextmanager
def quiet_brax():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*not actively being maintained.*")
        warnings.filterwarnings("ignore", message=".*JAXopt is no longer maintained.*")
        warnings.filterwarnings("ignore", category=DeprecationWarning, module="brax")
        with contextlib.redirect_stdout(io.StringIO()):  # "Failed to import warp: ..."
            yield


@functools.cache
def _brax_env(name: str, backend: str, kwargs: tuple = ()):
    with quiet_brax():
        try:
            from brax import envs as brax_envs
        except ImportError as e:
            raise ImportError(f"Brax envs need brax and mujoco-mjx (pip install brax "
                              f"mujoco-mjx): {e}") from None
        if name == "fast":  # no physics backend
            return brax_envs.get_environment(name, **dict(kwargs))
        return brax_envs.get_environment(name, backend=backend, **dict(kwargs))


@functools.cache
def _observation_size(env) -> int:
    # Brax's `observation_size` runs the env's reset op by op to read one shape (the Ant: ~1,000
    # small XLA compiles, ~30 s on a CPU); its abstract evaluation gives the shape, compiling
    # nothing. `env` is one of `_brax_env`'s cached instances.
    with quiet_brax():
        return jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs.shape[-1]


@struct.dataclass
class BraxParams(EnvParams):
    max_steps_in_episode: int = 1000
    backend: str = struct.field(pytree_node=False, default="mjx")
    # Keyword arguments of the Brax env's constructor, as ((name, value), ...), e.g.
    # (("terminate_when_unhealthy", False),) or (("healthy_z_range", (0.3, 1.0)),).
    brax_kwargs: tuple = struct.field(pytree_node=False, default=())


@struct.dataclass
class BraxEnvState(EnvState):
    brax: Any  # brax.envs.base.State: physics state, obs, reward, done, metrics


def _raw_key(key):
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


class BraxEnv(Env):
    """A Brax env (`BRAX_ENVS`) with our reset/step contract."""

    def __init__(self, env_id: str):
        if env_id not in BRAX_ENVS:
            raise ValueError(f"unknown Brax env {env_id!r}; choose one of {', '.join(BRAX_ENVS)}")
        self.id = env_id
        self.brax_name = BRAX_ENVS[env_id]

    @property
    def default_params(self) -> BraxParams:
        return BraxParams()

    def check_params(self, params: BraxParams) -> None:
        if params.backend not in BACKENDS:
            raise ValueError(f"param 'backend' of {self.id} must be one of "
                             f"{', '.join(BACKENDS)}, got {params.backend!r}")

    def brax_env(self, params: BraxParams):
        if params.backend not in BACKENDS:
            raise ValueError(f"unknown Brax backend {params.backend!r}; choose one of "
                             f"{', '.join(BACKENDS)}")
        return _brax_env(self.brax_name, params.backend, tuple(params.brax_kwargs))

    def reset_env(self, key, params):
        state = self.brax_env(params).reset(_raw_key(key))
        return state.obs, BraxEnvState(time=jnp.int32(0), brax=state)

    def step_env(self, key, state, action, params):
        nxt = self.brax_env(params).step(state.brax, jnp.asarray(action, jnp.float32))
        terminated = nxt.done > 0.5
        return nxt.obs, BraxEnvState(time=state.time + 1, brax=nxt), nxt.reward, terminated, {}

    def reset_batch_fraction(self, params):
        # A Brax reset runs the pipeline's forward pass: computed for every env on every step,
        # it cost ~20% of the Ant's step on the CPU. Reset only the envs that ended, 1/16 of
        # the batch per round.
        return 1 / 16

    def observation_space(self, params):
        return Box(-jnp.inf, jnp.inf, (_observation_size(self.brax_env(params)),))

    def action_space(self, params):
        return Box(-1.0, 1.0, (self.brax_env(params).action_size,), bounded=True)
