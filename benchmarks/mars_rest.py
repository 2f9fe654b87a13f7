"""Why a trained Mars-lander agent does not land when it could: the greedy episodes still flying
after `--steps` steps while resting on the flag (both legs on the ground, inside the 0.5 m
landing zone), and from each of those states two continuations of `--steps` more steps:

- the greedy policy (what the agent does);
- the engines off (what it would earn by waiting: the lander lands once it has been still for
  Box2D's 0.5 s, 25 steps).

It prints, per continuation, how many of those episodes landed and their mean discounted return
(at the run's gamma), and for DQN the Q-values of the resting states: a Q-value near the hover
value 0.5 / (1 - gamma) (times the run's `zone_bonus_scale`) and far below the engines-off
return says the agent has not learnt what waiting is worth.

    python benchmarks/mars_rest.py RUN_DIR [--seed-index 0] [--episodes 100] [--steps 500]

RUN_DIR is a run folder with a checkpoint (`python -m jaxrl.train ... --out RUN_DIR`, or one
of `benchmarks/landers.py --out`'s folders).
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import load_run, run_script, write_json  # noqa: E402


def run_parser(doc: str, episodes: int, key: int) -> argparse.ArgumentParser:
    """The arguments of the scripts that look at a trained Mars run: the run folder, the seed,
    how many greedy episodes, their PRNG seed and a JSON path."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", help="a run folder of a MarsLander-v0 / MarsLanderContinuous-v0 run")
    p.add_argument("--seed-index", type=int, default=0, help="which of the run's seeds (0-based)")
    p.add_argument("--episodes", type=int, default=episodes, help="greedy episodes played at once")
    p.add_argument("--key", type=int, default=key, help="PRNG seed of the episodes")
    p.add_argument("--json", default=None, help="also write the results here")
    return p


def parse(argv):
    p = run_parser(__doc__, episodes=100, key=7)
    p.add_argument("--steps", type=int, default=500,
                   help="steps before the look, and the length of each continuation")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.steps < 1:
        p.error("--episodes and --steps must be positive")
    return args


def load(run_dir: str, seed_index: int, prog: str = "mars_rest.py"):
    """(setup, the seed's policy params, the run's gamma) of a run folder's last checkpoint; a
    one-line error, named after `prog`, for a folder that is not a Mars run with one."""
    import jax

    s, params, gamma, _ = load_seeds(run_dir, prog, seed_index)
    return s, jax.tree.map(lambda x: x[seed_index], params), gamma


def load_seeds(run_dir: str, prog: str = "mars_rest.py", seed_index: int = 0):
    """(setup, the policy params of every run stacked on a leading axis, the run's gamma, its
    seeds per member) of a run folder's last checkpoint: a sweep's or a population's run r is
    member r // seeds, seed r % seeds. A one-line error, named after `prog`, for a folder that
    is not a Mars run with one or that has no seed `seed_index`."""
    import jax

    def check(run):
        if not run.env.startswith("MarsLander"):
            return f"{run_dir} trained {run.env}, not a Mars lander"
        if not 0 <= seed_index < run.num_seeds:
            return f"--seed-index {seed_index} is outside the run's {run.num_seeds} seed(s)"
        return None

    loaded = load_run(run_dir, prog, check)
    s = loaded.setup
    params = jax.vmap(s.algo.policy_params)(loaded.states)
    return s, params, float(getattr(loaded.cfg, "gamma", 0.99)), loaded.run.num_seeds


def q_function(s):
    """obs -> Q-values for a DQN run (the run's own network), else None."""
    if s.algo.name != "dqn":
        return None
    from jaxrl.agents.dqn import make_q_net

    space = s.env.observation_space(s.env_params)
    return make_q_net(s.algo.config, s.env.action_space(s.env_params).n, space.shape).apply


def fires_no_engine(action):
    """[n] bool: the lander's own engine rule (`throttle`) leaves both engines off; the batch is
    continuous where each action is a vector."""
    import jax

    from envs.lander.lunar_lander import throttle

    m_power, s_power, _ = jax.vmap(lambda a: throttle(a, action.ndim == 2))(action)
    return (m_power == 0.0) & (s_power == 0.0)


def player(s, params, n: int, steps: int, gamma: float):
    """A jitted (obs, state, key, engines_off) -> continuation: `steps` steps of `n` episodes,
    greedy or with the engines off (one program for both: `engines_off` is traced)."""
    import jax
    import jax.numpy as jnp

    env, ep = s.env, s.env_params
    off = jnp.zeros(env.action_space(ep).shape, env.action_space(ep).dtype)

    def play(obs, st, key, engines_off):
        def body(c, k):
            obs, st, done, ret, disc, landed_at, t = c
            k_act, k_env = jax.random.split(k)
            greedy = jax.vmap(s.algo.act, in_axes=(None, 0, 0, None))(
                params, obs, jax.random.split(k_act, n), True)
            a = jnp.where(engines_off, jnp.broadcast_to(off, greedy.shape), greedy)
            o2, st2, r, term, info = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, n), st, a, ep)
            ret = ret + jnp.where(done, 0.0, disc * r)
            landed_at = jnp.where(~done & info["landed"], t, landed_at)
            stop = done | term

            def keep(new, old):
                return jnp.where(stop.reshape((-1,) + (1,) * (new.ndim - 1)), old, new)

            # Per step: the episodes still going, and whether the greedy action fires nothing.
            return (keep(o2, obs), jax.tree.map(keep, st2, st), stop, ret, disc * gamma,
                    landed_at, t + 1), (~done, fires_no_engine(greedy))

        init = (obs, st, jnp.zeros(n, bool), jnp.zeros(n), jnp.ones(n),
                jnp.full(n, -1, jnp.int32), jnp.int32(1))
        (obs, st, done, ret, _, landed_at, _), (going, noop) = jax.lax.scan(
            body, init, jax.random.split(key, steps))
        return obs, st, done, ret, landed_at, going, noop

    return jax.jit(play)


# Steps since the look, in bins, for the no-engine share of the engines-off continuation.
NO_ENGINE_BINS = ((0, 5), (5, 10), (10, 20), (20, 40))


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from envs.lander.mars import LANDING_ZONE

    s, params, gamma = load(args.run_dir, args.seed_index)
    n = args.episodes
    play = player(s, params, n, args.steps, gamma)
    k_reset, k_first, k_next = jax.random.split(jax.random.key(args.key), 3)
    # Jitted: the lander's reset run op by op costs more than compiling it (~2x, CPU).
    reset = jax.jit(jax.vmap(s.env.reset, in_axes=(0, None)))
    obs, st = reset(jax.random.split(k_reset, n), s.env_params)
    obs, st, done, *_ = play(obs, st, k_first, False)
    obs_np = np.asarray(obs)
    at_rest = (~np.asarray(done) & (obs_np[:, 6] > 0) & (obs_np[:, 7] > 0)
               & (np.abs(obs_np[:, 0]) <= LANDING_ZONE))
    result = {"run_dir": args.run_dir, "seed_index": args.seed_index, "episodes": n,
              "steps": args.steps, "gamma": gamma,
              "flying_at_look": int((~np.asarray(done)).sum()),
              "at_rest_on_flag": int(at_rest.sum()),
              "hover_value": 0.5 * float(s.env_params.zone_bonus_scale) / (1.0 - gamma)}
    print(f"{s.algo.name} {s.env.id}, seed {args.seed_index}: of {n} greedy episodes, "
          f"{result['flying_at_look']} still flying after {args.steps} steps, "
          f"{result['at_rest_on_flag']} of them resting on the flag")
    for name, engines_off in (("greedy", False), ("engines off", True)):
        _, _, _, ret, landed_at, going, noop = map(np.asarray,
                                                   play(obs, st, k_next, engines_off))
        landed = landed_at[at_rest] > 0
        row = {"landed": int(landed.sum()),
               "mean_discounted_return": float(ret[at_rest].mean()) if at_rest.any() else None,
               "median_steps_to_land": float(np.median(landed_at[at_rest][landed]))
               if landed.any() else None}
        if engines_off:
            # Left alone, would the agent itself have kept still? The share of the resting
            # episodes' steps (until each ended) whose greedy action fires no engine, by steps
            # since the look: where it is low, the agent would fire and restart Box2D's sleep
            # timer.
            row["greedy_no_engine_share"] = {}
            for lo, hi in NO_ENGINE_BINS:
                m = going[lo:hi][:, at_rest]
                share = float(noop[lo:hi][:, at_rest][m].mean()) if m.any() else None
                row["greedy_no_engine_share"][f"{lo}-{hi - 1}"] = share
        result[name.replace(" ", "_")] = row
        if at_rest.any():
            print(f"  {name:>11}: {row['landed']} of {at_rest.sum()} landed within {args.steps} "
                  f"steps; mean discounted return {row['mean_discounted_return']:.1f} "
                  f"(gamma {gamma})"
                  + (f"; median {row['median_steps_to_land']:.0f} steps to land"
                     if landed.any() else ""))
            if engines_off:
                shares = ", ".join(f"{k}: {'-' if v is None else f'{v:.2f}'}"
                                   for k, v in row["greedy_no_engine_share"].items())
                print(f"               share of those steps whose greedy action fires no "
                      f"engine (by steps since the look): {shares}")
    q = q_function(s)
    if q is not None and at_rest.any():
        qv = np.asarray(q(params, jnp.asarray(obs_np[at_rest])))
        result["q_at_rest_mean"] = qv.mean(0).tolist()
        best_two = np.sort(qv, 1)[:, -2:]
        result["q_action_gap_median"] = float(np.median(best_two[:, 1] - best_two[:, 0]))
        print(f"  Q at rest (mean per action): {[round(float(v), 2) for v in qv.mean(0)]}; "
              f"the hover value (the zone's +0.5 a step forever) is "
              f"{result['hover_value']:.1f}; median gap between the best two actions "
              f"{result['q_action_gap_median']:.3f}")
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    run_script(main)
