"""Helpers the benchmark scripts share."""

from __future__ import annotations

import json
import os
import sys
from typing import Any, Callable, NamedTuple


def stub_seaborn() -> None:
    """gymnax (0.0.9 and 1.x) imports seaborn, for its Pong's colours, on import; a stand-in
    module spares bringing seaborn and pandas where they are missing. Nothing here renders."""
    import importlib.util
    import types

    if "seaborn" not in sys.modules and importlib.util.find_spec("seaborn") is None:
        sys.modules["seaborn"] = types.ModuleType("seaborn")


class LoadedRun(NamedTuple):
    """A run folder read back: its config, its `jaxrl.train.setup`, its newest checkpoint and
    the states restored from it; `fresh` is the init the states were restored into (its envs
    are the fresh ones of `init_key`)."""

    run: Any
    cfg: Any
    setup: Any
    checkpoint: str
    states: Any
    fresh: Any


def load_run(run_dir: str, prog: str, check: Callable[[Any], str | None] | None = None,
             init_key: int | None = None) -> LoadedRun:
    """Read a folder written by `python -m jaxrl.train`: its config.json, and the states of its
    newest checkpoint restored into an init from `jax.random.key(init_key)` (the run's seed if
    None). Each problem is a one-line error named after `prog`: no config, `check(run)`'s
    message (called before anything is built), no checkpoint."""
    import jax

    from jaxrl import checkpoint
    from jaxrl.flags import parse_args
    from jaxrl.run import restore_states, setup

    config = os.path.join(run_dir, "config.json")
    if not os.path.isfile(config):
        raise SystemExit(f"{prog}: error: no config.json in {run_dir}")
    run, cfg, _ = parse_args(["--config", config])
    problem = check(run) if check else None
    if problem:
        raise SystemExit(f"{prog}: error: {problem}")
    saved = checkpoint.list_checkpoints(os.path.join(run_dir, "checkpoints"))
    if not saved:
        raise SystemExit(f"{prog}: error: {run_dir} has no checkpoint")
    s = setup(run, cfg)
    key = run.seed if init_key is None else init_key
    fresh = s.trainer.init(jax.random.key(key), s.hp, seeds_per_member=run.num_seeds)
    return LoadedRun(run, cfg, s, saved[-1], restore_states(saved[-1], fresh, s.env), fresh)


def sampled_eval(run, s, states):
    """(mean return per run, success rate per run or None) of `run.eval_episodes` episodes per
    run with the policy's sampled actions (other reset keys than the greedy evaluation's)."""
    import jax
    import numpy as np

    from jaxrl.episodes import success
    from jaxrl.run import evaluate_states

    result = evaluate_states(run, s.algo, s.env, s.env_params, states,
                             jax.random.key(run.seed + 13), greedy=False)
    ok = success(s.env, result, s.env_params)
    return ([round(float(x), 3) for x in np.asarray(result.returns).mean(1)],
            None if ok is None else [float(x) for x in np.asarray(ok).mean(1)])


# Agents whose policy as trained is a distribution: they are also evaluated with sampled actions.
# DQN's is epsilon-greedy at its final epsilon (`eps_end`): its greedy policy can hold a state
# among near-tied Q-values for ever (a Mars lander resting on the flag that never falls asleep:
# 19% of greedy episodes at the time limit, none sampled, 2 seeds on a CPU), so both are shown.
STOCHASTIC = ("reinforce", "a2c", "a3c", "ppo", "sac", "dqn")


def write_json(path: str | None, results: dict) -> None:
    """Write `results` to `path` (if given) atomically: a killed run leaves no half-written file."""
    if not path:
        return
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(results, f, indent=2)
    os.replace(tmp, path)


def plot_throughput(rows: list[dict], path: str | None, title: str) -> None:
    """Steps/s against batch size, one colour per env: ours solid, gymnax dashed, gymnasium's
    single CPU env dotted; log-log. Written atomically as a PNG."""
    if not path or not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for i, env_id in enumerate(dict.fromkeys(r["env"] for r in rows)):
        mine = [r for r in rows if r["env"] == env_id]
        n = [r["num_envs"] for r in mine]
        colour = f"C{i}"
        ax.plot(n, [r["ours"]["steps_per_s"] for r in mine], "-o", color=colour, ms=3,
                label=f"{env_id} ours")
        peer = [(r["num_envs"], r["gymnax"]["steps_per_s"]) for r in mine if r.get("gymnax")]
        if peer:
            ax.plot(*zip(*peer), "--", color=colour, label=f"{env_id} gymnax")
        gym1 = mine[0].get("gymnasium_single")
        if gym1:
            ax.axhline(gym1["steps_per_s"], color=colour, ls=":", lw=1)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("parallel envs")
    ax.set_ylabel("env steps / s")
    ax.set_title(title + "  (dotted: gymnasium, one CPU env)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def run_script(main: Callable, argv: list[str] | None = None, prog: str | None = None):
    """Run a benchmark script's `main(argv)` as its command: an input the trainer refuses (a
    bad flag value in --extra, a run that does not fit, a bad --pbt-schedule) ends as one line
    named after the script with exit code 2, as argparse's own errors do, not as a traceback."""
    from jaxrl.checkpoint import CheckpointError, DiskSpaceError
    from jaxrl.config import ConfigError
    from jaxrl.pbt import PBTError
    from jaxrl.run import DoesNotFit

    prog = prog or os.path.basename(sys.argv[0])
    try:
        return main(argv)
    except (ConfigError, PBTError, CheckpointError, DiskSpaceError, DoesNotFit) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def int_list(text: str) -> list[int]:
    """An argparse type: comma-separated positive integers ("4096,16384")."""
    import argparse

    try:
        values = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects comma-separated integers, got {text!r}") \
            from None
    if not values or min(values) <= 0:
        raise argparse.ArgumentTypeError(f"expects positive integers, got {text!r}")
    return values


def require_positive(parser, args, *names: str) -> None:
    """argparse's one-line error (exit 2) for the first of `names` (dest names) that is not
    positive, before any work."""
    for name in names:
        if getattr(args, name) <= 0:
            parser.error(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")

