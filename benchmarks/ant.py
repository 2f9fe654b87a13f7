"""The Ant on Brax/MJX: our adapter's raw steps/s against raw Brax, then our training against
Brax's own PPO (its published Ant config), return against wall-clock, in one command.

Parts (`--parts`, comma-separated):
- `adapter`: random actions in one jitted scan at `--envs` envs: ours (`envs.make("brax-ant")`,
  auto-reset to a fresh state, final_obs) against Brax's env with its training wrappers
  (EpisodeWrapper + AutoResetWrapper, which replays a cached initial state), and bare
  (`vmap(env.step)`, no episodes, no resets); same backend; best of 3 after two warm-ups.
- `ppo`, `a2c`, `ddpg`, `td3`, `sac`: ours through `jaxrl.train` with the `brax-ant` preset for
  `--steps` env steps; the run folder (metrics.csv: training return against time) is written
  under `--out`.
- `brax`: Brax PPO (`peers/brax_ppo.py`) for `--brax-steps`, its evaluation curve.

    python benchmarks/ant.py --out $OUT/ant --json $OUT/ant.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "peers"))

from common import STOCHASTIC, require_positive, run_script, sampled_eval, write_json  # noqa: E402
import records  # noqa: E402

import jax  # noqa: E402


def adapter(num_envs: int, steps: int, backend: str, repeats: int = 5) -> dict:
    """Ours (MJX only), Brax with its training wrappers and bare Brax: one scan of `steps`
    random-action steps each, timed interleaved (best of `repeats`) after two warm-ups, so that
    a clock or load change falls on all three alike."""
    from env_throughput import ours_runner, time_interleaved

    from envs.brax import quiet_brax

    with quiet_brax():
        from brax import envs as brax_envs
        from brax.envs.wrappers import training as brax_wrappers

        base = brax_envs.get_environment("ant", backend=backend)
    wrapped = brax_wrappers.wrap(base, episode_length=1000)  # vmap + episodes + auto-reset

    def scan_wrapped(key):
        key = jax.random.key_data(key)  # Brax takes raw keys
        state = wrapped.reset(jax.random.split(key, num_envs))

        def body(state, k):
            a = jax.random.uniform(k, (num_envs, base.action_size), minval=-1, maxval=1)
            return wrapped.step(state, a), None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state.obs, state.reward

    def scan_bare(key):
        key = jax.random.key_data(key)
        state = jax.vmap(base.reset)(jax.random.split(key, num_envs))

        def body(state, k):
            a = jax.random.uniform(k, (num_envs, base.action_size), minval=-1, maxval=1)
            return jax.vmap(base.step)(state, a), None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state.obs, state.reward

    names = ["brax_wrapped", "brax_bare"]
    fns = [jax.jit(scan_wrapped), jax.jit(scan_bare)]
    if backend == "mjx":  # our adapter's default backend
        names, fns = ["ours", *names], [ours_runner("brax-ant", num_envs, steps), *fns]
    timed = time_interleaved(fns, jax.random.key(0), repeats=repeats)
    out = {"envs": num_envs, "steps": steps, "backend": backend, "repeats": repeats, "ours": None}
    for name, (compile_s, run_s) in zip(names, timed, strict=True):
        out[name] = {"compile_s": compile_s, "steps_per_s": num_envs * steps / run_s}
    if out["ours"]:
        out["ratio_vs_wrapped"] = out["ours"]["steps_per_s"] / out["brax_wrapped"]["steps_per_s"]
        out["ratio_vs_bare"] = out["ours"]["steps_per_s"] / out["brax_bare"]["steps_per_s"]
    return out


# Flags that ant.py sets itself: in --extra they would be overridden without a word.
OWN_FLAGS = {"--algo": "--parts", "--env": "(the Ant)", "--num-seeds": "--seeds",
             "--total-steps": "--steps"}


def train_ours(algo: str, steps: int, out: str | None, seeds: int, extra: list[str],
               quiet: bool = False, results: str | None = None,
               note: str | None = None) -> dict:
    """Train `seeds` seeds of `algo` on the Ant; with `results` (a path), append its results
    records there (the sampled-action evaluation too, for stochastic policies)."""
    from jaxrl.flags import parse_args
    from jaxrl.run import setup, train

    argv = ["--algo", algo, "--env", "brax-ant", "--num-seeds", str(seeds), "--total-steps",
            str(steps), "--eval-episodes", "4", *extra]
    run, cfg, _ = parse_args(argv)
    out_dir = os.path.join(out, algo) if out else None
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    t0 = time.perf_counter()
    summary = train(run, cfg, quiet=quiet, out_dir=out_dir)  # the bar shows a long run's progress
    history = summary.get("history") or []
    sampled = sampled_eval(run, setup(run, cfg), summary["states"])[0] \
        if algo in STOCHASTIC else None
    if results:
        records.append(results, records.training_records(summary, run, records.command_line(),
                                                         sampled, note=note))
    return {"algo": algo, "seeds": seeds, "env_steps_per_seed": summary["env_steps_per_seed"],
            "sampled_return_per_seed": sampled,
            "wall_s": time.perf_counter() - t0, "train_s": summary["train_seconds"],
            "compile_s": summary["compile_seconds"], "steps_per_s": summary["steps_per_second"],
            "eval_return_per_seed": summary["eval_return_per_seed"],
            # A PBT run's eval_return_per_seed holds every member; its result is each seed's
            # best member (as its results record has).
            "pbt_best_run_per_seed": (summary.get("pbt") or {}).get("best_run_per_seed"),
            "curve": [{"env_steps": h.env_steps, "seconds": h.wall_time,
                       "train_return": float(h.metrics["episode_return"].mean())}
                      for h in history if "episode_return" in h.metrics]}


TRAINED = ("ppo", "a2c", "ddpg", "td3", "sac")  # our agents, trained on the Ant
PARTS = ("adapter", *TRAINED, "brax")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--parts", default="adapter,ppo,brax")
    p.add_argument("--envs", type=int, default=4096, help="adapter batch")
    p.add_argument("--adapter-steps", type=int, default=100)
    p.add_argument("--backend", default="mjx")
    p.add_argument("--steps", type=int, default=50_000_000, help="our env steps per seed")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--brax-steps", type=int, default=50_000_000)
    p.add_argument("--brax-evals", type=int, default=10, help="evaluations over Brax PPO's run")
    p.add_argument("--extra", default="", help="extra flags for our runs, space-separated")
    p.add_argument("--out", default=None)
    p.add_argument("--json", default=None)
    p.add_argument("--results", default=records.default_path(__file__),
                   help="append the training parts' results records to this JSON list "
                        "(default: benchmarks/results/ant.json; '' for none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar for our training runs")
    p.add_argument("--note", default=None,
                   help="one sentence each record carries (how the run was measured)")
    args = p.parse_args(argv)
    for flag in (f.split("=")[0] for f in args.extra.split()):
        if flag in OWN_FLAGS:
            p.error(f"{flag} in --extra would be overridden: use {OWN_FLAGS[flag]}")
    parts = args.parts.split(",")
    unknown = [x for x in parts if x not in PARTS]
    if unknown:
        p.error(f"unknown part {unknown[0]!r}; choose from {', '.join(PARTS)}")
    require_positive(p, args, "envs", "adapter_steps", "steps", "seeds", "brax_steps", "brax_evals")
    results = {"device": jax.devices()[0].device_kind, "date": time.strftime("%Y-%m-%d"),
               "args": vars(args)}
    if "adapter" in parts:
        r = adapter(args.envs, args.adapter_steps, args.backend)
        results["adapter"] = r
        ours = r["ours"]["steps_per_s"] if r["ours"] else float("nan")
        print(f"adapter, {args.envs} envs, {args.backend}: ours {ours:.3g} steps/s; brax wrapped "
              f"{r['brax_wrapped']['steps_per_s']:.3g} (ratio {r.get('ratio_vs_wrapped', 0):.2f});"
              f" brax bare {r['brax_bare']['steps_per_s']:.3g} "
              f"(ratio {r.get('ratio_vs_bare', 0):.2f})", flush=True)
        write_json(args.json, results)
    for algo in TRAINED:
        if algo in parts:
            r = train_ours(algo, args.steps, args.out, args.seeds, args.extra.split(),
                           quiet=args.quiet, results=args.results, note=args.note)
            results[algo] = r
            print(f"ours {algo}: {r['env_steps_per_seed']:,} steps in {r['train_s']:.0f} s "
                  f"(compile {r['compile_s']:.0f} s), {r['steps_per_s']:.3g} steps/s, "
                  f"greedy eval {r['eval_return_per_seed']}"
                  + ("" if r["pbt_best_run_per_seed"] is None else
                     f" (PBT: each seed's best member is run {r['pbt_best_run_per_seed']})"),
                  flush=True)
            write_json(args.json, results)
    if "brax" in parts:
        import brax_ppo

        r = brax_ppo.run("ant", args.brax_steps, args.backend, num_evals=args.brax_evals,
                         verbose=True)
        results["brax_ppo"] = r
        print(f"brax PPO: {args.brax_steps:,} steps in {r['total_s']:.0f} s, "
              f"{r['steps_per_s_between_evals'] or 0:.3g} steps/s between evals, final eval "
              f"{r['final_eval_return']:.0f}; curve "
              + ", ".join(f"{c['env_steps']:.2g}@{c['seconds']:.0f}s:{c['eval_return']:.0f}"
                          for c in r["curve"]), flush=True)
        write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
