"""Does a trained run's training-time success come from its policy or from its learning?

From a run folder's newest checkpoint, play `--updates` of the agent's own training updates
twice, from the same fresh envs and the same state (keys included): once as trained ("learning":
every update moves the params at the run's learning rates, as in training), once with every
learning rate set to 0 ("frozen": the policy params stay the checkpoint's, the policy that
`jaxrl.evaluate --sampled` plays, with the same training-time actions). Per seed it prints the
episodes that finished, their success rate under the env's rule (`Env.success_rule`) and their
mean return, and how far the policy params moved (largest absolute change: 0 when frozen, which
the script checks). A third play ("after") is frozen too, from the same fresh envs and keys
but with the params the learning play ended with: it tells learning progress (the params got
better over the updates: "after" plays at least as well as "learning") from adaptation within
an episode (the landings need the updates themselves: "after" falls back towards "frozen").

Training metrics (metrics.csv, the learning curve, `--keep-best`'s choice, `landers.py`'s solve
line) are measured while the agent learns. Where the two plays differ by much more than their
noise, the policy adapts within an episode through its own updates, and the training curve
overstates the policy a test episode meets: A3C on the Mars lander (CPU, 2 seeds)
lands 59% of its training episodes learning and 18% frozen, and 14% in a sampled
evaluation.

    python benchmarks/learning_on_off.py RUN_DIR [--updates 300] [--key 7] [--json F]
    python benchmarks/learning_on_off.py --quick     # a CPU smoke run: A3C on CartPole first
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import load_run, run_script, write_json  # noqa: E402

# The hyper-parameters that are learning rates, in every agent's config.
RATES = ("lr", "actor_lr", "critic_lr")
COUNTS = ("episodes", "successes", "return_sum")


def frozen(hp: dict) -> dict:
    """`hp` with every learning rate set to 0."""
    import jax.numpy as jnp

    return {k: jnp.zeros_like(v) if k in RATES else v for k, v in hp.items()}


def make_play(algo, updates: int):
    """A jitted function: `updates` training updates of every seed from `states` -> (summed
    episode counts per seed, the largest absolute change of each seed's policy params, the
    states after). One compile serves every play (the rates are leaves of the state)."""
    import jax
    import jax.numpy as jnp

    def one(state):
        before = algo.policy_params(state)
        state, stacked = jax.lax.scan(lambda st, _: algo.update(st), state, None, updates)
        moved = jax.tree.map(lambda a, b: jnp.max(jnp.abs(a - b)), algo.policy_params(state),
                             before)
        counts = {k: jnp.sum(stacked[k]) for k in COUNTS}
        return counts, jnp.max(jnp.stack(jax.tree.leaves(moved))), state

    return jax.jit(jax.vmap(one))


def restart(end, start):
    """`end` (a play's last states: its params, optimiser, counters) on the envs and with the
    PRNG keys of `start`, so that another play from it meets the same episodes."""
    import jax

    def pick(e, s):
        is_key = hasattr(e, "dtype") and jax.dtypes.issubdtype(e.dtype, jax.dtypes.prng_key)
        return s if is_key else e

    return jax.tree.map(pick, end, start).replace(env=start.env)


def summarise(counts, moved) -> dict:
    import numpy as np

    counts = {k: np.asarray(v, np.float64) for k, v in counts.items()}
    moved = np.asarray(moved)
    episodes = counts["episodes"]
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(episodes > 0, counts["successes"] / episodes, np.nan)
        ret = np.where(episodes > 0, counts["return_sum"] / episodes, np.nan)
    as_list = lambda a, d: [None if np.isnan(x) else round(float(x), d) for x in a]  # noqa: E731
    return {"episodes_per_seed": [int(e) for e in episodes],
            "success_rate_per_seed": as_list(rate, 4), "return_per_seed": as_list(ret, 2),
            "policy_change_per_seed": [float(m) for m in moved]}


def compare(run_dir: str, updates: int, key: int, prog: str = "learning_on_off.py") -> dict:
    import jax

    # Fresh envs (and, for the structure, a fresh init) from a key of their own.
    loaded = load_run(run_dir, prog, init_key=key)
    run, s = loaded.run, loaded.setup
    if not s.algo.vmap_seeds:
        raise SystemExit(f"{prog}: error: {run.env} steps a host emulator pool; this script "
                         "replays JAX envs only")
    states = loaded.states.replace(env=loaded.fresh.env)
    play = make_play(s.algo, updates)
    begun = time.time()

    def timed(name, start):
        # Each play is one call of minutes on a lander; say where the script is (stderr).
        print(f"{prog}: {name} play, {updates} updates per seed ...", end="", file=sys.stderr,
              flush=True)
        out = jax.block_until_ready(play(start))
        print(f" done ({time.time() - begun:.0f} s)", file=sys.stderr, flush=True)
        return out

    counts, moved, end = timed("learning", states)
    learning = summarise(counts, moved)
    counts, moved, _ = timed("frozen", states.replace(hp=frozen(states.hp)))
    still = summarise(counts, moved)
    again = restart(end, states)
    counts, moved, _ = timed("after", again.replace(hp=frozen(again.hp)))
    after = summarise(counts, moved)
    for part in (still, after):
        if any(m != 0.0 for m in part["policy_change_per_seed"]):
            raise SystemExit(f"{prog}: error: the policy params moved with every learning rate "
                             f"at 0 ({part['policy_change_per_seed']}); {run.algo} has a rate "
                             f"this script does not know (it zeroes {', '.join(RATES)})")
    return {"run_dir": run_dir, "algo": run.algo, "env": run.env, "checkpoint": loaded.checkpoint,
            "updates": updates, "env_steps_per_seed": updates * s.algo.steps_per_update,
            "key": key, "learning": learning, "frozen": still, "after": after}


def quick_run(out_dir: str) -> str:
    """A short A3C run on CartPole with a checkpoint, for --quick."""
    from jaxrl.flags import parse_args
    from jaxrl.run import train

    run, cfg, _ = parse_args(["--algo", "a3c", "--env", "CartPole-v1", "--num-seeds", "2",
                              "--total-steps", "8192", "--num-actors", "4", "--envs-per-actor",
                              "2", "--eval-episodes", "2", "--out", out_dir])
    train(run, cfg, quiet=True, out_dir=out_dir)
    return out_dir


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", nargs="?", help="a folder written by `python -m jaxrl.train`")
    p.add_argument("--updates", type=int, default=300, help="training updates in each play")
    p.add_argument("--key", type=int, default=7, help="PRNG seed of the fresh envs")
    p.add_argument("--json", default=None, help="also write the results here")
    p.add_argument("--quick", action="store_true",
                   help="train a short A3C CartPole run into a temporary folder, then compare")
    args = p.parse_args(argv)
    if args.updates < 1:
        p.error("--updates must be positive")
    if args.quick:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="learning_on_off_") as tmp:
            result = compare(quick_run(tmp), min(args.updates, 64), args.key)
    elif not args.run_dir:
        p.error("a run folder is needed (or --quick)")
    else:
        result = compare(args.run_dir, args.updates, args.key)
    print(f"{result['algo']} on {result['env']}, {os.path.basename(result['checkpoint'])}: "
          f"{result['updates']} updates ({result['env_steps_per_seed']:,} env steps per seed) from "
          f"fresh envs: learning (L), frozen (F), frozen at the learning play's end (A)")
    head = f"{'episodes':>10}{'success':>9}{'return':>9}"
    print(f"{'seed':>4}{'':>3}{head}{'':>5}{head}{'':>5}{head}   policy moved")
    for i in range(len(result["learning"]["episodes_per_seed"])):
        cells = []
        for part in ("learning", "frozen", "after"):
            r = result[part]
            rate, ret = r["success_rate_per_seed"][i], r["return_per_seed"][i]
            cells.append(f"{r['episodes_per_seed'][i]:>10}{'-' if rate is None else rate:>9}"
                         f"{'-' if ret is None else ret:>9}")
        print(f"{i:>4}{'L':>3}{cells[0]}{'F':>5}{cells[1]}{'A':>5}{cells[2]}   "
              f"{result['learning']['policy_change_per_seed'][i]:.3g}")
    write_json(args.json, result)
    return result


if __name__ == "__main__":
    run_script(main)
