"""Where a trained Mars-lander agent's greedy episodes fail: the lander's last state in each
episode that crashed or fell asleep off the flag.

A crash (the -200: hull contact or out of frame) is put in one of four places, by the last
observation before it:

- tipped over on the pad: within the flat pad around the flag, tilted past `--tip` radians;
- hard landing on the pad: within the pad, upright;
- on the rough terrain: outside the pad, inside the frame;
- out of frame: left or right of the world, or above 1.3 x the viewport.

An episode that fell asleep off the flag (at rest outside the 0.5 m landing zone, no bonus) is
described by its distance to the flag, in units of the landing zone (1.0 = its edge): values
just above 1 are landings that missed by centimetres, large ones rests far from the flag.

    python benchmarks/mars_endings.py RUN_DIR [--seed-index 0] [--episodes 200]

RUN_DIR is a run folder with a checkpoint (`python -m jaxrl.train ... --out RUN_DIR`, or one
of `benchmarks/landers.py --out`'s folders).
"""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from mars_rest import load, run_parser, write_json  # noqa: E402

CRASH_PLACES = ("tipped_on_pad", "hard_landing_on_pad", "on_terrain", "out_of_frame")


def parse(argv):
    p = run_parser(__doc__, episodes=200, key=11)
    p.add_argument("--tip", type=float, default=0.8,
                   help="tilt (radians) past which a crash on the pad counts as tipped over")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.tip <= 0:
        p.error("--episodes and --tip must be positive")
    return args


def play(s, params, n: int, key):
    """n greedy episodes to their ends: (EpisodeResult, the observation before each episode's
    final step, the lander's world x there in metres, the observation after it)."""
    import jax
    import jax.numpy as jnp

    from jaxrl.evaluate import EpisodeResult

    env, ep = s.env, s.env_params
    steps = int(ep.max_steps_in_episode)
    half_w = ep.width / 2

    @jax.jit
    def run(key):
        k_reset, k_run = jax.random.split(key)
        obs, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, n), ep)

        def body(c, k):
            obs, st, alive, ret, length, term_flag, last_r, last_obs, last_x, final = c
            k_act, k_env = jax.random.split(k)
            a = jax.vmap(s.algo.act, in_axes=(None, 0, 0, None))(
                params, obs, jax.random.split(k_act, n), True)
            o2, st2, r, term, _ = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, n), st, a, ep)
            world_x = st.flag[:, 0] + obs[:, 0] * half_w
            ret = ret + jnp.where(alive, r, 0.0)
            length = length + alive.astype(jnp.int32)
            last_obs = jnp.where(alive[:, None], obs, last_obs)
            last_x = jnp.where(alive, world_x, last_x)
            last_r = jnp.where(alive, r, last_r)
            final = jnp.where(alive[:, None], o2, final)
            term_flag = term_flag | (alive & term)
            stop = alive & term

            def keep(new, old):
                return jnp.where(stop.reshape((-1,) + (1,) * (new.ndim - 1)), old, new)

            return (keep(o2, obs), jax.tree.map(keep, st2, st), alive & ~term, ret, length,
                    term_flag, last_r, last_obs, last_x, final), None

        init = (obs, st, jnp.ones(n, bool), jnp.zeros(n), jnp.zeros(n, jnp.int32),
                jnp.zeros(n, bool), jnp.zeros(n), obs, jnp.zeros(n), obs)
        c, _ = jax.lax.scan(body, init, jax.random.split(k_run, steps))
        _, _, _, ret, length, term, last_r, last_obs, last_x, final = c
        return EpisodeResult(ret, length, term, last_r), last_obs, last_x, final

    return run(key)


def crash_places(last_obs, last_x, params, tip: float):
    """{place: bool [n]} for each episode's last pre-crash state (see the module docstring)."""
    import numpy as np

    half_w = params.width / 2
    chunk = params.width / (params.chunks - 1)
    pad_half = 0.5 * params.pad_chunks * chunk / half_w  # observation units
    x, angle = np.asarray(last_obs[:, 0]), np.asarray(last_obs[:, 4])
    world_x = np.asarray(last_x)
    out = (world_x <= 0.0) | (world_x >= params.width) | (last_obs[:, 1] > 1.3)
    on_pad = ~out & (np.abs(x) <= pad_half)
    tipped = np.abs(angle) > tip
    return {"tipped_on_pad": on_pad & tipped, "hard_landing_on_pad": on_pad & ~tipped,
            "on_terrain": ~out & ~on_pad, "out_of_frame": out}


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    import jax
    import numpy as np

    from envs.lander.mars import LANDING_ZONE
    from jaxrl.evaluate import endings

    s, params, _ = load(args.run_dir, args.seed_index)
    n = args.episodes
    result, last_obs, last_x, final = play(s, params, n, jax.random.key(args.key))
    last_obs, final = np.asarray(last_obs), np.asarray(final)
    ends = {k: np.asarray(v) for k, v in endings(s.env.id, result).items()}
    crashed, asleep = ends["crashed"], ends["asleep_off_flag"]
    places = crash_places(last_obs[crashed], np.asarray(last_x)[crashed], s.env_params, args.tip)
    # Where it came to rest: the observation after the final step.
    miss = np.sqrt(final[asleep, 0] ** 2 + final[asleep, 1] ** 2) / LANDING_ZONE
    out = {"run_dir": args.run_dir, "seed_index": args.seed_index, "episodes": n,
           "endings": {k: int(v.sum()) for k, v in ends.items()},
           "crashes": {k: int(v.sum()) for k, v in places.items()},
           "crash_tilt_median": float(np.median(np.abs(last_obs[crashed, 4])))
           if crashed.any() else None,
           "asleep_distance_in_zones": sorted(round(float(m), 3) for m in miss)}
    print(f"{s.algo.name} {s.env.id}, seed {args.seed_index}, {n} greedy episodes: "
          + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in out["endings"].items()))
    if crashed.any():
        print("  crashes: " + ", ".join(f"{k.replace('_', ' ')} {v}"
                                        for k, v in out["crashes"].items())
              + f"; median tilt at the last step {out['crash_tilt_median']:.2f} rad")
    if asleep.any():
        print(f"  asleep off the flag, distance to it in landing zones (1 = the zone's edge): "
              f"{out['asleep_distance_in_zones']}")
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
