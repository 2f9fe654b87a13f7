"""Raw env steps/s: our JAX envs at growing batch sizes against the peers, in one process.

Random actions inside one jitted `lax.scan` (auto-reset included), compile time reported apart,
warmed up twice and blocked on the result. Peers, where installed: gymnax (the same envs in
JAX, same device) and gymnasium on the CPU (one env in a Python loop, and `gymnasium.vector`
over all cores). A peer that is not installed is skipped with a note.

    python benchmarks/env_throughput.py --json results.json     # 2^8 .. 2^20 envs
    python benchmarks/env_throughput.py --quick                  # seconds on a CPU
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common import plot_throughput, write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import envs  # noqa: E402

CLASSIC = ["CartPole-v1", "Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Pendulum-v1"]


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def _ours(env, params, num_envs, num_steps, key):
    space = env.action_space(params)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)

    def body(carry, key):
        state, acc = carry
        k_a, k_s = jax.random.split(key)
        actions = jax.vmap(space.sample)(jax.random.split(k_a, num_envs))
        obs, state, reward, *_ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k_s, num_envs), state, actions, params)
        return (state, acc + reward.sum()), None

    (state, acc), _ = jax.lax.scan(body, (state, jnp.float32(0)), jax.random.split(key, num_steps))
    # Return the final state too: CartPole's and MountainCar's rewards are constants, and with
    # only their sum as output XLA drops the whole simulation as dead code.
    return acc, state


def time_jax(fn, *args, repeats=3):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))  # compile + first run
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(fn(*args))  # second warm-up (weak-type recompiles)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def bench_ours(env_id, num_envs, num_steps):
    env, params = envs.make(env_id)
    compile_s, run_s = time_jax(_ours, env, params, num_envs, num_steps, jax.random.key(0))
    return {"compile_s": compile_s, "steps_per_s": num_envs * num_steps / run_s}


def bench_gymnax(env_id, num_envs, num_steps):
    try:
        import gymnax
    except ImportError:
        return None
    env, params = gymnax.make(env_id)

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def run(num_envs, num_steps, key):
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)

        def body(carry, key):
            state, acc = carry
            k_a, k_s = jax.random.split(key)
            actions = jax.vmap(lambda k: env.action_space(params).sample(k))(
                jax.random.split(k_a, num_envs))
            out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_s, num_envs), state, actions, params)
            return (out[1], acc + out[2].sum()), None

        (state, acc), _ = jax.lax.scan(body, (state, jnp.float32(0)),
                                       jax.random.split(key, num_steps))
        return acc, state  # the state too, as for ours: no dead-code elimination

    compile_s, run_s = time_jax(run, num_envs, num_steps, jax.random.key(0))
    return {"compile_s": compile_s, "steps_per_s": num_envs * num_steps / run_s}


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


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default=",".join(CLASSIC))
    p.add_argument("--min-log2", type=int, default=8)
    p.add_argument("--max-log2", type=int, default=20)
    p.add_argument("--steps", type=int, default=1000, help="scan length per measurement")
    p.add_argument("--gym-steps", type=int, default=20000, help="gymnasium steps per measurement")
    p.add_argument("--json", default=None)
    p.add_argument("--plot", default=None, help="write steps/s against batch size as this PNG")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    if args.quick:
        args.min_log2, args.max_log2, args.steps, args.gym_steps = 4, 6, 50, 500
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
            steps = max(10, min(args.steps, (2**26) // n))  # keep the work per call bounded
            ours = bench_ours(env_id, n, steps)
            peer = bench_gymnax(env_id, n, steps)
            row = {"env": env_id, "num_envs": n, "scan_steps": steps, "ours": ours,
                   "gymnax": peer, "gymnasium_single": gym1, "gymnasium_vector": gymv}
            ratio = ours["steps_per_s"] / peer["steps_per_s"] if peer else None
            row["ratio_vs_gymnax"] = ratio
            results["rows"].append(row)
            print(f"{env_id:<26}{n:>9}{ours['steps_per_s']:>14.3g}"
                  f"{(peer['steps_per_s'] if peer else float('nan')):>12.3g}"
                  f"{(ratio if ratio else float('nan')):>8.2f}{ours['compile_s']:>10.2f}",
                  flush=True)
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
    main()
