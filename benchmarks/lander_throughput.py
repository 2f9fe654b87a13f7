"""LunarLander steps/s: the JAX port at 4096 / 16384 / 65536 envs against gymnasium's Box2D on CPU.

Random actions inside one jitted `lax.scan` with auto-reset (a reset contains a physics step, so
this is the honest cost), compile time reported apart, warmed up twice and blocked on the result.
Every observation and reward of every measured step is checked for NaN/inf. Solver modes: Box2D's
180/60 iterations (reference-faithful, the default) and 30/10 (fast). The peer, in the same
process: gymnasium's `LunarLander-v3` (box2d 2.3.10) as one env in a Python loop, and
`gymnasium.vector` (async) over all CPU cores.

    python benchmarks/lander_throughput.py --json lander.json
    python benchmarks/lander_throughput.py --quick            # a CPU smoke run
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common import int_list, run_script, write_json  # noqa: E402

import jax
import jax.numpy as jnp
from env_throughput import bench_gymnasium, time_jax

import envs

MODES = {"180/60": dict(), "30/10": dict(velocity_iterations=30, position_iterations=10)}


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def _run(env, params, num_envs, num_steps, key):
    space = env.action_space(params)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)

    def body(carry, key):
        state, acc, finite, episodes = carry
        k_a, k_s = jax.random.split(key)
        actions = jax.vmap(space.sample)(jax.random.split(k_a, num_envs))
        obs, state, reward, term, trunc, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k_s, num_envs), state, actions, params)
        finite &= jnp.all(jnp.isfinite(obs)) & jnp.all(jnp.isfinite(reward))
        finite &= jnp.all(jnp.isfinite(info["final_obs"]))
        return (state, acc + reward.sum(), finite, episodes + jnp.sum(term | trunc)), None

    init = (state, jnp.float32(0), jnp.bool_(True), jnp.int32(0))
    (_, acc, finite, episodes), _ = jax.lax.scan(body, init, jax.random.split(key, num_steps))
    return acc, finite, episodes


def bench(env_id, mode, num_envs, num_steps):
    env, params = envs.make(env_id, **MODES[mode])
    compile_s, run_s = time_jax(_run, env, params, num_envs, num_steps, jax.random.key(0))
    _, finite, episodes = _run(env, params, num_envs, num_steps, jax.random.key(1))
    return {"compile_s": compile_s, "steps_per_s": num_envs * num_steps / run_s,
            "finite": bool(finite), "episodes": int(episodes),
            "finite_checked_steps": num_envs * num_steps}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default="LunarLander-v3,LunarLanderContinuous-v3")
    p.add_argument("--batches", type=int_list, default="4096,16384,65536",
                   help="env batch sizes, comma-separated")
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--steps", type=int, default=100, help="scan length per measurement")
    p.add_argument("--gym-steps", type=int, default=20000)
    p.add_argument("--json", default=None)
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    if args.quick:
        args.batches, args.steps, args.gym_steps, args.modes = [64], 10, 300, "30/10"
    device = jax.devices()[0].device_kind
    cores = os.cpu_count() or 1
    print(f"device: {device}; {args.steps} auto-resetting steps per scan; gymnasium vector over "
          f"{cores} cores")
    results = {"device": device, "date": time.strftime("%Y-%m-%d"), "args": vars(args),
               "rows": [], "gymnasium": {}}
    for env_id in args.envs.split(","):
        gym1 = bench_gymnasium(env_id, args.gym_steps)
        gymv = bench_gymnasium(env_id, args.gym_steps * 4, vector_envs=cores) if cores > 1 else None
        results["gymnasium"][env_id] = {"single": gym1, "vector": gymv}
        if gym1:
            print(f"{env_id}: gymnasium Box2D CPU single {gym1['steps_per_s']:.3g}/s"
                  + (f", vector x{cores} {gymv['steps_per_s']:.3g}/s" if gymv else ""))
        print(f"{'env':<26}{'mode':>7}{'envs':>8}{'steps/s':>11}{'x single':>10}{'x vector':>10}"
              f"{'compile s':>10}{'finite':>7}")
        for mode in args.modes.split(","):
            for n in args.batches:
                ours = bench(env_id, mode, n, args.steps)
                r1 = ours["steps_per_s"] / gym1["steps_per_s"] if gym1 else None
                rv = ours["steps_per_s"] / gymv["steps_per_s"] if gymv else None
                results["rows"].append({"env": env_id, "mode": mode, "num_envs": n, "ours": ours,
                                        "ratio_vs_single": r1, "ratio_vs_vector": rv})
                print(f"{env_id:<26}{mode:>7}{n:>8}{ours['steps_per_s']:>11.3g}"
                      f"{(r1 or float('nan')):>10.1f}{(rv or float('nan')):>10.1f}"
                      f"{ours['compile_s']:>10.1f}{ours['finite']!s:>7}", flush=True)
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
