"""Pure-JAX reinforcement-learning environments with gymnasium's ids and dynamics.

    >>> import envs, jax
    >>> env, params = envs.make("CartPole-v1")
    >>> obs, state = env.reset(jax.random.key(0), params)
    >>> obs, state, reward, terminated, truncated, info = env.step(jax.random.key(1), state, 1, params)

(An unrelated PyPI package, an environment-variable helper, also installs under the name `envs`;
do not install both in one environment.)
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import numpy as np

from envs.core import BatchEnv, Box, Discrete, Env, EnvParams, EnvState, Space
from envs._platform import avoid_cpu_deadlock as _avoid_cpu_deadlock

_avoid_cpu_deadlock()

_REGISTRY: dict[str, Callable[[], Env]] = {}
# prefix -> (maker(env_id, num_envs, **params) -> (BatchEnv, params), one line for --list-envs)
_FAMILIES: dict[str, tuple[Callable, str]] = {}


def register(env_id: str, factory: Callable[[], Env]) -> None:
    """Register an environment factory under `env_id`: `factory()` returns the env, whose
    `default_params`, rules (`success_rule`, `endings`) and renderer (`make_renderer`) come
    with it."""
    _REGISTRY[env_id] = factory


def register_family(prefix: str, maker: Callable, description: str) -> None:
    """Register the ids that start with `prefix` ('ALE/', 'gym:'): batch envs with host state
    (`envs.core.BatchEnv`), built for a number of envs by `maker(env_id, num_envs, **params)
    -> (env, params)`."""
    _FAMILIES[prefix] = (maker, description)


def list_envs() -> list[str]:
    """The registered environment ids, sorted."""
    return sorted(_REGISTRY)


def list_families() -> list[tuple[str, str]]:
    """(id pattern, description) of each registered family ('ALE/<Game>-v5', ...)."""
    return [(prefix, description) for prefix, (_, description) in _FAMILIES.items()]


def family_of(env_id: str) -> str | None:
    """The prefix of the family `env_id` belongs to, or None for a registered JAX env."""
    return next((p for p in _FAMILIES if env_id.startswith(p)), None)


def make(env_id: str, num_envs: int | None = None, **param_overrides) -> tuple[Env, EnvParams]:
    """Build a registered environment and its params, with some params overridden.

    A family's id ('ALE/Pong-v5', 'gym:BipedalWalker-v3') builds a batch env of `num_envs`
    envs (default 1); a registered JAX env ignores `num_envs` (the agent vmaps it).

    Raises a one-line ValueError naming the valid choices for an unknown id or param name, or
    naming the expected kind for a value of the wrong kind (text for a number, a number for a
    flag), or a value out of its range (`Env.check_params`).
    """
    family = family_of(env_id)
    if family is not None:
        return _FAMILIES[family][0](env_id, num_envs or 1, **param_overrides)
    if env_id not in _REGISTRY:
        raise ValueError(f"unknown env {env_id!r}; choose one of: {', '.join(list_envs())} "
                         f"or {', '.join(p + '...' for p in _FAMILIES)}")
    env = _REGISTRY[env_id]()
    params = env.default_params
    valid = [f.name for f in dataclasses.fields(params)]
    unknown = [k for k in param_overrides if k not in valid]
    if unknown:
        raise ValueError(
            f"unknown param {unknown[0]!r} for {env_id}; valid params: {', '.join(valid)}"
        )
    for name, value in param_overrides.items():
        _check_kind(env_id, name, getattr(params, name), value)
        _check_count(env_id, name, getattr(params, name), value)
    params = params.replace(**param_overrides)
    env.check_params(params)
    return env, params


def _check_kind(env_id: str, name: str, default, value) -> None:
    """A bool for a bool param and a number for a numeric one (arrays pass: a batch of params)."""
    if isinstance(value, (np.ndarray, jax.Array)):
        return
    if isinstance(default, bool):
        ok, kind = isinstance(value, (bool, np.bool_)), "true or false"
    elif isinstance(default, int):  # a length or a count: 1.5 steps is no episode length
        ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
        kind = "an integer"
    elif isinstance(default, float):
        ok = isinstance(value, (int, float, np.number)) and not isinstance(value, (bool, np.bool_))
        kind = "a number"
        # the env computes in float32: 1e40 is inf there
        if ok and not (np.isfinite(value) and abs(value) <= float(np.finfo(np.float32).max)):
            raise ValueError(f"param {name!r} of {env_id} must be finite in float32, "
                             f"got {value!r}")
    elif isinstance(default, tuple):  # a shape's points or a range: the same structure
        ok = isinstance(value, (tuple, list)) and np.shape(value) == np.shape(default)
        kind = f"a sequence of shape {np.shape(default)}"
    else:
        return
    if not ok:
        raise ValueError(f"param {name!r} of {env_id} must be {kind}, got {value!r}")


def _check_count(env_id: str, name: str, default, value) -> None:
    """Integer params are counts (>= 0); the episode length is at least one step. An env's
    other ranges are its own `check_params`'."""
    if isinstance(value, (np.ndarray, jax.Array)) or isinstance(default, bool) \
            or not isinstance(default, int):
        return
    low = 1 if name == "max_steps_in_episode" else 0
    if value < low:
        raise ValueError(f"param {name!r} of {env_id} must be >= {low}, got {value}")


def _register_builtin() -> None:
    from envs import classic

    register("CartPole-v1", classic.CartPole)
    register("Acrobot-v1", classic.Acrobot)
    register("MountainCar-v0", classic.MountainCar)
    register("MountainCarContinuous-v0", classic.MountainCarContinuous)
    register("Pendulum-v1", classic.Pendulum)

    from envs import lander

    register("LunarLander-v3", lander.LunarLander)
    register("LunarLanderContinuous-v3", lander.LunarLanderContinuous)
    register("MarsLander-v0", lander.MarsLander)
    register("MarsLanderContinuous-v0", lander.MarsLanderContinuous)

    # Brax robots: brax itself is imported only when one is built (it is slow to import).
    from envs.brax import BRAX_ENVS, BraxEnv

    for env_id in BRAX_ENVS:
        register(env_id, functools.partial(BraxEnv, env_id))

    # Batch envs with host state, by prefix; their packages are imported when one is built.
    from envs import atari, gym_import

    register_family("ALE/", atari.make, "ALE/<Game>-v5      Atari through ale-py (pip install -e "
                    f"'.[atari]'): {', '.join(atari.AtariVecEnv.trains_with)}")
    register_family(gym_import.PREFIX, gym_import.make, "gym:<gymnasium id> any gymnasium env, "
                    "stepped on the host (slow)")


_register_builtin()

__all__ = [
    "BatchEnv",
    "Box",
    "Discrete",
    "Env",
    "EnvParams",
    "EnvState",
    "Space",
    "family_of",
    "list_envs",
    "list_families",
    "make",
    "register",
    "register_family",
]
