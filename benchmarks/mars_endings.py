"""Where a trained Mars-lander agent's greedy episodes fail: the lander's last state in each
episode that crashed or fell asleep off the flag.

A crash (the -200: hull contact or out of frame) is put in one of four places, by the last
observation before it:

- tipped over on the pad: within the flat pad around the flag, tilted past `--tip` radians;
- hard landing on the pad: within the pad, upright;
- on the rough terrain: outside the pad, inside the frame;
- out of frame: left or right of the world, or above 1.3 x the viewport (the env's own
  `out_of_bounds` on that step).

An episode that fell asleep off the flag (at rest outside the 0.5 m landing zone, no bonus) is
described by its distance to the flag, in units of the landing zone (1.0 = its edge): values
just above 1 are landings that missed by centimetres, large ones rests far from the flag.

For each ending it also gives the median state at touchdown, the first step with a leg on the
ground: how far from the flag (in landing zones), how fast sideways and down (m/s) and how
tilted (radians). A policy that lands by sliding in shows a fast sideways touchdown.

    python benchmarks/mars_endings.py RUN_DIR [--seed-index 0 | --all-seeds] [--episodes 200]

`--all-seeds` plays every seed of the run at once (one program, the seeds vmapped) and adds
the totals over the seeds.

RUN_DIR is a run folder with a checkpoint (`python -m jaxrl.train ... --out RUN_DIR`, or one
of `benchmarks/landers.py --out`'s folders).
"""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from common import run_script, write_json  # noqa: E402
from mars_rest import load_seeds, run_parser  # noqa: E402

CRASH_PLACES = ("tipped_on_pad", "hard_landing_on_pad", "on_terrain", "out_of_frame")


def parse(argv):
    p = run_parser(__doc__, episodes=200, key=11)
    p.add_argument("--tip", type=float, default=0.8,
                   help="tilt (radians) past which a crash on the pad counts as tipped over")
    p.add_argument("--all-seeds", action="store_true",
                   help="every seed of the run (--seed-index is then ignored), and the totals")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.tip <= 0:
        p.error("--episodes and --tip must be positive")
    return args


def player(s, n: int):
    """A jitted (params of k seeds, key) -> each seed's n greedy episodes to their ends, every
    output with a leading axis of seeds: (EpisodeResult, the observation before each episode's
    final step, the observation after it, whether that step left the frame: the env's own
    `out_of_bounds`, the observation at the first step with a leg contact: the reset
    observation, legs up, where there was none). The seeds play in one program, the same
    episodes (the same key) each."""
    import jax
    import jax.numpy as jnp

    from jaxrl.evaluate import EpisodeResult

    env, ep = s.env, s.env_params
    steps = int(ep.max_steps_in_episode)

    def run(params, key):
        k_reset, k_run = jax.random.split(key)
        obs, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, n), ep)

        def body(c, k):
            obs, st, alive, ret, length, last_r, last_obs, final, out, touch = c
            k_act, k_env = jax.random.split(k)
            a = jax.vmap(s.algo.act, in_axes=(None, 0, 0, None))(
                params, obs, jax.random.split(k_act, n), True)
            o2, st2, r, term, info = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, n), st, a, ep)
            ret = ret + jnp.where(alive, r, 0.0)
            length = length + alive.astype(jnp.int32)
            last_obs = jnp.where(alive[:, None], obs, last_obs)
            final = jnp.where(alive[:, None], o2, final)
            out = jnp.where(alive, info["out_of_bounds"], out)
            last_r = jnp.where(alive, r, last_r)
            first = alive & ~legs_down(touch) & legs_down(o2)
            touch = jnp.where(first[:, None], o2, touch)
            stop = alive & term

            def keep(new, old):
                return jnp.where(stop.reshape((-1,) + (1,) * (new.ndim - 1)), old, new)

            return (keep(o2, obs), jax.tree.map(keep, st2, st), alive & ~term, ret, length,
                    last_r, last_obs, final, out, touch), None

        init = (obs, st, jnp.ones(n, bool), jnp.zeros(n), jnp.zeros(n, jnp.int32),
                jnp.zeros(n), obs, obs, jnp.zeros(n, bool), obs)
        c, _ = jax.lax.scan(body, init, jax.random.split(k_run, steps))
        _, _, alive, ret, length, last_r, last_obs, final, out, touch = c
        # An episode still going after the limit is the one not terminated.
        return EpisodeResult(ret, length, ~alive, last_r), last_obs, final, out, touch

    return jax.jit(jax.vmap(run, in_axes=(0, None)))


def legs_down(obs):
    """Whether either leg-contact flag of observations [n, 8+] is set."""
    return (obs[:, 6] > 0) | (obs[:, 7] > 0)


def crash_places(last_obs, out_of_frame, params, tip: float):
    """{place: bool [n]} for each crash, by its last pre-crash observation and whether the
    crashing step left the frame (see the module docstring)."""
    import numpy as np

    half_w = params.width / 2
    chunk = params.width / (params.chunks - 1)
    pad_half = 0.5 * params.pad_chunks * chunk / half_w  # observation units
    x, angle = np.asarray(last_obs[:, 0]), np.asarray(last_obs[:, 4])
    out = np.asarray(out_of_frame, bool)
    on_pad = ~out & (np.abs(x) <= pad_half)
    tipped = np.abs(angle) > tip
    return {"tipped_on_pad": on_pad & tipped, "hard_landing_on_pad": on_pad & ~tipped,
            "on_terrain": ~out & ~on_pad, "out_of_frame": out}


def touchdown(touch_obs, params) -> dict:
    """Median state over touchdown observations [k, 8+]: distance to the flag along x in landing
    zones, sideways and vertical speed in m/s (the observation's units undone), tilt and spin
    in radians (per second), or None for no touchdowns."""
    import numpy as np

    from envs.lander.mars import LANDING_ZONE

    o = np.asarray(touch_obs)
    if not len(o):
        return None
    half_w, half_h, fps = params.width / 2, params.height / 2, params.fps
    cols = {"x_in_zones": np.abs(o[:, 0]) / LANDING_ZONE,
            "side_speed": np.abs(o[:, 2]) * fps / half_w,
            "down_speed": -o[:, 3] * fps / half_h,
            "tilt": np.abs(o[:, 4]),
            "spin": np.abs(o[:, 5]) * fps / 20.0}  # get_obs: 20 w / fps
    return {k: round(float(np.median(v)), 3) for k, v in cols.items()} | {"episodes": len(o)}


def describe(s, result, last_obs, final, out, touch, tip: float) -> dict:
    """One seed's endings, crash places, rests off the flag and touchdowns (see `main`)."""
    import numpy as np

    from envs.lander.mars import LANDING_ZONE
    from jaxrl.evaluate import endings

    last_obs, final, out = np.asarray(last_obs), np.asarray(final), np.asarray(out)
    touch = np.asarray(touch)
    touched = legs_down(touch)
    ends = {k: np.asarray(v) for k, v in endings(s.env.id, result, s.env_params).items()}
    crashed, asleep = ends["crashed"], ends["asleep_off_flag"]
    places = crash_places(last_obs[crashed], out[crashed], s.env_params, tip)
    # Where it came to rest: the observation after the final step.
    miss = np.sqrt(final[asleep, 0] ** 2 + final[asleep, 1] ** 2) / LANDING_ZONE
    return {"endings": {k: int(v.sum()) for k, v in ends.items()},
            "crashes": {k: int(v.sum()) for k, v in places.items()},
            "crash_tilt_median": float(np.median(np.abs(last_obs[crashed, 4])))
            if crashed.any() else None,
            "asleep_distance_in_zones": sorted(round(float(m), 3) for m in miss),
            "touchdown": {k: touchdown(touch[v & touched], s.env_params)
                          for k, v in ends.items()}}


def report(name: str, n: int, out: dict):
    """Print one seed's (or the totals') endings."""
    print(f"{name}, {n} greedy episodes: "
          + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in out["endings"].items()))
    if out["endings"].get("crashed"):
        print("  crashes: " + ", ".join(f"{k.replace('_', ' ')} {v}"
                                        for k, v in out["crashes"].items())
              + (f"; median tilt at the last step {out['crash_tilt_median']:.2f} rad"
                 if out.get("crash_tilt_median") is not None else ""))
    if out["asleep_distance_in_zones"]:
        print(f"  asleep off the flag, distance to it in landing zones (1 = the zone's edge): "
              f"{out['asleep_distance_in_zones']}")
    for k, t in out.get("touchdown", {}).items():
        if t:
            print(f"  touchdown of the {t['episodes']} {k.replace('_', ' ')}: "
                  f"{t['x_in_zones']:.2f} zones from the flag, sideways {t['side_speed']:.2f} "
                  f"m/s, down {t['down_speed']:.2f} m/s, tilt {t['tilt']:.2f} rad, spin "
                  f"{t['spin']:.2f} rad/s (medians)")


def totals(per_seed: list) -> dict:
    """The endings and crash places summed over seeds, and every seed's rests off the flag."""
    return {"endings": {k: sum(o["endings"][k] for o in per_seed) for k in per_seed[0]["endings"]},
            "crashes": {k: sum(o["crashes"][k] for o in per_seed) for k in CRASH_PLACES},
            "asleep_distance_in_zones": sorted(d for o in per_seed
                                               for d in o["asleep_distance_in_zones"])}


def run_label(i: int, num: int, per_member: int) -> tuple[str, dict]:
    """How run i of `num` is named, and its member and seed where the run folder holds a sweep
    or a population (`num` > `per_member` seeds a member; member-major, as jaxrl.loop orders
    them)."""
    if num <= per_member:
        return f"seed {i}", {}
    m, s = divmod(i, per_member)
    return f"member {m} seed {s}", {"member": m, "seed": s}


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    import jax

    s, params, _, per_member = load_seeds(args.run_dir, "mars_endings.py",
                                          0 if args.all_seeds else args.seed_index)
    num = jax.tree.leaves(params)[0].shape[0]
    seeds = range(num) if args.all_seeds else [args.seed_index]
    n = args.episodes
    if not args.all_seeds:
        params = jax.tree.map(lambda x: x[args.seed_index:args.seed_index + 1], params)
    played = player(s, n)(params, jax.random.key(args.key))
    per_seed = []
    for j, i in enumerate(seeds):
        o = {"run_dir": args.run_dir, "seed_index": i, "episodes": n}
        name, where = run_label(i, num, per_member)
        o |= where
        o |= describe(s, *jax.tree.map(lambda x, j=j: x[j], played), args.tip)
        report(f"{s.algo.name} {s.env.id}, {name}", n, o)
        per_seed.append(o)
    if args.all_seeds:
        out = {"run_dir": args.run_dir, "episodes": n, "seeds": per_seed,
               "total": totals(per_seed)}
        report(f"all {num} runs" if num > per_member else f"all {num} seeds", n * num,
               out["total"])
    else:
        out = per_seed[0]
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    run_script(main)
