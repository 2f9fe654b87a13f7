"""Both landers solved by every agent: train N seeds vmapped per (algorithm, lander), evaluate
50 greedy episodes per seed, and print how fast and how well each learned.

Columns: training episodes (and env steps) until the moving average over at least the last 100
training episodes first reached the solve line: for LunarLander a return of 200 (gymnasium's
threshold); for the Mars lander a landing rate of 60% (the report's DQN, 30 of 50: a return
line would not do, since hovering on the flag pays up to +500 and a landing +150), measured at
chunk granularity (the loop reports each chunk's finished episodes and their mean
return); successes out of the evaluation episodes (50) per seed (LunarLander: return >= 200;
Mars: landed, the spec's rule); the evaluation episodes still flying at the episode limit ("at
limit": a lander that hovers rather than lands) and those that crashed (hull contact or out of
frame; the rest came to rest off the flag: the JSON's `endings_per_seed` has all four); the
greedy return (each seed's mean, median over seeds); for the agents whose policy as trained is
a distribution (REINFORCE, A2C, A3C, PPO, SAC, and DQN at its final epsilon), the return and
landings of as many more episodes per seed with the policy's sampled actions ("sampled": a
policy that mixes noop and the main engine to hold a thrust has no greedy action for it, and a
greedy DQN can rest on the flag for ever among near-tied Q-values); wall-clock with and
without compile. Each run's folder (config.json, metrics.csv, learning_curve.png, with --gif a
landing.gif of the best seed) is written under --out; `python -m jaxrl.evaluate FOLDER`
evaluates it again. A `--sweep` in --extra vmaps the grid into the same batch and gives one
row per member; `--keep-best` in --extra adds a line per row: each seed's best training
chunk's policy (`jaxrl.best`: training success rate, then return) on the same test episodes.

    python benchmarks/landers.py --seeds 8 --out $OUT/landers --json $OUT/landers.json
    python benchmarks/landers.py --quick        # a CPU smoke run
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import STOCHASTIC, require_positive, run_script, sampled_eval, write_json  # noqa: E402
import records  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

RUNS = [("dqn", "LunarLander-v3"), ("reinforce", "LunarLander-v3"), ("a2c", "LunarLander-v3"),
        ("a3c", "LunarLander-v3"), ("ddpg", "LunarLanderContinuous-v3"),
        ("dqn", "MarsLander-v0"), ("reinforce", "MarsLander-v0"), ("a3c", "MarsLander-v0"),
        ("a2c", "MarsLander-v0"), ("ddpg", "MarsLanderContinuous-v0"),
        ("sac", "LunarLanderContinuous-v3")]
# The solve line per lander: (the summed per-chunk metric averaged per episode, the line, what
# that average is called in the JSON).
SOLVE_LINE = {"LunarLander": ("return_sum", 200.0, "return"),
              "MarsLander": ("successes", 0.6, "landing rate")}
EVAL_EPISODES = 50


def solve_line(env_id: str) -> tuple[str, float, str]:
    """(metric, line, name): the moving average of `metric` per episode that counts as
    solved."""
    return SOLVE_LINE["MarsLander" if env_id.startswith("Mars") else "LunarLander"]


def episodes_to_solve(history, line: float, window: int = 100, metric: str = "return_sum"):
    """(episodes, env steps per seed) when the moving average of `metric` per episode (a summed
    chunk metric: the return, or the successes for a success rate) over the newest whole chunks
    that hold >= `window` episodes first reached `line`, per seed; None where it never did."""
    if not history:
        return []
    seeds = len(np.atleast_1d(history[0].metrics["episodes"]))
    out = []
    for s in range(seeds):
        counts = [float(np.atleast_1d(h.metrics["episodes"])[s]) for h in history]
        sums = [float(np.atleast_1d(h.metrics[metric])[s]) for h in history]
        found, total = None, 0.0
        for i in range(len(history)):
            total += counts[i]
            n, r, j = 0.0, 0.0, i
            while j >= 0 and n < window:
                n, r, j = n + counts[j], r + sums[j], j - 1
            if n >= window and r / n >= line:
                found = (int(total), int(history[i].env_steps))
                break
        out.append(found)
    return out


def _pick(values, runs):
    """The entries of a per-run list (or array) at the run indices `runs`, as a list."""
    return [values[r] for r in runs]


def member_rows(summary, algo, env_id, seeds, eval_episodes, sampled=None):
    """One result row per sweep member of a training summary (runs are member-major: run r is
    member r // seeds); one row when the run had no sweep, and for a PBT run one row of each
    seed's best member. `sampled`: (return per run, success
    rate per run or None) of the sampled-action evaluation."""
    metric, line, name = solve_line(env_id)
    solved = episodes_to_solve(summary["history"], line, metric=metric)
    returns = summary["eval_return_per_seed"]
    success = summary["eval_success_rate_per_seed"] or [float("nan")] * len(returns)
    at_limit = summary["eval_time_limit_rate_per_seed"]
    endings = summary.get("eval_endings_per_seed") or {}
    pbt = summary.get("pbt")
    if pbt:  # one row: each seed's best member of its population (as its results record)
        groups = [({}, list(pbt["best_run_per_seed"]))]
    else:
        groups = [(member, list(range(i * seeds, (i + 1) * seeds)))
                  for i, member in enumerate(summary.get("sweep") or [{}])]

    rows = []
    for member, part in groups:
        found = [s for s in _pick(solved, part) if s]
        ok = _pick(success, part)
        rows.append({
            "algo": algo, "env": env_id, "seeds": seeds, "pbt_best_member": bool(pbt),
            "sweep": {k: v for k, v in member.items() if not k.startswith("eval_")},
            "env_steps_per_seed": summary["env_steps_per_seed"],
            "stopped_by_time_limit": summary["stopped_by_time_limit"],
            "solve_line": line, "solve_metric": name, "seeds_solved": len(found),
            "episodes_to_solve_median": float(np.median([s[0] for s in found])) if found else None,
            "steps_to_solve_median": float(np.median([s[1] for s in found])) if found else None,
            "eval_episodes": eval_episodes,
            "successes_per_seed": [round(x * eval_episodes) for x in ok],
            "successes_median": float(np.median(ok) * eval_episodes),
            # Greedy episodes still flying at the episode limit: a lander that hovers.
            "at_time_limit_per_seed": [round(x * eval_episodes) for x in _pick(at_limit, part)],
            "at_time_limit_median": float(np.median(_pick(at_limit, part)) * eval_episodes),
            # How every evaluation episode ended (landed, crashed, asleep off the flag, time limit).
            "endings_per_seed": {name: [round(x * eval_episodes) for x in _pick(r, part)]
                                 for name, r in endings.items()},
            "crashed_median": float(np.median(_pick(endings["crashed"], part)) * eval_episodes)
            if endings else None,
            "eval_return_median": float(np.median(_pick(returns, part))),
            "eval_return_mean": float(np.mean(_pick(returns, part))),
            "eval_return_per_seed": _pick(returns, part),
            "sampled_return_per_seed": None if sampled is None else _pick(sampled[0], part),
            "sampled_return_median": None if sampled is None
            else float(np.median(_pick(sampled[0], part))),
            "sampled_successes_per_seed": None if sampled is None or sampled[1] is None
            else [round(x * eval_episodes) for x in _pick(sampled[1], part)],
            "train_s_with_compile": summary["train_seconds"],
            "train_s_without_compile": summary["train_seconds"] - summary["compile_seconds"],
            # --keep-best: each seed's best training chunk's policy, on the same test episodes.
            "best_policy": best_policy_row(summary.get("best_policy"), part, eval_episodes),
        })
    return rows


def best_policy_row(best, part, eval_episodes):
    """The `--keep-best` evaluation of one sweep member's seeds (None without it)."""
    if not best:
        return None
    ok = None if best["eval_success_rate_per_seed"] is None \
        else _pick(best["eval_success_rate_per_seed"], part)
    returns = _pick(best["eval_return_per_seed"], part)
    return {"chunk_per_seed": _pick(best["chunks"], part),
            "env_steps_per_seed": _pick(best["env_steps_per_seed"], part),
            "successes_per_seed": None if ok is None
            else [round(x * eval_episodes) for x in ok],
            "successes_median": None if ok is None
            else float(np.median(ok) * eval_episodes),
            "eval_return_per_seed": returns, "eval_return_median": float(np.median(returns))}


def run_one(algo, env_id, seeds, out, total_steps=None, extra=(), eval_episodes=EVAL_EPISODES,
            gif=False, gif_episodes=1, results=None, note=None):
    """Train one (algo, lander) pair; one row per sweep member (one row without --sweep). With
    `results` (a path), append its results records there (`records.py`)."""
    from jaxrl.config import validate
    from jaxrl.evaluate import save_episode_gif
    from jaxrl.flags import parse_args
    from jaxrl.run import setup, train

    argv = ["--algo", algo, "--env", env_id, "--num-seeds", str(seeds),
            "--eval-episodes", str(eval_episodes), *extra]
    if total_steps:
        argv += ["--total-steps", str(total_steps)]
    run, cfg, _ = parse_args(argv)
    validate(run, cfg)  # as the CLI does: a sweep over a field the algorithm lacks is an error
    out_dir = os.path.join(out, f"{env_id}_{algo}") if out else None
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    summary = train(run, cfg, quiet=True, out_dir=out_dir)
    s = setup(run, cfg)
    sampled = sampled_eval(run, s, summary["states"]) if algo in STOCHASTIC else None
    rows = member_rows(summary, algo, env_id, seeds, eval_episodes, sampled)
    if results:
        records.append(results, records.training_records(
            summary, run, records.command_line(), None if sampled is None else sampled[0],
            note=note))
    if gif and out_dir:
        from envs.render import can_render

        if can_render(s.env, s.env_params):
            best = int(np.argmax(summary["eval_return_per_seed"]))
            path, ret, length, gif_endings = save_episode_gif(
                s.env, s.env_params, s.algo, summary["states"], best,
                os.path.join(out_dir, "landing.gif"), jax.random.key(run.seed + 11),
                episodes=gif_episodes)
            for r in rows:
                r["gif"] = {"path": path, "run_index": best, "episodes": gif_episodes,
                            "return": float(ret), "length": float(length),
                            "endings": gif_endings}
    return rows


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--runs", default=None,
                   help="comma-separated algo:env pairs (default: all eleven)")
    p.add_argument("--total-steps", type=int, default=None, help="override every budget")
    p.add_argument("--extra", default="", help="extra training flags, space-separated")
    p.add_argument("--out", default=None)
    p.add_argument("--json", default=None)
    p.add_argument("--results", default=None,
                   help="append the results records to this JSON list (default: "
                        "benchmarks/results/landers.json; none with --quick; '' for none)")
    p.add_argument("--note", default=None,
                   help="one sentence each record carries (how the run was measured)")
    p.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES)
    p.add_argument("--gif", action="store_true",
                   help="with --out: a GIF of greedy episodes of each run's best seed")
    p.add_argument("--gif-episodes", type=int, default=1,
                   help="episodes in each GIF, one after another (the first ones, not picked)")
    p.add_argument("--quick", action="store_true",
                   help="one run, 2 seeds, 2048 steps, 4 eval episodes, fast solver, 200-step episodes")
    args = p.parse_args(argv)
    runs = RUNS
    if args.runs:
        runs = [tuple(r.split(":")) for r in args.runs.split(",")]
        bad = [r for r in runs if r not in RUNS]
        if bad:
            p.error(f"unknown run {':'.join(bad[0])!r}; choose from: "
                    + ", ".join(f"{a}:{e}" for a, e in RUNS))
    require_positive(p, args, "seeds", "eval_episodes", "gif_episodes")
    extra = args.extra.split()
    if args.results is None:
        args.results = "" if args.quick else records.default_path(__file__)
    if args.quick:
        runs = runs[:1] if not args.runs else runs
        args.seeds, args.total_steps, args.eval_episodes = 2, args.total_steps or 2048, 4
        extra += ["--env-param", "velocity_iterations=6", "--env-param", "position_iterations=2",
                  "--env-param", "max_steps_in_episode=200"]
    device = jax.devices()[0].device_kind
    print(f"device: {device}; {args.seeds} seeds per run; {args.eval_episodes} greedy episodes per "
          "seed; medians over seeds")
    print(f"{'run':<30}{'solved':>7}{'episodes':>10}{'env steps':>11}{'successes':>13}"
          f"{'crashed':>8}{'at limit':>9}{'return':>8}{'sampled':>8}{'train s':>9}"
          f"{'no compile':>11}")
    rows = []
    for algo, env_id in runs:
        for r in run_one(algo, env_id, args.seeds, args.out, args.total_steps, extra,
                         args.eval_episodes, gif=args.gif, gif_episodes=args.gif_episodes,
                         results=args.results, note=args.note):
            rows.append(r)
            name = f"{env_id} {algo}" + "".join(f" {k}={v:g}" for k, v in r["sweep"].items()) \
                + (" (PBT best)" if r["pbt_best_member"] else "")
            print(f"{name:<30}{r['seeds_solved']:>4}/{args.seeds:<2}"
                  f"{_f(r['episodes_to_solve_median'], '.0f'):>10}"
                  f"{_f(r['steps_to_solve_median'], '.3g'):>11}{r['successes_median']:>13.1f}"
                  f"{_f(r['crashed_median'], '.1f'):>8}{r['at_time_limit_median']:>9.1f}"
                  f"{r['eval_return_median']:>8.1f}{_f(r['sampled_return_median'], '.1f'):>8}"
                  f"{r['train_s_with_compile']:>9.1f}"
                  f"{r['train_s_without_compile']:>11.1f}", flush=True)
            if r["sampled_successes_per_seed"] is not None:
                print(f"  sampled actions: successes {r['sampled_successes_per_seed']}, return "
                      f"median {r['sampled_return_median']:.1f}", flush=True)
            b = r["best_policy"]
            if b:
                print(f"  best policy (env steps per seed {b['env_steps_per_seed']}): successes "
                      f"{b['successes_per_seed']}, return median {b['eval_return_median']:.1f}",
                      flush=True)
        write_json(args.json, {"device": device, "rows": rows})
    results = {"device": device, "date": time.strftime("%Y-%m-%d"), "args": vars(args),
               "rows": rows}
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
