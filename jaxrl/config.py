"""Typed run configuration: the algorithm registry, tuned presets, validation with one-line errors.

A run is described by a `RunConfig` (what to train, for how long, where to write) plus the
algorithm's own config dataclass (its hyper-parameters). Both are plain dataclasses, written to
`config.json` in the run folder, from which `--config` re-creates the same run.
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import importlib
import math
import os
from typing import Any

import envs
from envs.core import BatchEnv, Box, Discrete
from jaxrl.algorithm import hyperparams, out_of_range

# name -> (module, config class, action spaces it supports, one-line description)
ALGORITHMS: dict[str, tuple[str, str, tuple[str, ...], str]] = {
    "ppo": ("jaxrl.agents.ppo", "PPOConfig", ("discrete", "continuous"),
            "proximal policy optimisation (clipped surrogate)"),
    "a2c": ("jaxrl.agents.a2c", "A2CConfig", ("discrete", "continuous"),
            "synchronous advantage actor-critic"),
    "reinforce": ("jaxrl.agents.reinforce", "ReinforceConfig", ("discrete", "continuous"),
                  "Monte-Carlo policy gradient with a baseline"),
    "a3c": ("jaxrl.agents.a3c", "A3CConfig", ("discrete", "continuous"),
            "asynchronous advantage actor-critic, emulated with real staleness"),
    "dqn": ("jaxrl.agents.dqn", "DQNConfig", ("discrete",), "deep Q-network, double / dueling"),
    "ddpg": ("jaxrl.agents.ddpg", "DDPGConfig", ("continuous",),
             "deep deterministic policy gradient"),
    "td3": ("jaxrl.agents.td3", "TD3Config", ("continuous",),
            "twin delayed DDPG (twin critics, target smoothing, delayed actor)"),
    "sac": ("jaxrl.agents.sac", "SACConfig", ("continuous",),
            "soft actor-critic (squashed Gaussian, twin critics, tuned temperature)"),
}

DEFAULT_ALGO = "ppo"
DEFAULT_ENV = "CartPole-v1"

PRESET_DIR = os.path.join(os.path.dirname(__file__), "presets")


@functools.lru_cache(maxsize=1)
def load_presets() -> dict[tuple[str, str], dict[str, Any]]:
    """Every preset file's settings, `{(algo, env_id or pattern): {setting: value}}`: one YAML
    file per env family in jaxrl/presets/, `{env_id: {algo: {setting: value}}}`, where a
    setting is `total_steps`, a hyper-parameter of the algo's config, or `env_params`."""
    import yaml

    presets: dict[tuple[str, str], dict[str, Any]] = {}
    for path in sorted(glob.glob(os.path.join(PRESET_DIR, "*.yaml"))):
        with open(path) as f:
            for env_id, by_algo in (yaml.safe_load(f) or {}).items():
                for algo, values in by_algo.items():
                    if (algo, env_id) in presets:
                        raise ValueError(f"{path}: a second preset for {algo} on {env_id}")
                    presets[(algo, env_id)] = dict(values)
    return presets


DEFAULT_TOTAL_STEPS = 500_000


class ConfigError(ValueError):
    """A bad configuration; its message is one line meant for the user."""


@dataclasses.dataclass
class RunConfig:
    algo: str = DEFAULT_ALGO
    env: str = DEFAULT_ENV
    env_params: dict = dataclasses.field(default_factory=dict)
    num_seeds: int = 1
    total_steps: int | None = None  # per seed; None = the preset's
    seed: int = 0
    chunk_updates: int = 0  # updates per jitted chunk; 0 = about 20 chunks per run
    scan_unroll: int = 1  # updates per iteration of the chunk's loop (lax.scan's unroll)
    eval_episodes: int = 32
    checkpoint_every: int = 5  # chunks between checkpoints (and always after the last chunk)
    keep_checkpoints: int = 3
    sweep: dict = dataclasses.field(default_factory=dict)  # {float hyper-parameter: [values]}
    devices: str = "1"  # "all" or N: shard runs (or one run's envs) over N devices
    time_limit: float = 0.0  # seconds of wall-clock (compile included); 0 = none
    keep_best: bool = False  # keep each seed's best policy so far (jaxrl.best)
    # > 0: score each chunk's policy by this many greedy episodes of its own (implies
    # keep_best); 0: by the chunk's training episodes
    keep_best_episodes: int = 0
    out: str | None = None
    # Population-based training (jaxrl.pbt): pbt members per seed (0: off), exploiting every
    # pbt_interval chunks; pbt_schedule: replay a PBT member's schedule (pbt_schedule.json).
    pbt: int = 0
    pbt_interval: int = 2
    pbt_fraction: float = 0.25
    pbt_perturb: tuple = (0.8, 1.25)
    pbt_resample: float = 0.25
    pbt_fields: tuple = ()
    pbt_ranges: dict = dataclasses.field(default_factory=dict)  # {name: (low, high)}
    pbt_schedule: str | None = None
    # > 0: rank PBT members by this many greedy episodes each (keys of their own per exploit,
    # never the final evaluation's); 0: by the interval's training episodes
    pbt_eval_episodes: int = 0


def algo_module(name: str):
    if name not in ALGORITHMS:
        raise ConfigError(f"unknown algo {name!r}; choose one of: {', '.join(ALGORITHMS)}")
    return importlib.import_module(ALGORITHMS[name][0])


def algo_config_class(name: str):
    return getattr(algo_module(name), ALGORITHMS[name][1])


def preset(algo: str, env_id: str) -> dict[str, Any]:
    """The tuned settings of `algo` on `env_id` ({} if none): an exact id's, else its family's
    pattern's ('ALE/*')."""
    presets = load_presets()
    family = envs.family_of(env_id)
    if (algo, env_id) not in presets and family is not None:
        return dict(presets.get((algo, family + "*"), {}))
    return dict(presets.get((algo, env_id), {}))


def make_env(run: RunConfig, num_envs: int | None = None):
    """(env, params) of a run (`envs.make`; a family's batch env is built for the agent's
    `num_envs`)."""
    try:
        return envs.make(run.env, num_envs, **run.env_params)
    except (ValueError, ImportError) as e:
        raise ConfigError(str(e).splitlines()[0]) from None


def _validate_batch_env(run: RunConfig, env: BatchEnv) -> None:
    trains_with = env.trains_with
    if trains_with is not None and run.algo not in trains_with:
        raise ConfigError(f"{run.algo} does not train on {env.kind} yet; use --algo "
                          f"{' or '.join(trains_with)}")
    if run.algo == "a3c":
        raise ConfigError("a3c steps its own envs per actor; it needs a JAX env")
    if run.num_seeds != 1 or run.sweep or run.devices != "1":
        raise ConfigError(f"{env.kind} runs one seed per process (its envs are host state): "
                          "--num-seeds 1, no --sweep, --devices 1")


# Integer hyper-parameters whose 0 means "not set, use the other option" (see their --help).
ZERO_MEANS_UNSET = ("exploration_steps",)


# The training program counts steps, updates and indices in int32.
INT_MAX = 2**31 - 1


def _check_int_ranges(run: RunConfig, algo_cfg) -> None:
    """Every integer of the run and of the algorithm's config fits the program's int32."""
    for obj in (run, algo_cfg):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, int) and not isinstance(v, bool) and abs(v) > INT_MAX:
                    raise ConfigError(f"--{f.name.replace('_', '-')} must be at most {INT_MAX:,} "
                                      f"(the training program counts in int32), got {v:,}")


def _validate_pbt(run: RunConfig, algo_cfg, batch: bool) -> None:
    if run.pbt_eval_episodes < 0:
        raise ConfigError(f"--pbt-eval-episodes must be >= 0, got {run.pbt_eval_episodes}")
    if run.pbt_eval_episodes and not run.pbt:
        raise ConfigError("--pbt-eval-episodes ranks the members of a --pbt population: give "
                          "--pbt N too")
    if not (run.pbt or run.pbt_schedule):
        return
    from jaxrl import pbt

    if run.pbt and run.pbt_schedule:
        raise ConfigError("--pbt searches a schedule and --pbt-schedule replays one: not both")
    if run.sweep:
        raise ConfigError("--pbt and --pbt-schedule do not combine with --sweep (a population "
                          "is its own grid: give the ranges with --pbt-range)")
    if batch:
        raise ConfigError(f"--pbt needs a JAX env ({run.env} is a batch env: one run per "
                          "process)")
    if run.pbt_schedule:
        schedule = _pbt_call(lambda: pbt.Schedule.load(run.pbt_schedule))
        bad = [k for s in schedule.segments for k in s
               if k != "from_chunk" and k not in hyperparams(algo_cfg)]
        if bad:
            raise ConfigError(f"--pbt-schedule {run.pbt_schedule}: {bad[0]!r} is not a float "
                              f"hyper-parameter of {run.algo}")
        return
    if run.pbt < 2:
        raise ConfigError(f"--pbt needs at least 2 members per seed, got {run.pbt}")
    if run.pbt_interval < 1:
        raise ConfigError(f"--pbt-interval must be >= 1 chunk, got {run.pbt_interval}")
    if not 0.0 < run.pbt_fraction <= 0.5:
        raise ConfigError(f"--pbt-fraction must be in (0, 0.5], got {run.pbt_fraction}")
    if not 0.0 <= run.pbt_resample <= 1.0:
        raise ConfigError(f"--pbt-resample must be in [0, 1], got {run.pbt_resample}")
    if not run.pbt_perturb or not all(math.isfinite(f) and f > 0 for f in run.pbt_perturb):
        raise ConfigError(f"--pbt-perturb needs positive factors, got {run.pbt_perturb}")
    _pbt_call(lambda: pbt.search_space(algo_cfg, run.pbt_fields, run.pbt_ranges))


def _pbt_call(fn):
    from jaxrl import pbt

    try:
        return fn()
    except pbt.PBTError as e:
        raise ConfigError(str(e)) from None


def validate(run: RunConfig, algo_cfg) -> None:
    """Raise ConfigError (one line) for anything that cannot run."""
    algo_module(run.algo)
    _check_int_ranges(run, algo_cfg)
    env, env_params = make_env(run, getattr(algo_cfg, "num_envs", None))
    try:
        if isinstance(env, BatchEnv):
            _validate_batch_env(run, env)
        _validate(run, algo_cfg, env, env_params)
    finally:
        if isinstance(env, BatchEnv):  # an Atari pool: the run builds its own
            env.close()


def _validate(run: RunConfig, algo_cfg, env, env_params) -> None:
    for name in ("num_seeds", "eval_episodes", "keep_checkpoints"):
        if getattr(run, name) <= 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be positive, got {getattr(run, name)}")
    if run.total_steps is not None and run.total_steps <= 0:
        raise ConfigError(f"--total-steps must be positive, got {run.total_steps}")
    from jaxrl import sharding

    try:
        n_devices = len(sharding.devices(run.devices))
    except sharding.ShardingError as e:
        raise ConfigError(str(e)) from None
    runs = run.num_seeds
    for values in run.sweep.values():
        runs *= max(len(values), 1)
    if n_devices > 1 and runs > 1 and runs % n_devices:
        raise ConfigError(f"--devices {run.devices}: {runs} runs do not split evenly over "
                          f"{n_devices} devices")
    if n_devices > 1 and runs == 1 and getattr(algo_cfg, "num_envs", n_devices) % n_devices:
        raise ConfigError(f"--devices {run.devices}: one run's {algo_cfg.num_envs} envs do not "
                          f"split evenly over {n_devices} devices")
    if not run.time_limit >= 0:
        raise ConfigError(f"--time-limit must be >= 0 seconds (0: none), got {run.time_limit}")
    if run.scan_unroll < 1:
        raise ConfigError(f"--scan-unroll must be >= 1, got {run.scan_unroll}")
    batch = isinstance(env, BatchEnv)
    if run.keep_best_episodes and batch:
        raise ConfigError(f"--keep-best-episodes plays JAX envs; {run.env} is a batch-level env "
                          "(use --keep-best alone: its training episodes score it)")
    for name in ("chunk_updates", "checkpoint_every", "keep_best_episodes"):
        if getattr(run, name) < 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(run, name)}")
    space = env.action_space if batch else env.action_space(env_params)
    kind = "discrete" if isinstance(space, Discrete) else "continuous"
    if isinstance(space, Box) and len(space.shape) != 1:
        raise ConfigError(f"{run.env} has a {space.shape}-shaped action space; only vectors work")
    obs_space = env.observation_space if batch else env.observation_space(env_params)
    if getattr(algo_cfg, "stacked_forward", False) and len(obs_space.shape) == 3:
        raise ConfigError("--stacked-forward works with MLP nets only; image observations use "
                          "the Nature CNN")
    if kind not in ALGORITHMS[run.algo][2]:
        other = "continuous" if kind == "discrete" else "discrete"
        raise ConfigError(
            f"{run.algo} needs a {other} action space but {run.env} has a {kind} one"
        )
    zero_means_unset = ZERO_MEANS_UNSET + getattr(algo_cfg, "zero_means_unset", ())
    for f in dataclasses.fields(algo_cfg):
        value = getattr(algo_cfg, f.name)
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            continue
        if isinstance(value, int) and f.name in zero_means_unset and value < 0:
            raise ConfigError(f"{flag} must be >= 0 (0: unset), got {value}")
        if isinstance(value, int) and f.name not in zero_means_unset and value <= 0:
            raise ConfigError(f"{flag} must be positive, got {value}")
        if isinstance(value, float):
            if value != value or value in (float("inf"), float("-inf")):
                raise ConfigError(f"{flag} must be finite, got {value}")
            why = out_of_range(f, value)  # the range the field declares (jaxrl.algorithm.field)
            if why:
                raise ConfigError(f"{flag} {why}, got {value}")
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{flag} must be one of {', '.join(choices)}, got {value!r}")
        if isinstance(value, tuple) and ((not value and not f.metadata.get("empty_ok"))
                                         or any(w <= 0 for w in value)):
            raise ConfigError(f"{flag} needs positive layer widths, got {value}")
    if hasattr(algo_cfg, "activation"):
        from jaxrl.networks import ACTIVATIONS

        if algo_cfg.activation not in ACTIVATIONS:
            raise ConfigError(
                f"--activation must be one of {', '.join(ACTIVATIONS)}, got {algo_cfg.activation!r}"
            )
    if hasattr(algo_cfg, "optimizer"):
        from jaxrl.agents.common import OPTIMIZERS

        if algo_cfg.optimizer not in OPTIMIZERS:
            raise ConfigError(
                f"--optimizer must be one of {', '.join(OPTIMIZERS)}, got {algo_cfg.optimizer!r}")
    _validate_pbt(run, algo_cfg, batch)
    floats = set(hyperparams(algo_cfg))
    for name, values in run.sweep.items():
        if name not in floats:
            raise ConfigError(f"--sweep {name}: only float hyper-parameters of {run.algo} can be "
                              f"swept: {', '.join(sorted(floats))}")
        if len(values) < 1 or len(set(values)) != len(values):
            raise ConfigError(f"--sweep {name} needs distinct values, got {values}")
    if run.sweep:
        import itertools

        for combo in itertools.product(*run.sweep.values()):
            member = dataclasses.replace(algo_cfg, **dict(zip(run.sweep, combo)))
            validate(dataclasses.replace(run, sweep={}), member)
    # Algorithm-specific checks live in each agent's `make`; surface them as ConfigError.
    try:
        algo_module(run.algo).make(env, env_params, algo_cfg, total_steps=run.total_steps)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e).splitlines()[0]) from None
