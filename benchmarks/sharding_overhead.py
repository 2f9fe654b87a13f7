"""What the sharded code path costs: the same training chunks through `loop.make_train` without
shardings and with `jaxrl.sharding`'s NamedShardings over a mesh of the visible devices.

On one device the mesh has one entry, so the ratio is the pure cost of the sharded path
(explicit in/out shardings, `device_put` of the state); on several it is the scaling of the same
per-device work. Timings alternate between the two paths (best of `--repeats`), after compile.

    python benchmarks/sharding_overhead.py --json sharding.json
    python benchmarks/sharding_overhead.py --quick
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common import run_script, write_json  # noqa: E402

import jax  # noqa: E402

# (algo, env, seeds, overrides): several seeds shard the seeds axis; one seed, its envs.
CASES = [
    ("ppo", "CartPole-v1", 64, []),
    ("dqn", "CartPole-v1", 64, []),
    ("a2c", "CartPole-v1", 1, ["--num-envs", "4096"]),
]


def bench_case(algo, env_id, seeds, overrides, chunks, repeats, mesh_spec):
    from jaxrl import loop, sharding
    from jaxrl.flags import parse_args
    from jaxrl.run import setup

    run, cfg, _ = parse_args(["--algo", algo, "--env", env_id, "--num-seeds", str(seeds),
                              *overrides])
    s = setup(run, cfg)
    plain = s.trainer
    states = plain.init(jax.random.key(0), s.hp, seeds_per_member=run.num_seeds)
    mesh = sharding.make_mesh(mesh_spec)
    shardings = sharding.state_shardings(states, mesh, s.num_runs, getattr(cfg, "num_envs", None))
    sharded = loop.make_train(s.algo, s.num_runs, s.updates_per_chunk, state_sharding=shardings)
    sharded_states = sharding.shard(jax.tree.map(jax.numpy.copy, states), shardings)

    def timed(trainer, st):
        t0 = time.perf_counter()
        for _ in range(chunks):
            st, metrics = trainer.chunk(st)
        jax.block_until_ready((st, metrics))
        return time.perf_counter() - t0, st

    # The chunk donates its input state: each path carries its own state on from timing to
    # timing (the sharded one starts from a copy).
    current = {"plain": states, "sharded": sharded_states}
    trainers = {"plain": plain, "sharded": sharded}
    best = {"plain": float("inf"), "sharded": float("inf")}
    for i in range(2 + repeats):  # two warm-ups (compile; weak-type recompiles), then timings
        for name in ("plain", "sharded"):
            dt, current[name] = timed(trainers[name], current[name])
            if i >= 2:
                best[name] = min(best[name], dt)
    steps = chunks * plain.steps_per_chunk * s.num_runs
    return {"algo": algo, "env": env_id, "seeds": seeds, "devices": int(mesh.devices.size),
            "env_steps": steps, "plain_s": best["plain"], "sharded_s": best["sharded"],
            "plain_steps_per_s": steps / best["plain"],
            "sharded_steps_per_s": steps / best["sharded"],
            "cost": best["sharded"] / best["plain"] - 1.0}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chunks", type=int, default=5, help="chunks per timing")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--devices", default="all", help="the mesh: 'all' or N devices")
    p.add_argument("--json", default=None)
    p.add_argument("--quick", action="store_true", help="one case, 1 chunk, 1 repeat")
    args = p.parse_args(argv)
    cases = CASES
    if args.quick:
        cases, args.chunks, args.repeats = [("ppo", "CartPole-v1", 2, [])], 1, 1
    device = jax.devices()[0].device_kind
    print(f"device: {device} x {len(jax.devices())}; best of {args.repeats}, {args.chunks} chunks")
    print(f"{'case':<34}{'devices':>8}{'plain steps/s':>15}{'sharded steps/s':>17}{'cost':>8}")
    rows = []
    for algo, env_id, seeds, overrides in cases:
        r = bench_case(algo, env_id, seeds, overrides, args.chunks, args.repeats, args.devices)
        rows.append(r)
        print(f"{f'{algo} {env_id} {seeds} seed(s)':<34}{r['devices']:>8}"
              f"{r['plain_steps_per_s']:>15.3g}{r['sharded_steps_per_s']:>17.3g}"
              f"{r['cost']:>+8.1%}", flush=True)
    results = {"device": device, "device_count": len(jax.devices()),
               "date": time.strftime("%Y-%m-%d"), "args": vars(args), "rows": rows}
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
