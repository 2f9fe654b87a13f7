"""A3C (K actors x E envs, emulated asynchrony) against A2C with the same total envs, one process.

For each env: env steps/s after compile, compile time, greedy evaluation return and the mean
staleness of A3C's pushes. Both run the same n-step actor-critic loss and optimizer; A2C takes
one averaged gradient per round, A3C applies K gradients one after another.

    python benchmarks/a3c_vs_a2c.py                       # K=256 x 16 envs (a GPU run)
    python benchmarks/a3c_vs_a2c.py --quick               # seconds on a CPU
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common import run_script, write_json  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
import jaxrl  # noqa: E402,F401
from jaxrl import evaluate, loop  # noqa: E402
from jaxrl.agents import a2c, a3c  # noqa: E402


def bench(algo, env, env_params, total_steps, num_seeds, chunks, eval_episodes):
    upc, num_chunks = loop.plan_chunks(algo.steps_per_update, total_steps,
                                       max(1, total_steps // algo.steps_per_update // chunks))
    trainer = loop.make_train(algo, num_seeds, upc)
    states = trainer.init(jax.random.key(0))
    compile_s = trainer.compile(states)
    t0 = time.perf_counter()
    states, history = loop.run(trainer, states, num_chunks)
    jax.block_until_ready(states)
    run_s = time.perf_counter() - t0
    steps = num_chunks * trainer.steps_per_chunk * num_seeds
    res = evaluate.evaluate_seeds(algo, env, env_params, states, jax.random.key(1), eval_episodes)
    last = history[-1].metrics
    return {
        "env_steps": steps,
        "compile_s": round(compile_s, 2),
        "run_s": round(run_s, 2),
        "steps_per_s": steps / run_s,
        "eval_return_per_seed": [round(float(x), 1) for x in np.asarray(res.returns.mean(axis=1))],
        "staleness_mean": float(np.mean(last["staleness_mean"])) if "staleness_mean" in last
        else 0.0,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default="CartPole-v1,Acrobot-v1")
    p.add_argument("--actors", type=int, default=256)
    p.add_argument("--envs-per-actor", type=int, default=16)
    p.add_argument("--t-max", type=int, default=5)
    p.add_argument("--total-steps", type=int, default=20_000_000)
    p.add_argument("--num-seeds", type=int, default=1)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--quick", action="store_true", help="tiny sizes: a CPU smoke run")
    args = p.parse_args(argv)
    if args.quick:
        args.actors, args.envs_per_actor, args.total_steps = 4, 2, 4_000
    device = jax.devices()[0].device_kind
    print(f"device: {device}; A3C K={args.actors} x {args.envs_per_actor} envs, t_max "
          f"{args.t_max}; A2C {args.actors * args.envs_per_actor} envs; "
          f"{args.total_steps:,} steps per seed")
    results = {"device": device, "args": vars(args), "runs": []}
    header = f"{'env':<14}{'algo':<6}{'steps/s':>12}{'compile s':>11}{'staleness':>11}  eval return"
    print(header)
    for env_id in args.envs.split(","):
        env, env_params = envs.make(env_id)
        algos = {
            "a3c": a3c.make(env, env_params, a3c.A3CConfig(
                num_actors=args.actors, envs_per_actor=args.envs_per_actor, t_max=args.t_max,
                optimizer="adam", lr=args.lr)),
            "a2c": a2c.make(env, env_params, a2c.A2CConfig(
                num_envs=args.actors * args.envs_per_actor, rollout_len=args.t_max, lr=args.lr)),
        }
        for name, algo in algos.items():
            r = bench(algo, env, env_params, args.total_steps, args.num_seeds, 10, 16)
            r.update(env=env_id, algo=name)
            results["runs"].append(r)
            print(f"{env_id:<14}{name:<6}{r['steps_per_s']:>12.3g}{r['compile_s']:>11.1f}"
                  f"{r['staleness_mean']:>11.1f}  {r['eval_return_per_seed']}", flush=True)
        a3c_r, a2c_r = results["runs"][-2], results["runs"][-1]
        print(f"{env_id:<14}a3c/a2c steps/s ratio {a3c_r['steps_per_s'] / a2c_r['steps_per_s']:.3f}")
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
