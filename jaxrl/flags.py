"""The flags of a run: `argv` -> (RunConfig, the algorithm's config), one-line errors.

The command line (`python -m jaxrl.train`), `python -m jaxrl.evaluate` (which re-reads a run
folder's config.json) and the benchmarks (which build runs from flag lists) all parse here.
Precedence: the config dataclass defaults < the preset for (algo, env) < a --config file <
the flags.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re

from jaxrl.config import (
    ALGORITHMS,
    DEFAULT_ALGO,
    DEFAULT_ENV,
    DEFAULT_TOTAL_STEPS,
    ConfigError,
    RunConfig,
    algo_config_class,
    algo_module,
    preset,
)

RUN_FLAGS = {
    "algo": (str, f"algorithm: {', '.join(ALGORITHMS)}"),
    "env": (str, "environment id (see --list-envs)"),
    "num_seeds": (int, "independent seeds trained together in one jitted program"),
    "total_steps": (int, "env steps per seed"),
    "seed": (int, "base random seed; seed i of a run uses fold_in(seed, i)"),
    "chunk_updates": (int, "updates per jitted chunk between host logging (0: ~20 chunks)"),
    "scan_unroll": (int, "updates per iteration of the chunk's loop: > 1 unrolls lax.scan, "
                         "fewer loop iterations (and kernel launches on a GPU) for a longer "
                         "compile"),
    "eval_episodes": (int, "greedy evaluation episodes per seed at the end"),
    "checkpoint_every": (int, "chunks between checkpoints of the full training state "
                              "(one is always written after the last chunk; 0: only then)"),
    "keep_checkpoints": (int, "how many of the newest checkpoints to keep"),
    "devices": (str, "'all' or N: shard the seeds (or one seed's envs) over that many devices "
                     "with jax.sharding"),
    "time_limit": (float, "stop after the last chunk expected to end within this many "
                          "seconds of wall-clock, compile included, then evaluate (0: no "
                          "limit); checked between chunks (see --chunk-updates)"),
    "keep_best_episodes": (int, "with N > 0, --keep-best scores each chunk's policy by N "
                                "greedy episodes of its own (keys of their own per chunk, never "
                                "the final evaluation's) instead of the chunk's training "
                                "episodes; implies --keep-best"),
    "out": (str, "run folder (default runs/<env>_<algo>_<time>)"),
    "pbt": (int, "population-based training: N members per seed in one program, the bottom "
                 "ones copying the state of the top ones and perturbing their hyper-parameters "
                 "every --pbt-interval chunks; writes pbt.csv, pbt.png and the best member's "
                 "pbt_schedule.json (0: off)"),
    "pbt_interval": (int, "chunks between PBT exploit steps"),
    "pbt_fraction": (float, "share of each population copied (bottom) and copied from (top)"),
    "pbt_resample": (float, "chance that an explored hyper-parameter is drawn afresh from its "
                            "range instead of perturbed"),
    "pbt_eval_episodes": (int, "with N > 0, PBT ranks each population's members by N greedy "
                               "episodes each at every exploit (keys of their own, never the "
                               "final evaluation's) instead of the interval's training "
                               "episodes (0)"),
    "pbt_schedule": (str, "replay a PBT member's hyper-parameter schedule (a run folder's "
                          "pbt_schedule.json) as fixed settings on fresh seeds"),
}
# Several processes (hosts): jax.distributed; also read from JAX_COORDINATOR_ADDRESS,
# JAX_NUM_PROCESSES and JAX_PROCESS_ID.
DISTRIBUTED_FLAGS = ("--coordinator", "--num-processes", "--process-id")

def _parse_value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def _tuple_of_ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.replace(" ", "").split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")


_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def join_negative_values(argv: list[str]) -> list[str]:
    """`--lr -1e-3` -> `--lr=-1e-3`: argparse takes a token like -1e-3 for a flag (it knows only
    plain negative numbers), so the value would be missing; joined, it reaches the check of its
    range instead."""
    out: list[str] = []
    for token in argv:
        if out and _NUMBER.match(token) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors raise ConfigError: the CLIs print them as one line and exit 2."""

    def error(self, message):  # one line, exit code 2
        raise ConfigError(message)


def build_parser(algo: str, env: str = DEFAULT_ENV) -> argparse.ArgumentParser:
    """The parser of a run of `algo`; its --help shows the values a run on `env` uses (the
    preset's where there is one)."""
    cfg_cls = algo_config_class(algo)
    tuned = preset(algo, env)
    p = OneLineParser(
        prog="python -m jaxrl.train",
        description="Train a jaxrl agent on a JAX environment, vmapped over seeds. With no "
        "arguments: PPO on CartPole-v1, then a greedy evaluation and a run folder with "
        "config.json, metrics.csv, learning_curve.png and summary.json.",
        epilog="Algorithms: " + "; ".join(f"{k} ({v[3]})" for k, v in ALGORITHMS.items())
        + ". Use --algo NAME --help for that algorithm's hyper-parameters.",
        argument_default=argparse.SUPPRESS,
        allow_abbrev=False,
    )
    run = p.add_argument_group("run")
    defaults = RunConfig()
    for name, (typ, help_) in RUN_FLAGS.items():
        default = tuned.get(name, DEFAULT_TOTAL_STEPS) if name == "total_steps" \
            else getattr(defaults, name)
        suffix = "" if default is None else f" (default: {default}" + \
            (f", the {algo} preset for {env})" if name in tuned else ")")
        run.add_argument("--" + name.replace("_", "-"), type=typ, help=help_ + suffix)
    run.add_argument("--sweep", action="append", metavar="NAME=V1,V2,...",
                     help="train a grid over float hyper-parameters in one jitted program, "
                     "e.g. --sweep lr=1e-3,3e-4 --sweep gamma=0.99,0.995 (repeatable); "
                     "writes sweep.csv and sweep.png")
    run.add_argument("--pbt-fields", metavar="NAME,NAME", help="the float hyper-parameters "
                     "PBT searches (default: the agent's learning rates, entropy and noise "
                     "coefficients, gamma and GAE lambda)")
    run.add_argument("--pbt-range", action="append", metavar="NAME=LOW,HIGH",
                     help="a searched hyper-parameter's range: the initial members span it and "
                     "explore stays in it (default: x/10..10x around the config's value, on "
                     "1 - x for a discount); repeatable, adds NAME to the searched fields")
    run.add_argument("--pbt-perturb", metavar="F1,F2", help="the factors a perturbation "
                     "multiplies by, on the parameter's scale (default: 0.8,1.25)")
    run.add_argument("--env-param", action="append", metavar="NAME=VALUE",
                     help="override an env param, e.g. --env-param gravity=9.81 (repeatable)")
    run.add_argument("--config", help="JSON or YAML file of a run (e.g. a run folder's "
                     "config.json); flags override its values")
    run.add_argument("--tensorboard", action="store_true",
                     help="also write TensorBoard event files to RUN_DIR/tensorboard "
                     "(needs tensorboardX: pip install tensorboardX)")
    run.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its "
                     "last checkpoint to its original budget (other flags: --quiet, --devices, "
                     "--time-limit for the resumed run)")
    run.add_argument("--keep-best", action="store_true",
                     help="also keep each seed's best policy so far, by the success rate and "
                     "then the mean return of each chunk's training episodes (or, with "
                     "--keep-best-episodes N, of N greedy episodes of each chunk's policy), in "
                     "RUN_DIR/best_policy.msgpack, and evaluate it at the end as well "
                     "(summary.json's best_policy; python -m jaxrl.evaluate RUN_DIR --best)")
    run.add_argument("--quiet", action="store_true",
                     help="no progress bar, only the summary (warnings still go to stderr)")
    run.add_argument("--no-compile-cache", action="store_true",
                     help="compile from scratch: do not use (or fill) the per-user cache of "
                          "compiled programs that makes a second run of a program start at once "
                          "($JAXRL_CACHE_DIR, else ~/.cache/jaxrl/xla)")
    run.add_argument("--coordinator", metavar="HOST:PORT", help="multi-host: the address of "
                     "process 0, for jax.distributed (or JAX_COORDINATOR_ADDRESS)")
    run.add_argument("--num-processes", type=int, help="multi-host: how many processes")
    run.add_argument("--process-id", type=int, help="multi-host: this process's index")
    run.add_argument("--list-envs", action="store_true", help="print the env ids and exit")
    hp = p.add_argument_group(f"{algo} hyper-parameters" + (
        f" (defaults: the {algo} preset for {env}, else the config's)" if tuned else ""))
    for f in dataclasses.fields(cfg_cls):
        flag = "--" + f.name.replace("_", "-")
        value = tuned.get(f.name, f.default)
        if isinstance(value, list):
            value = tuple(value)
        help_ = f"{f.metadata.get('help', '')} (default: {value})"
        if f.type in ("bool", bool):
            hp.add_argument(flag, action=argparse.BooleanOptionalAction, help=help_)
        elif isinstance(f.default, tuple):
            hp.add_argument(flag, type=_tuple_of_ints, help=help_ + "; comma-separated")
        else:
            typ = {"int": int, "float": float, "str": str}.get(f.type, type(f.default))
            hp.add_argument(flag, type=typ, help=help_)
    return p


def _numbers(text: str, flag: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{flag} expects comma-separated numbers, got {text!r}") from None
    return values


def _parse_pbt_flags(args: dict, file_values: dict, run_values: dict) -> None:
    """--pbt-fields, --pbt-range (repeatable) and --pbt-perturb into the run's values."""
    if "pbt_fields" in args:
        run_values["pbt_fields"] = tuple(f.strip().replace("-", "_")
                                         for f in args["pbt_fields"].split(",") if f.strip())
    elif "pbt_fields" in file_values:
        run_values["pbt_fields"] = tuple(file_values["pbt_fields"])
    ranges = {k: tuple(v) for k, v in file_values.get("pbt_ranges", {}).items()}
    for item in args.get("pbt_range", []) or []:
        name, _, values = item.partition("=")
        bounds = _numbers(values, "--pbt-range") if values else ()
        if not name or len(bounds) != 2:
            raise ConfigError(f"--pbt-range expects NAME=LOW,HIGH, got {item!r}")
        ranges[name.replace("-", "_")] = bounds
    run_values["pbt_ranges"] = ranges
    if "pbt_perturb" in args:
        run_values["pbt_perturb"] = _numbers(args["pbt_perturb"], "--pbt-perturb")
    elif "pbt_perturb" in file_values:
        run_values["pbt_perturb"] = tuple(file_values["pbt_perturb"])


def parse_args(argv: list[str]) -> tuple[RunConfig, object, dict]:
    """argv -> (RunConfig, algo config, extra {quiet, list_envs}). Raises ConfigError."""
    argv = join_negative_values(argv)
    pre = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS,
                                  allow_abbrev=False)
    pre.add_argument("--algo")
    pre.add_argument("--env")
    pre.add_argument("--config")
    pre.add_argument("--resume")
    known, _ = pre.parse_known_args(argv)
    file_values: dict = {}
    resume = getattr(known, "resume", None)
    if resume:
        allowed = ("--resume", "--quiet", "--devices", "--time-limit", "--no-compile-cache",
                   *DISTRIBUTED_FLAGS)
        others = [a for a in argv if a.startswith("--") and a.split("=")[0] not in allowed]
        if others:
            raise ConfigError(f"--resume takes no other flags than --quiet, --devices, "
                              f"--time-limit and the multi-host ones, got {others[0]}")
        if not os.path.isfile(os.path.join(resume, "config.json")):
            raise ConfigError(f"--resume {resume}: no config.json there, so no run to resume")
        known.config = os.path.join(resume, "config.json")
    if getattr(known, "config", None):
        try:
            with open(known.config) as f:
                if known.config.endswith((".yaml", ".yml")):
                    import yaml

                    file_values = yaml.safe_load(f)
                else:
                    file_values = json.load(f)
        except Exception as e:  # OSError, JSON or YAML syntax: one line either way
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ConfigError(f"cannot read --config {known.config}: {msg}") from None
        if not isinstance(file_values, dict):
            raise ConfigError(f"--config {known.config} must hold a JSON object")
    algo = getattr(known, "algo", None) or file_values.get("algo", DEFAULT_ALGO)
    algo_module(algo)  # unknown algo -> ConfigError
    env = getattr(known, "env", None) or file_values.get("env", DEFAULT_ENV)
    args = vars(build_parser(algo, env).parse_args(argv))

    # Precedence: dataclass defaults < preset < config file < flags.
    run_fields = {f.name for f in dataclasses.fields(RunConfig)}
    run_values = {k: v for k, v in file_values.items() if k in run_fields}
    run_values.update({k: v for k, v in args.items() if k in run_fields})
    run_values["algo"] = algo
    env_params = dict(file_values.get("env_params", {}))
    for item in args.get("env_param", []) or []:
        if "=" not in item:
            raise ConfigError(f"--env-param expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        env_params[k] = _parse_value(v)
    run_values["env_params"] = env_params
    sweep = dict(file_values.get("sweep", {}))
    for item in args.get("sweep", []) or []:
        name, _, values = item.partition("=")
        try:
            sweep[name.replace("-", "_")] = [float(v) for v in values.split(",") if v]
        except ValueError:
            raise ConfigError(f"--sweep expects NAME=V1,V2,... with numbers, got {item!r}") from None
        if not values:
            raise ConfigError(f"--sweep expects NAME=V1,V2,..., got {item!r}")
    run_values["sweep"] = sweep
    _parse_pbt_flags(args, file_values, run_values)
    unknown = set(file_values) - run_fields - {"algo_config"}
    if unknown:
        raise ConfigError(f"unknown key {sorted(unknown)[0]!r} in --config")
    run = RunConfig(**run_values)
    if run.keep_best_episodes > 0:
        run.keep_best = True

    cfg_cls = algo_config_class(algo)
    cfg_fields = {f.name: f for f in dataclasses.fields(cfg_cls)}
    pre_values = preset(algo, run.env)
    # A preset's env params sit under the config file's and the flags' (already in the run).
    run.env_params = {**pre_values.get("env_params", {}), **run.env_params}
    if run.total_steps is None:
        run.total_steps = pre_values.get("total_steps", DEFAULT_TOTAL_STEPS)
    cfg_values = {k: v for k, v in pre_values.items() if k in cfg_fields}
    file_cfg = file_values.get("algo_config", {})
    bad = set(file_cfg) - set(cfg_fields)
    if bad:
        raise ConfigError(f"unknown {algo} hyper-parameter {sorted(bad)[0]!r} in --config")
    cfg_values.update(file_cfg)
    cfg_values.update({k: v for k, v in args.items() if k in cfg_fields})
    for k, v in cfg_values.items():  # JSON lists -> tuples, ints given for floats -> floats
        default = cfg_fields[k].default
        if isinstance(default, tuple) and isinstance(v, list):
            cfg_values[k] = tuple(v)
        elif isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
            cfg_values[k] = float(v)
        elif type(default) is not type(cfg_values[k]):
            raise ConfigError(f"{algo} hyper-parameter {k} must be {type(default).__name__}, "
                              f"got {v!r}")
    algo_cfg = cfg_cls(**cfg_values)
    extra = {"quiet": args.get("quiet", False), "list_envs": args.get("list_envs", False),
             "compile_cache": not args.get("no_compile_cache", False),
             "resume": resume, "tensorboard": args.get("tensorboard", False)}
    if extra["tensorboard"]:
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            raise ConfigError("--tensorboard needs tensorboardX: pip install tensorboardX") from None
    if resume:
        run.out = resume
        if "devices" in args:  # a checkpoint restores onto another device count
            run.devices = args["devices"]
        if "time_limit" in args:  # the resumed run's own limit; the saved one otherwise
            run.time_limit = args["time_limit"]
    extra["distributed"] = {k: args[k] for k in ("coordinator", "num_processes", "process_id")
                            if k in args}
    return run, algo_cfg, extra


