"""Profile the slowest path we have, the lander's auto-resetting step, and say what bounds it.

Runs the same jitted scan as `lander_throughput.py` under `jax.profiler.trace` (with a Perfetto
trace), reads the trace back and sums the device's events by name: how many kernels one env step
launches, how long the device was busy against the wall-clock, and which kernels take the time.
Two batch sizes are profiled so that the per-step cost can be split into a part that does not
grow with the batch (launch latency of a serial chain of small kernels) and a part that does
(arithmetic and memory traffic).

    python benchmarks/profile_lander.py --json $OUT/profile.json --trace-dir $OUT/trace
    python benchmarks/profile_lander.py --quick        # a CPU smoke run
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import glob
import gzip
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import int_list, run_script, write_json  # noqa: E402

import jax  # noqa: E402
from lander_throughput import MODES, _run  # noqa: E402

import envs  # noqa: E402


def _device_pids(events):
    """Process ids of the trace's device (GPU/TPU) timelines; on a CPU backend, of the host's
    XLA executor threads (there the 'kernels' are XLA's thunks)."""
    names = {e["pid"]: e.get("args", {}).get("name", "") for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    dev = {p for p, n in names.items() if "/device:" in n and "CPU" not in n.upper()}
    return dev or set(names)


def read_trace(trace_dir: str):
    """The newest Perfetto trace under `trace_dir`, as its list of events."""
    files = sorted(glob.glob(os.path.join(trace_dir, "**", "*perfetto_trace.json.gz"),
                             recursive=True), key=os.path.getmtime)
    if not files:
        raise FileNotFoundError(f"no perfetto trace under {trace_dir}")
    with gzip.open(files[-1], "rt") as f:
        data = json.load(f)
    return data["traceEvents"] if isinstance(data, dict) else data


def _busiest_line(events, pids):
    """(pid, tid) of the busiest timeline of the device (most events). A device's trace has several
    lines (XLA modules, XLA ops, one per stream) that cover the same time; summing them all would
    count a kernel twice, so one line is read: the stream that ran the most kernels."""
    counts = collections.Counter((e["pid"], e.get("tid")) for e in events
                                 if e.get("ph") == "X" and e.get("pid") in pids and "dur" in e)
    return counts.most_common(1)[0][0] if counts else None


def _union_us(events) -> float:
    """Microseconds covered by at least one of the events (their intervals merged)."""
    covered, end = 0.0, float("-inf")
    for e in sorted(events, key=lambda e: e["ts"]):
        start, stop = e["ts"], e["ts"] + e["dur"]
        if stop > end:
            covered += stop - max(start, end)
            end = stop
    return covered


def summarise(events, steps: int, top: int = 12):
    """One device line's events summed by name: count per env step, busy time, the longest."""
    line = _busiest_line(events, _device_pids(events))
    if line is None:
        return {"kernels": 0}
    threads = {(e["pid"], e.get("tid")): e.get("args", {}).get("name", "") for e in events
               if e.get("ph") == "M" and e.get("name") == "thread_name"}
    kernels = [e for e in events if e.get("ph") == "X" and (e["pid"], e.get("tid")) == line
               and "dur" in e]
    t0 = min(e["ts"] for e in kernels)
    t1 = max(e["ts"] + e["dur"] for e in kernels)
    by_name = collections.defaultdict(lambda: [0, 0.0])
    for e in kernels:
        by_name[e["name"]][0] += 1
        by_name[e["name"]][1] += e["dur"]
    total = sum(e["dur"] for e in kernels)
    busy = _union_us(kernels)  # events nest on some lines (CPU thunks): time covered, once
    ranked = sorted(by_name.items(), key=lambda kv: -kv[1][1])
    return {
        "line": threads.get(line, str(line)),
        "kernels": len(kernels),
        "kernels_per_step": len(kernels) / steps,
        "span_us": t1 - t0,
        "busy_us": busy,
        "busy_fraction": busy / max(t1 - t0, 1e-9),
        "event_us_sum": total,
        "mean_kernel_us": total / len(kernels),
        "top": [{"name": n[:90], "count": c, "total_us": d, "share": d / total}
                for n, (c, d) in ranked[:top]],
    }


def profile(env_id, mode, num_envs, steps, trace_dir):
    env, params = envs.make(env_id, **MODES[mode])
    key = jax.random.key(0)
    t = time.perf_counter()
    jax.block_until_ready(_run(env, params, num_envs, steps, key))
    compile_s = time.perf_counter() - t
    jax.block_until_ready(_run(env, params, num_envs, steps, jax.random.key(1)))
    sub = os.path.join(trace_dir, f"{num_envs}")
    with jax.profiler.trace(sub, create_perfetto_trace=True):
        t = time.perf_counter()
        jax.block_until_ready(_run(env, params, num_envs, steps, jax.random.key(2)))
        wall = time.perf_counter() - t
    s = summarise(read_trace(sub), steps)
    s.update(num_envs=num_envs, steps=steps, compile_s=compile_s, wall_s=wall,
             steps_per_s=num_envs * steps / wall, us_per_step=wall / steps * 1e6)
    return s


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="LunarLander-v3")
    p.add_argument("--mode", default="180/60", choices=list(MODES))
    p.add_argument("--batches", type=int_list, default="256,65536",
                   help="env batch sizes, comma-separated")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--trace-dir", default=None, help="keep the traces here (default: a temp dir)")
    p.add_argument("--json", default=None)
    p.add_argument("--quick", action="store_true", help="CPU smoke run: 16 and 64 envs, 10 steps")
    args = p.parse_args(argv)
    if args.quick:  # 64 envs x 10 steps is also lander_throughput's quick run: one compile less
        args.batches, args.steps, args.mode = [16, 64], 10, "30/10"
    device = jax.devices()[0].device_kind
    print(f"device: {device}; {args.env}, solver {args.mode}, {args.steps} steps per scan")
    # Without --trace-dir the traces are read, summarised and removed.
    with contextlib.ExitStack() as stack:
        trace_dir = args.trace_dir or stack.enter_context(
            tempfile.TemporaryDirectory(prefix="jaxrl_profile_"))
        rows = [profile(args.env, args.mode, n, args.steps, trace_dir) for n in args.batches]
    for r in rows:
        print(f"\n{r['num_envs']} envs: {r['steps_per_s']:.3g} steps/s, {r['us_per_step']:.0f} us "
              f"per step; {r['kernels_per_step']:.0f} device events per step, mean "
              f"{r.get('mean_kernel_us', 0):.1f} us; busy {r.get('busy_fraction', 0):.0%} "
              f"of the traced span (line {r.get('line')!r})")
        for k in r.get("top", [])[:8]:
            print(f"  {k['share']:6.1%} {k['count']:>7} x  {k['name']}")
    if len(rows) >= 2:
        a, b = rows[0], rows[-1]
        grow = (b["us_per_step"] - a["us_per_step"]) / (b["num_envs"] - a["num_envs"])
        fixed = a["us_per_step"] - grow * a["num_envs"]
        print(f"\nper step: {fixed:.0f} us that do not grow with the batch, "
              f"{grow * 1e3:.3f} ns per env more")
        results_split = {"fixed_us_per_step": fixed, "ns_per_env_per_step": grow * 1e3}
    else:
        results_split = {}
    results = {"device": device, "date": time.strftime("%Y-%m-%d"), "args": vars(args),
               "rows": rows, **results_split}
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
