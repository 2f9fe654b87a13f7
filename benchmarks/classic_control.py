"""The classic-control success table: DQN on MountainCar, Acrobot and CartPole, DDPG on
MountainCarContinuous and Pendulum, N seeds vmapped per pair, next to a 2021 control report.

For each pair it trains N seeds in one program with the CLI's tuned preset, then prints the report's
columns (first successful training episode; success ratio over the first 100 training episodes)
beside ours, the greedy success rate over the evaluation episodes, and wall-clock with and without
compile. Success per env is the env's own rule (`Env.success_rule`). Episodes are counted
over all of a seed's parallel envs, in the order they finish.

    python benchmarks/classic_control.py --seeds 8 --eval-episodes 1000 --json cc.json
    python benchmarks/classic_control.py --quick            # a CPU smoke run (seconds)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import STOCHASTIC, run_script, sampled_eval, write_json  # noqa: E402
import records  # noqa: E402

import jax
import numpy as np

PAIRS = [("dqn", "MountainCar-v0"), ("dqn", "Acrobot-v1"), ("dqn", "CartPole-v1"),
         ("ddpg", "MountainCarContinuous-v0"), ("ddpg", "Pendulum-v1")]
# The other classic-control presets (no report to compare with), chosen with --pairs algo:env.
OTHER_PAIRS = [("ppo", "CartPole-v1"), ("a2c", "CartPole-v1"), ("reinforce", "CartPole-v1"),
               ("a3c", "CartPole-v1"), ("a2c", "Acrobot-v1"), ("td3", "Pendulum-v1"),
               ("ppo", "Pendulum-v1"), ("sac", "Pendulum-v1")]
# The report's numbers: 100 episodes, 3 trials (first success episode avg, success ratio avg).
REPORT = {
    "MountainCar-v0": (3.67, 0.8867),
    "Acrobot-v1": (1.67, 0.9567),
    "CartPole-v1": (44.67, 0.3467),
    "MountainCarContinuous-v0": (23.00, 0.7533),
    "Pendulum-v1": (30.33, 0.5567),
}


def run_pair(algo: str, env_id: str, seeds: int, eval_episodes: int, total_steps=None,
             extra=(), results: str | None = None, note: str | None = None) -> dict:
    """Train one pair; with `results` (a path), append its results records there."""
    from jaxrl.flags import parse_args
    from jaxrl.run import train

    argv = ["--algo", algo, "--env", env_id, "--num-seeds", str(seeds),
            "--eval-episodes", str(eval_episodes)]
    if total_steps:
        argv += ["--total-steps", str(total_steps)]
    argv += list(extra)
    run, algo_cfg, _ = parse_args(argv)
    t0 = time.perf_counter()
    summary = train(run, algo_cfg, quiet=True)
    wall = time.perf_counter() - t0
    if results:
        sampled = None
        if algo in STOCHASTIC:
            from jaxrl.run import setup

            sampled = sampled_eval(run, setup(run, algo_cfg), summary["states"])[0]
        records.append(results, records.training_records(summary, run, records.command_line(),
                                                         sampled, note=note))
    firsts = summary["train_first_success_episode_per_seed"]
    found = [f for f in firsts if f is not None]
    success = np.array(summary["eval_success_rate_per_seed"])
    return {
        "algo": algo, "env": env_id, "seeds": seeds, "env_steps_per_seed":
            summary["env_steps_per_seed"],
        "first_success_median": float(np.median(found)) if found else None,
        "first_success_mean": float(np.mean(found)) if found else None,
        "seeds_with_a_success": len(found),
        "ratio_first_100_median": float(np.median(summary["train_success_ratio_first_100_per_seed"])),
        "ratio_first_100_mean": float(np.mean(summary["train_success_ratio_first_100_per_seed"])),
        "eval_success_median": float(np.median(success)),
        "eval_success_min": float(success.min()),
        "eval_return_mean": summary["eval_return_mean"],
        "train_s_with_compile": summary["train_seconds"],
        "train_s_without_compile": summary["train_seconds"] - summary["compile_seconds"],
        "wall_s_with_eval": wall,
    }


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--eval-episodes", type=int, default=1000)
    p.add_argument("--pairs", default=",".join(env for _, env in PAIRS),
                   help="comma-separated env ids out of the five, or algo:env pairs of any "
                        "classic-control preset ("
                        + ", ".join(f"{a}:{e}" for a, e in PAIRS + OTHER_PAIRS) + ")")
    p.add_argument("--total-steps", type=int, default=None, help="override every preset's budget")
    p.add_argument("--extra", default="", help="extra training flags for every pair, "
                   "space-separated (e.g. \"--n-step 3\")")
    p.add_argument("--json", default=None)
    p.add_argument("--results", default=None,
                   help="append the results records to this JSON list (default: "
                        "benchmarks/results/classic_control.json; none with --quick; '' for none)")
    p.add_argument("--note", default=None,
                   help="one sentence each record carries (how the run was measured)")
    p.add_argument("--quick", action="store_true", help="2 seeds, 2000 steps, 10 eval episodes")
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.eval_episodes, args.total_steps = 2, 10, args.total_steps or 2000
    if args.results is None:
        args.results = "" if args.quick else records.default_path(__file__)
    chosen = []
    for item in args.pairs.split(","):
        pair = tuple(item.split(":")) if ":" in item else \
            next((pr for pr in PAIRS if pr[1] == item), None)
        if pair not in PAIRS + OTHER_PAIRS:
            p.error(f"unknown pair {item!r}")
        chosen.append(pair)
    device = jax.devices()[0].device_kind
    print(f"device: {device}; {args.seeds} seeds per pair; {args.eval_episodes} greedy evaluation "
          "episodes per seed; medians over seeds")
    print(f"{'pair':<32}{'1st success':>12}{'(report)':>9}{'ratio 100':>10}{'(report)':>9}"
          f"{'eval success':>13}{'min':>6}{'train s':>8}{'no compile':>11}")
    rows = []
    for algo, env_id in chosen:
        r = run_pair(algo, env_id, args.seeds, args.eval_episodes, args.total_steps,
                     args.extra.split(), args.results, args.note)
        rows.append(r)
        nan = float("nan")
        rep_first, rep_ratio = REPORT[env_id] if (algo, env_id) in PAIRS else (nan, nan)
        print(f"{env_id + ' (' + algo.upper() + ')':<32}{_f(r['first_success_median'], '.1f'):>12}"
              f"{rep_first:>9.2f}{r['ratio_first_100_median']:>10.1%}{rep_ratio:>9.1%}"
              f"{r['eval_success_median']:>13.1%}{r['eval_success_min']:>6.0%}"
              f"{r['train_s_with_compile']:>8.1f}{r['train_s_without_compile']:>11.1f}", flush=True)
    results = {"device": device, "date": time.strftime("%Y-%m-%d"), "args": vars(args),
               "report": REPORT, "rows": rows}
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
