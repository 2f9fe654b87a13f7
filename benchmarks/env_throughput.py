"""Raw env steps/s: our JAX envs at growing batch sizes against the peers, in one process.

Random actions inside one jitted `lax.scan` (auto-reset included), the same harness for ours and
gymnax (`scan_runner`), compile time reported apart, warmed up twice, blocked on the result, and
the two timed alternately (best of 5 each). Peers, where installed: gymnax (the same envs in
JAX, same device) and gymnasium on the CPU (one env in a Python loop, and `gymnasium.vector`
over all cores). A peer that is not installed is skipped with a note.

    python benchmarks/env_throughput.py --json results.json     # 2^8 .. 2^20 envs
    python benchmarks/env_throughput.py --quick                  # seconds on a CPU

Each size measured against gymnax becomes a throughput record (`--results`, default
benchmarks/results/env_throughput.json), appended after each env's sizes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common import plot_throughput, run_script, stub_seaborn, write_json  # noqa: E402

import records  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import envs  # noqa: E402

CLASSIC = ["CartPole-v1", "Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Pendulum-v1"]


def scan_runner(reset, step, sample, num_envs, num_steps):
    """The one harness every JAX env is timed in, ours and the peers alike: `num_envs` envs from
    `reset(key) -> state`, `num_steps` steps of `step(key, state, action) -> (state, reward)`
    (auto-reset inside) on actions from `sample(key)`, in one jitted `lax.scan`. The env's params
    are closed over by the callables: compile-time constants, as in our training loop. The
    final state is returned with the reward sum: CartPole's and MountainCar's rewards are
    constants, and with only their sum as output XLA drops the whole simulation as dead code."""

    @jax.jit
    def run(key):
        k_reset, k_run = jax.random.split(key)
        state = jax.vmap(reset)(jax.random.split(k_reset, num_envs))

        def body(carry, key):
            state, acc = carry
            k_a, k_s = jax.random.split(key)
            actions = jax.vmap(sample)(jax.random.split(k_a, num_envs))
            state, reward = jax.vmap(step)(jax.random.split(k_s, num_envs), state, actions)
            return (state, acc + reward.sum()), None

        (state, acc), _ = jax.lax.scan(body, (state, jnp.float32(0)),
                                       jax.random.split(k_run, num_steps))
        return acc, state

    return run


def _gymnax_like(env, params, space):
    """(reset, step, sample) for an env with gymnax's signatures, ours included."""
    return (lambda k: env.reset(k, params)[1],
            lambda k, s, a: tuple(env.step(k, s, a, params)[1:3]),
            space.sample)


def ours_runner(env_id, num_envs, num_steps):
    env, params = envs.make(env_id)
    return scan_runner(*_gymnax_like(env, params, env.action_space(params)), num_envs, num_steps)


def gymnax_runner(env_id, num_envs, num_steps):
    """None where gymnax is not installed."""
    stub_seaborn()
    try:
        import gymnax
    except ImportError:
        return None
    env, params = gymnax.make(env_id)
    return scan_runner(*_gymnax_like(env, params, env.action_space(params)), num_envs, num_steps)


def time_interleaved(fns, *args, repeats=5):
    """(compile s, best run s) per function, each called on `args`; after each one's compile
    and a second warm-up (weak-type recompiles), the timed runs alternate between the
    functions, so that a clock or load change mid-measurement falls on all of them alike."""
    compile_s, best = [], [float("inf")] * len(fns)
    for fn in fns:
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        compile_s.append(time.perf_counter() - t0)
        jax.block_until_ready(fn(*args))
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best[i] = min(best[i], time.perf_counter() - t0)
    return list(zip(compile_s, best))


def time_jax(fn, *args, repeats=3):
    """(compile s, best run s) of one function."""
    return time_interleaved([fn], *args, repeats=repeats)[0]


def bench_ours(env_id, num_envs, num_steps):
    compile_s, run_s = time_jax(ours_runner(env_id, num_envs, num_steps), jax.random.key(0))
    return {"compile_s": compile_s, "steps_per_s": num_envs * num_steps / run_s}


def bench_against_gymnax(env_id, num_envs, num_steps, repeats=5):
    """(ours, gymnax or None), timed interleaved in the same harness."""
    fns = [ours_runner(env_id, num_envs, num_steps)]
    peer = gymnax_runner(env_id, num_envs, num_steps)
    fns += [peer] if peer else []
    timed = time_interleaved(fns, jax.random.key(0), repeats=repeats)
    rows = [{"compile_s": c, "steps_per_s": num_envs * num_steps / r} for c, r in timed]
    return rows[0], (rows[1] if peer else None)


def bench_gymnasium(env_id, num_steps, vector_envs=0):
    try:
        import gymnasium as gym
    except ImportError:
        return None
    if vector_envs:
        venv = gym.make_vec(env_id, num_envs=vector_envs, vectorization_mode="async")
        venv.reset(seed=0)
        venv.action_space.seed(0)
        steps = max(1, num_steps // vector_envs)
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(venv.action_space.sample())
        dt = time.perf_counter() - t0
        venv.close()
        return {"steps_per_s": steps * vector_envs / dt}
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    t0 = time.perf_counter()
    for _ in range(num_steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return {"steps_per_s": num_steps / (time.perf_counter() - t0)}


def gymnax_name() -> str:
    """"gymnax 1.0.1": the peer's name and version (for its records)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"gymnax {version('gymnax')}"
    except PackageNotFoundError:  # imported from a folder on the path, not installed
        import gymnax

        return f"gymnax {getattr(gymnax, '__version__', '')}".strip()


def env_records(rows: list[dict], command: str, note: str | None = None,
                peer: str | None = None) -> list[dict]:
    """A throughput record for each row measured against gymnax (`peer`: its name)."""
    rows = [r for r in rows if r["gymnax"]]
    peer = peer or (gymnax_name() if rows else "")
    return [records.throughput_record(
        f"raw env steps/s, {r['num_envs']:,} envs, random actions, auto-reset", r["env"],
        "jaxrl", peer, r["ours"]["steps_per_s"], r["gymnax"]["steps_per_s"], "steps/s",
        command, note) for r in rows]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default=",".join(CLASSIC))
    p.add_argument("--min-log2", type=int, default=8)
    p.add_argument("--max-log2", type=int, default=20)
    p.add_argument("--steps", type=int, default=1000, help="scan length per measurement")
    p.add_argument("--max-work-log2", type=int, default=26,
                   help="a scan is cut to at most 2^N env steps (envs x steps) per call")
    p.add_argument("--gym-steps", type=int, default=20000, help="gymnasium steps per measurement")
    p.add_argument("--json", default=None)
    p.add_argument("--plot", default=None, help="write steps/s against batch size as this PNG")
    p.add_argument("--results", default=None,
                   help="append a throughput record per size measured against gymnax to this "
                        "JSON list (default: benchmarks/results/env_throughput.json; none with "
                        "--quick; '' for none)")
    p.add_argument("--note", default=None, help="one sentence for the records")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    if args.quick:
        args.min_log2, args.max_log2, args.steps, args.gym_steps = 4, 6, 50, 500
    if args.results is None:
        args.results = "" if args.quick else records.default_path(__file__)
    command = records.command_line(None if argv is None else ["benchmarks/env_throughput.py",
                                                              *argv])
    device = jax.devices()[0].device_kind
    cores = os.cpu_count() or 1
    print(f"device: {device}; batch sizes 2^{args.min_log2}..2^{args.max_log2}, "
          f"{args.steps} steps per scan; gymnasium vector over {cores} cores")
    results = {"device": device, "args": vars(args), "rows": []}
    print(f"{'env':<26}{'envs':>9}{'ours steps/s':>14}{'gymnax':>12}{'ratio':>8}{'compile s':>10}")
    for env_id in args.envs.split(","):
        gym1 = bench_gymnasium(env_id, args.gym_steps)
        gymv = bench_gymnasium(env_id, args.gym_steps, vector_envs=cores) if cores > 1 else None
        for log2 in range(args.min_log2, args.max_log2 + 1):
            n = 2**log2
            steps = max(10, min(args.steps, (2**args.max_work_log2) // n))  # bounded work per call
            ours, peer = bench_against_gymnax(env_id, n, steps)
            row = {"env": env_id, "num_envs": n, "scan_steps": steps, "ours": ours,
                   "gymnax": peer, "gymnasium_single": gym1, "gymnasium_vector": gymv}
            ratio = ours["steps_per_s"] / peer["steps_per_s"] if peer else None
            row["ratio_vs_gymnax"] = ratio
            results["rows"].append(row)
            print(f"{env_id:<26}{n:>9}{ours['steps_per_s']:>14.3g}"
                  f"{(peer['steps_per_s'] if peer else float('nan')):>12.3g}"
                  f"{(ratio if ratio else float('nan')):>8.2f}{ours['compile_s']:>10.2f}",
                  flush=True)
            write_json(args.json, results)  # after every row: a run cut short keeps its rows
        if args.results:
            records.append(args.results, env_records(
                [r for r in results["rows"] if r["env"] == env_id], command, args.note))
        if gym1:
            best = max(r["ours"]["steps_per_s"] for r in results["rows"] if r["env"] == env_id)
            print(f"{env_id:<26} gymnasium CPU: single {gym1['steps_per_s']:.3g}/s"
                  + (f", vector x{cores} {gymv['steps_per_s']:.3g}/s" if gymv else "")
                  + f"; ours best / gymnasium single = {best / gym1['steps_per_s']:.3g}")
    if not any(r["gymnax"] for r in results["rows"]):
        print("note: gymnax is not installed; its columns are empty")
    write_json(args.json, results)
    plot_throughput(results["rows"], args.plot, f"raw env throughput, {device}")
    return results


if __name__ == "__main__":
    run_script(main)
