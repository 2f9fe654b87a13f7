"""How often can *any* policy succeed on Pendulum-v1 (episode return >= -200)? A bound by dynamic
programming, to read the 99% success target against.

Finite-horizon value iteration over gymnasium's exact dynamics (g = 10, m = l = 1, dt = 0.05,
|u| <= 2, |thdot| <= 8, 200 steps, cost th^2 + 0.1 thdot^2 + 0.001 u^2) on a (theta, thdot)
grid with bilinear interpolation, then the time-indexed greedy policy of that value function is
rolled out on our `Pendulum-v1` from 1000 random starts (gymnasium's reset distribution:
theta ~ U(-pi, pi), thdot ~ U(-1, 1)). The rollout is a real episode, so its returns are
achievable; the grid's own estimate of the optimum is printed beside them. The success rate of
the rolled-out policy is a lower bound on the best achievable rate, the value function's is an
estimate of it.

    python benchmarks/pendulum_optimum.py --json $OUT/pendulum_optimum.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import write_json  # noqa: E402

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


def greedy_returns(v, us, n_episodes: int, seed: int):
    """Returns of the greedy policy of v on our Pendulum-v1 from its own reset draws."""
    env, params = envs.make("Pendulum-v1")
    n_th, n_w = v.shape[1:]

    def episode(key):
        k0, key = jax.random.split(key)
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

        (_, _, total), _ = jax.lax.scan(step, (state, key, 0.0), jnp.arange(HORIZON))
        return total, -v0

    keys = jax.random.split(jax.random.key(seed), n_episodes)
    return jax.jit(jax.vmap(episode))(keys)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="512,321,41", help="theta, thdot and torque points")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    try:
        n_th, n_w, n_u = (int(x) for x in args.grid.split(","))
    except ValueError:
        p.error(f"--grid expects three integers, got {args.grid!r}")
    t0 = time.perf_counter()
    v, us = jax.jit(value_iteration, static_argnums=(0, 1, 2))(n_th, n_w, n_u)
    returns, estimate = (np.asarray(x) for x in greedy_returns(v, us, args.episodes, args.seed))
    rate, est_rate = float(np.mean(returns >= -200)), float(np.mean(estimate >= -200))
    print(f"grid {n_th}x{n_w}, {n_u} torques, {time.perf_counter() - t0:.0f} s: greedy DP policy "
          f"over {args.episodes} episodes: mean return {returns.mean():.1f}, worst "
          f"{returns.min():.1f}, success (>= -200) {rate:.1%}; the grid's optimum estimate "
          f"{estimate.mean():.1f}, success {est_rate:.1%}")
    results = {"date": time.strftime("%Y-%m-%d"), "grid": [n_th, n_w, n_u],
               "episodes": args.episodes, "return_mean": float(returns.mean()),
               "return_min": float(returns.min()), "success_rate": rate,
               "estimate_mean": float(estimate.mean()), "estimate_success_rate": est_rate,
               "returns_quantiles": np.quantile(returns, [0, .01, .05, .5]).tolist()}
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    main()
