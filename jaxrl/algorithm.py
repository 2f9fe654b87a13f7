"""The Algorithm record and typed config fields: what the loop and the agents both speak.

The loop (`jaxrl.loop`) drives any `Algorithm`; an agent (`jaxrl.agents.*`) builds one. Neither
imports the other: both import this module.

A config is a frozen dataclass whose fields are made with `field`. Its float fields, less the
`static` ones, are hyper-parameter *leaves*: `hyperparams(config)` puts them in the training
state, so a sweep or a population vmaps over them and compiles once. `field`'s `low` / `high`
bounds are checked before a run starts (`jaxrl.config.validate`), in one line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp


def field(default, help: str, static: bool = False, low: float | None = None,
          high: float | None = None, low_open: bool = False, choices: tuple | None = None,
          empty_ok: bool = False, **kw):
    """A config field with its `--help` text.

    static: a float that shapes the program (what state it keeps), so it is not a traced
        hyper-parameter and cannot be swept.
    low, high: the valid range (inclusive; `low_open`: `low` itself excluded), checked before a
        run starts. Integers are positive unless the config lists them in `zero_means_unset`.
    choices: the values a string field may take, checked before a run starts.
    empty_ok: a tuple of layer widths that may be empty (it then means another field's).
    """
    metadata = {"help": help, "static": static, "low": low, "high": high, "low_open": low_open,
                "choices": choices, "empty_ok": empty_ok}
    return dataclasses.field(default=default, metadata=metadata, **kw)


def hyperparams(config) -> dict[str, jax.Array]:
    """The float fields of a config, less the static ones: they live in the training state as
    pytree leaves, so runs can be vmapped over them (a sweep compiles once). Everything else is
    static."""
    return {
        f.name: jnp.float32(getattr(config, f.name))
        for f in dataclasses.fields(config)
        if isinstance(getattr(config, f.name), float) and not f.metadata.get("static")
    }


def out_of_range(f: dataclasses.Field, value) -> str | None:
    """Why `value` is outside field `f`'s declared range ("must be > 0"), or None."""
    low, high, low_open = (f.metadata.get(k) for k in ("low", "high", "low_open"))
    if low is not None and (value <= low if low_open else value < low):
        if high is None:
            return f"must be {'>' if low_open else '>='} {low:g}"
    elif high is None or value <= high:
        return None
    return f"must be in {'(' if low_open else '['}{low:g}, {high:g}]"


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """An agent as pure functions; the loop drives it and knows nothing else about it.

    init(key, hp=None) -> state             hp: a dict of float leaves (defaults from the config)
    update(state) -> (state, metrics)        one iteration: act in num_envs envs, learn
    act(params, obs, key, greedy) -> action  obs: [*obs_shape] (vmap for batches)
    policy_params(state) -> params           what `act` needs, for evaluation and export

    Metric names tell the loop how to reduce them over a chunk: counts and `*_sum` are added,
    `*_max` maxed, the rest averaged (`jaxrl.loop.reduce_metrics`).
    """

    name: str
    config: Any
    init: Callable
    update: Callable
    act: Callable
    policy_params: Callable
    steps_per_update: int  # env steps of one `update` (all envs together)
    vmap_seeds: bool = True  # False where the env is a batch env with host state (Atari)


def make_algorithm(name: str, config, vec_env, *, init: Callable, update: Callable,
                   act: Callable, policy_params: Callable, steps_per_update: int) -> Algorithm:
    """The Algorithm record of an agent that steps `vec_env` (an `envs.core.BatchEnv`): seeds
    are vmapped unless the env keeps host state (its emulators live in this process)."""
    return Algorithm(name=name, config=config, init=init, update=update, act=act,
                     policy_params=policy_params, steps_per_update=steps_per_update,
                     vmap_seeds=not vec_env.host_state)
