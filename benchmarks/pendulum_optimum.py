"""How often can *any* policy succeed on Pendulum-v1 (episode return >= -200)? A bound by dynamic
programming, to read the success targets against.

Finite-horizon value iteration over gymnasium's exact dynamics (g = 10, m = l = 1, dt = 0.05,
|u| <= 2, |thdot| <= 8, 200 steps, cost th^2 + 0.1 thdot^2 + 0.001 u^2) on a (theta, thdot)
grid with bilinear interpolation, then the time-indexed greedy policy of that value function is
rolled out on our `Pendulum-v1` from random starts (gymnasium's reset distribution:
theta ~ U(-pi, pi), thdot ~ U(-1, 1)). The rollout is a real episode, so its returns are
achievable; the grid's own estimate of the optimum is printed beside them. The success rate of
the rolled-out policy is a lower bound on the best achievable rate, the value function's is an
estimate of it.

A rate over 1,000 random starts moves by about 1.4 points from one draw of starts to the next
(67.7% to 74.0% over eight draws), more than the gap between a good policy and the optimum. So
`--paired-seeds S` plays the DP policy on exactly the episodes a training run's final
evaluation plays (`--num-seeds S --eval-episodes EPISODES --seed RUN_SEED`, from the same
keys), and `--records FILE` divides each matching Pendulum record's per-seed success by the
DP policy's on the same episodes:

    python benchmarks/pendulum_optimum.py --paired-seeds 8 --episodes 1000 \
        --records benchmarks/results/classic_control.json --json $OUT/pendulum_optimum.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import run_script, write_json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402

G, M, L, DT, MAX_SPEED, MAX_TORQUE, HORIZON = 10.0, 1.0, 1.0, 0.05, 8.0, 2.0, 200


def _wrap(th):
    return (th + jnp.pi) % (2 * jnp.pi) - jnp.pi


def _dynamics(th, thdot, u):
    cost = _wrap(th) ** 2 + 0.1 * thdot ** 2 + 0.001 * u ** 2
    thdot2 = jnp.clip(thdot + (3 * G / (2 * L) * jnp.sin(th) + 3.0 / (M * L ** 2) * u) * DT,
                      -MAX_SPEED, MAX_SPEED)
    return _wrap(th + thdot2 * DT), thdot2, cost


def _interp(v, th, thdot, n_th, n_w):
    """Bilinear interpolation of v (n_th x n_w, theta periodic) at (th, thdot)."""
    x = (th + jnp.pi) / (2 * jnp.pi) * n_th
    y = (thdot + MAX_SPEED) / (2 * MAX_SPEED) * (n_w - 1)
    x0, y0 = jnp.floor(x), jnp.clip(jnp.floor(y), 0, n_w - 2)
    fx, fy = x - x0, jnp.clip(y - y0, 0.0, 1.0)
    i0 = x0.astype(jnp.int32) % n_th
    i1 = (i0 + 1) % n_th
    j0 = y0.astype(jnp.int32)
    return ((1 - fx) * (1 - fy) * v[i0, j0] + fx * (1 - fy) * v[i1, j0]
            + (1 - fx) * fy * v[i0, j0 + 1] + fx * fy * v[i1, j0 + 1])


def value_iteration(n_th: int, n_w: int, n_u: int):
    """Cost-to-go tables V_t (t = 0..HORIZON) and the torques of the grid, as jitted arrays."""
    th = jnp.linspace(-jnp.pi, jnp.pi, n_th, endpoint=False)
    w = jnp.linspace(-MAX_SPEED, MAX_SPEED, n_w)
    us = jnp.linspace(-MAX_TORQUE, MAX_TORQUE, n_u)
    TH, W, U = jnp.meshgrid(th, w, us, indexing="ij")
    th2, w2, cost = _dynamics(TH, W, U)

    def backup(v_next, _):
        q = cost + _interp(v_next, th2, w2, n_th, n_w)
        v = q.min(-1)
        return v, v

    _, vs = jax.lax.scan(backup, jnp.zeros((n_th, n_w)), None, length=HORIZON)
    # vs[k] is the cost-to-go with k + 1 steps left; time t has HORIZON - t steps left.
    return jnp.concatenate([vs[::-1], jnp.zeros((1, n_th, n_w))]), us


def greedy_returns(v, us, reset_keys):
    """Returns of the greedy policy of v on our Pendulum-v1, one episode reset from each key
    (and the grid's estimate of each start's optimal return)."""
    env, params = envs.make("Pendulum-v1")
    n_th, n_w = v.shape[1:]

    def episode(k0):
        _, state = env.reset(k0, params)
        v0 = _interp(v[0], state.theta, state.theta_dot, n_th, n_w)

        def step(carry, t):
            state, key, total = carry
            key, k = jax.random.split(key)
            th2, w2, cost = _dynamics(state.theta, state.theta_dot, us)
            q = cost + _interp(v[t + 1], th2, w2, n_th, n_w)
            u = us[jnp.argmin(q)]
            _, state, r, *_ = env.step_env(k, state, u[None], params)
            return (state, key, total + r), None

        (_, _, total), _ = jax.lax.scan(step, (state, k0, 0.0), jnp.arange(HORIZON))
        return total, -v0

    return jax.jit(jax.vmap(episode))(reset_keys)


def paired_reset_keys(num_seeds: int, num_episodes: int, run_seed: int):
    """[seeds, episodes] reset keys of a run's final evaluation (`jaxrl.run.evaluation_key`)."""
    from jaxrl import episodes
    from jaxrl.run import evaluation_key

    return jax.vmap(lambda k: episodes.reset_keys(k, num_episodes))(
        episodes.seed_keys(evaluation_key(run_seed), num_seeds))


def read_records(path: str) -> list[dict]:
    """The records of a results file (a JSON list of objects); ValueError, one line, else."""
    import json

    try:
        with open(path) as f:
            recs = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path!r} is not a results file: {e}") from None
    if not isinstance(recs, list) or not all(isinstance(r, dict) for r in recs):
        raise ValueError(f"{path!r} is not a results file (a JSON list of records)")
    return recs


def matching_records(recs: list[dict], num_seeds: int, num_episodes: int, run_seed: int
                     ) -> list[dict]:
    """The Pendulum-v1 records of `recs` whose final evaluation played the paired episodes."""
    import shlex

    out = []
    for r in recs:
        if r.get("env") != "Pendulum-v1" or r.get("kind") or r.get("success_per_seed") is None:
            continue
        words = shlex.split(r["command"])
        seed = int(words[words.index("--seed") + 1]) if "--seed" in words else 0
        if (r["seeds"], r["eval_episodes"], seed) == (num_seeds, num_episodes, run_seed) \
                and not r.get("config") and not r.get("pbt"):
            out.append(r)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="512,321,41", help="theta, thdot and torque points")
    p.add_argument("--episodes", type=int, default=1000, help="episodes (per seed, when paired)")
    p.add_argument("--seed", type=int, default=0, help="the draw of starts (unpaired)")
    p.add_argument("--paired-seeds", type=int, default=0, metavar="S",
                   help="play the episodes of a run's final evaluation with --num-seeds S "
                        "(0: --episodes fresh starts drawn from --seed)")
    p.add_argument("--run-seed", type=int, default=0, help="that run's --seed")
    p.add_argument("--records", default=None, metavar="FILE",
                   help="with --paired-seeds: compare the Pendulum-v1 records of FILE that "
                        "evaluated on the same episodes, seed by seed")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    try:
        n_th, n_w, n_u = (int(x) for x in args.grid.split(","))
    except ValueError:
        p.error(f"--grid expects three integers, got {args.grid!r}")
    if args.episodes < 1 or args.paired_seeds < 0:
        p.error("--episodes must be >= 1 and --paired-seeds >= 0")
    if args.records and not args.paired_seeds:
        p.error("--records compares seed by seed: it needs --paired-seeds")
    if args.records and not os.path.isfile(args.records):
        p.error(f"--records: no such file {args.records!r}")
    recs = None
    if args.records:
        try:
            recs = read_records(args.records)  # read once, before the value iteration
        except ValueError as e:
            p.error(f"--records: {e}")
    t0 = time.perf_counter()
    v, us = jax.jit(value_iteration, static_argnums=(0, 1, 2))(n_th, n_w, n_u)
    seeds = max(1, args.paired_seeds)
    keys = (paired_reset_keys(args.paired_seeds, args.episodes, args.run_seed)
            if args.paired_seeds else
            jax.vmap(lambda k: jax.random.split(k)[0])(  # each draw's reset key, as before
                jax.random.split(jax.random.key(args.seed), args.episodes))[None])
    returns, estimate = (np.asarray(x).reshape(seeds, args.episodes) for x in
                         greedy_returns(v, us, keys.reshape(-1)))
    per_seed = (returns >= -200).mean(axis=1)
    rate, est_rate = float(np.median(per_seed)), float(np.mean(estimate >= -200))
    where = (f"the final-evaluation episodes of {seeds} seeds (run seed {args.run_seed})"
             if args.paired_seeds else f"{args.episodes} starts drawn from seed {args.seed}")
    print(f"grid {n_th}x{n_w}, {n_u} torques, {time.perf_counter() - t0:.0f} s: greedy DP policy "
          f"on {where}: mean return {returns.mean():.1f}, worst {returns.min():.1f}, success "
          f"(>= -200) {rate:.1%}" + (f" median [{per_seed.min():.1%}, {per_seed.max():.1%}]"
                                     if args.paired_seeds else "")
          + f"; the grid's optimum estimate {estimate.mean():.1f}, success {est_rate:.1%}")
    results = {"date": time.strftime("%Y-%m-%d"), "grid": [n_th, n_w, n_u],
               "episodes": args.episodes, "paired_seeds": args.paired_seeds,
               "run_seed": args.run_seed, "return_mean": float(returns.mean()),
               "return_min": float(returns.min()), "success_rate": rate,
               "success_per_seed": [round(float(x), 4) for x in per_seed],
               "estimate_mean": float(estimate.mean()), "estimate_success_rate": est_rate,
               "returns_quantiles": np.quantile(returns, [0, .01, .05, .5]).tolist()}
    if args.records:
        results["records"] = []
        for r in matching_records(recs, seeds, args.episodes, args.run_seed):
            ratio = np.asarray(r["success_per_seed"]) / np.maximum(per_seed, 1e-9)
            row = {"algo": r["algo"], "device": r["device"], "date": r["date"],
                   "wall_seconds": r["wall_seconds"],
                   "success_median": float(np.median(r["success_per_seed"])),
                   "ratio_per_seed": [round(float(x), 4) for x in ratio],
                   "ratio_median": float(np.median(ratio))}
            results["records"].append(row)
            print(f"  {r['algo']:5s} {r['device']:12s} {r['date']} {r['wall_seconds']:7.1f} s: "
                  f"success {row['success_median']:.1%}, of the DP policy's on the same "
                  f"episodes {row['ratio_median']:.1%} [{ratio.min():.1%}, {ratio.max():.1%}]")
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
