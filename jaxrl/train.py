"""Command line: `python -m jaxrl.train [--algo A] [--env E] [flags]`.

With no arguments it trains the embedded default, PPO on CartPole-v1 (the fastest of our
algorithms on that task on a laptop CPU), evaluates it greedily and writes a run folder:

    runs/<env>_<algo>_<time>/config.json        the resolved config (--config re-runs it)
                             metrics.csv        one row per seed per chunk
                             learning_curve.png mean and min-max band over seeds
                             summary.json       final evaluation per seed

Every algorithm hyper-parameter is a flag; `--algo NAME --help` lists that algorithm's.
Bad input is a one-line error, exit code 2, and nothing is written.
"""

from __future__ import annotations

import argparse
import os
import sys

import envs
from jaxrl.config import ConfigError, validate
from jaxrl.episodes import format_endings
from jaxrl.flags import parse_args
from jaxrl.run import (
    DoesNotFit,
    Interrupted,
    TrainingDiverged,
    enable_compile_cache,
    prepare_out_dir,
    train,
    write_config,
)


def report(summary: dict, out_dir: str | None) -> None:
    import numpy as np

    per_seed = np.array(summary["eval_return_per_seed"])
    runs = (f"{summary['num_runs']} runs ({summary['num_seeds']} seeds per sweep member)"
            if summary.get("sweep") else
            f"{summary['num_runs']} runs (PBT: {summary['pbt']['members_per_seed']} members "
            f"per seed, {summary['num_seeds']} seed(s))" if summary.get("pbt")
            else f"{summary['num_seeds']} seed(s)")
    print(f"trained {runs} x {summary['env_steps_per_seed']:,} steps in "
          f"{summary['train_seconds']:.1f} s (compile {summary['compile_seconds']:.1f} s, "
          f"{summary['compiles']} compile of the training chunk), "
          f"{summary['steps_per_second']:,} env steps/s after compile"
          + (", stopped by --time-limit" if summary.get("stopped_by_time_limit") else ""))
    eps = summary.get("eval_epsilon")
    greedy = f"epsilon-greedy ({eps})" if eps else "greedy"
    line = (f"{greedy} evaluation, {summary['eval_episodes_per_seed']} episodes per seed: "
            f"mean return {per_seed.mean():.1f}")
    if len(per_seed) > 1:
        line += f" (per seed min {per_seed.min():.1f}, max {per_seed.max():.1f})"
    if summary["eval_success_rate_per_seed"] is not None:
        line += f", success rate {np.mean(summary['eval_success_rate_per_seed']):.0%}"
    print(line)
    if summary.get("eval_endings_per_seed"):
        print(f"endings: {format_endings(summary['eval_endings_per_seed'])}")
    firsts = summary.get("train_first_success_episode_per_seed")
    if firsts is not None:
        hit = [f for f in firsts if f is not None]
        if len(firsts) == 1:
            first = f"{int(hit[0])}" if hit else "none"
        else:
            first = f"{np.mean(hit):.1f} (mean of {len(hit)} of {len(firsts)} seeds)" if hit \
                else "none"
        ratio = np.mean(summary["train_success_ratio_first_100_per_seed"])
        print(f"training: first successful episode {first}, success ratio over the first 100 "
              f"episodes {ratio:.1%}")
    b = summary.get("best_policy")
    if b:
        rates = b["eval_success_rate_per_seed"]
        print(f"best policy (chunk per seed {b['chunks']}, scored by "
              f"{b.get('scored_by', 'training episodes')}): {greedy} mean return "
              f"{b['eval_return_mean']:.1f}"
              + ("" if rates is None else f", success rate {np.mean(rates):.0%}")
              + "; in best_policy.msgpack" * bool(out_dir))
    for m in summary.get("sweep", []):
        print("  " + "  ".join(f"{k}={v:g}" for k, v in m.items() if not k.startswith("eval_"))
              + f": mean return {m['eval_return_mean']:.1f} "
              f"(min {m['eval_return_min']:.1f}, max {m['eval_return_max']:.1f})")
    pbt = summary.get("pbt")
    if pbt:
        for s, (run, ret, hp) in enumerate(zip(pbt["best_run_per_seed"],
                                               pbt["best_member_eval_return_per_seed"],
                                               pbt["best_member_hp_per_seed"])):
            print(f"PBT seed {s}: best member run {run} (by its training episodes, "
                  f"{pbt['exploits']} exploits): {greedy} mean return {ret:.1f}; final "
                  + " ".join(f"{k}={v:.4g}" for k, v in hp.items()))
    if out_dir:
        extra = " sweep.csv sweep.png" if summary.get("sweep") else ""
        if pbt:
            extra += (" pbt.csv pbt.png pbt_schedule.json pbt_best_config.json (replay: "
                      f"--config {out_dir}/pbt_best_config.json --seed N)")
        print(f"wrote {out_dir}/: config.json metrics.csv learning_curve.png summary.json{extra}")


def _start_distributed(argv: list[str]) -> None:
    """jax.distributed must start before anything touches a JAX backend."""
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    pre.add_argument("--coordinator")
    pre.add_argument("--num-processes", type=int)
    pre.add_argument("--process-id", type=int)
    known, _ = pre.parse_known_args(argv)
    if known.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS"):
        from jaxrl import sharding

        sharding.initialize(known.coordinator, known.num_processes, known.process_id)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        _start_distributed(argv)
    except (ValueError, RuntimeError) as e:
        print(f"jaxrl.train: error: cannot start jax.distributed: {str(e).splitlines()[0]}",
              file=sys.stderr)
        return 2
    import jax

    main_process = jax.process_index() == 0
    try:
        run, algo_cfg, extra = parse_args(argv)
        if extra["list_envs"]:
            print("\n".join(envs.list_envs()))
            print("\n".join(description for _, description in envs.list_families()))
            return 0
        if extra["compile_cache"]:
            enable_compile_cache()
        validate(run, algo_cfg)
        if jax.process_count() > 1 and not run.out:
            raise ConfigError("several processes need one --out folder for all of them")
        out_dir = run.out if extra["resume"] or not main_process else prepare_out_dir(run)
    except ConfigError as e:
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 2
    if not extra["resume"] and main_process:
        write_config(out_dir, run, algo_cfg)
    from jaxrl.checkpoint import CheckpointError, CheckpointWriteError, DiskSpaceError

    try:
        summary = train(run, algo_cfg, quiet=extra["quiet"], out_dir=out_dir,
                        resume=bool(extra["resume"]), tensorboard=extra["tensorboard"],
                        handle_signals=True)
    except Interrupted as e:
        print(f"jaxrl.train: {e}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # a second Ctrl-C, or one before the first chunk
        print(f"jaxrl.train: interrupted; continue with: python -m jaxrl.train --resume "
              f"{out_dir}", file=sys.stderr)
        return 130
    except TrainingDiverged as e:
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 1
    except CheckpointError as e:
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 2
    except CheckpointWriteError as e:  # a checkpoint inside the run: the ones before it stand
        print(f"jaxrl.train: error: {e}; once it can be written, continue with: "
              f"python -m jaxrl.train --resume {out_dir}", file=sys.stderr)
        return 1
    except DoesNotFit as e:  # found before the first chunk: leave no run folder behind
        if not extra["resume"]:
            import shutil

            shutil.rmtree(out_dir, ignore_errors=True)
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 2
    except DiskSpaceError as e:
        if not extra["resume"]:  # nothing was trained: leave no run folder behind
            import shutil

            shutil.rmtree(out_dir, ignore_errors=True)
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 2
    if main_process:
        report(summary, out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
