"""`python -m jaxrl.evaluate RUN_DIR`: evaluate a run folder's newest checkpoint (or, with
--best, each seed's best policy) and draw a GIF of an episode.

The episodes themselves are `jaxrl.episodes`' building blocks, whose names this module also
exports (`from jaxrl.evaluate import run_episodes` keeps working).
"""

from __future__ import annotations

import jax

import envs
from jaxrl.episodes import (  # noqa: F401  (the building blocks, under their old home)
    EpisodeResult,
    ending_rates,
    endings,
    episode_recorder,
    evaluate_params,
    evaluate_seeds,
    format_endings,
    run_batch_env_episodes,
    run_episodes,
    save_episode_gif,
    success,
    success_rule,
)


def main(argv=None) -> int:
    import dataclasses
    import json
    import os
    import sys

    import numpy as np

    from envs.render import can_render
    from jaxrl import checkpoint
    from jaxrl.config import ConfigError
    from jaxrl.best import FILE as BEST_FILE
    from jaxrl.best import or_final
    from jaxrl.flags import OneLineParser, parse_args
    from jaxrl.run import check_writable, evaluate_policy, restore_states, setup

    p = OneLineParser(  # a bad flag is one "jaxrl.evaluate: error:" line and exit 2, as jaxrl.train's
        prog="python -m jaxrl.evaluate", allow_abbrev=False,
        description="Greedy episodes from a run folder's newest checkpoint: return and success "
                    "rate per seed (eval.json), and a GIF of one episode for envs that render. "
                    "--sampled plays the agent's training-time actions instead; --best, each "
                    "seed's best policy of a run trained with --keep-best.")
    p.add_argument("run_dir", help="a folder written by `python -m jaxrl.train`")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="compile from scratch, without the per-user cache of compiled programs")
    p.add_argument("--episodes", type=int, default=32, help="greedy episodes per seed")
    p.add_argument("--seed-index", type=int, default=0, help="which seed the GIF shows")
    p.add_argument("--gif", default=None,
                   help="GIF path (default RUN_DIR/episode.gif; episode_best.gif with --best)")
    p.add_argument("--no-gif", action="store_true", help="skip the GIF")
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--max-frames", type=int, default=600, help="frames kept of each episode")
    p.add_argument("--gif-episodes", type=int, default=1,
                   help="greedy episodes in the GIF, one after another")
    p.add_argument("--sampled", action="store_true",
                   help="act as in training instead of greedily: a policy's sampled actions "
                        "(REINFORCE, A2C, A3C, PPO), DQN's final epsilon, DDPG's noise; writes "
                        "eval_sampled.json (the GIF stays greedy)")
    p.add_argument("--best", action="store_true",
                   help="evaluate each seed's best policy (best_policy.msgpack, written by a "
                        "run trained with --keep-best) instead of the newest checkpoint; "
                        "writes eval_best.json (eval_best_sampled.json with --sampled)")
    try:
        args = p.parse_args(argv)
        config = os.path.join(args.run_dir, "config.json")
        if not os.path.isfile(config):
            raise ConfigError(f"{args.run_dir}: no config.json, so not a run folder")
        for flag in ("episodes", "gif_episodes", "max_frames", "fps"):
            if getattr(args, flag) <= 0:
                raise ConfigError(f"--{flag.replace('_', '-')} must be positive, got "
                                  f"{getattr(args, flag)}")
        if args.gif and not args.no_gif:
            if os.path.isdir(args.gif):
                raise ConfigError(f"--gif {args.gif} is a folder; give the GIF's file path "
                                  f"(such as {os.path.join(args.gif, 'episode.gif')})")
            check_writable(args.gif)
        saved = checkpoint.list_checkpoints(os.path.join(args.run_dir, "checkpoints"))
        if not saved:
            raise ConfigError(f"{args.run_dir}: no checkpoint in checkpoints/ to evaluate")
        best_file = os.path.join(args.run_dir, BEST_FILE)
        if args.best and not os.path.isfile(best_file):
            raise ConfigError(f"{args.run_dir}: no {BEST_FILE} (train with --keep-best)")
        run, algo_cfg, _ = parse_args(["--config", config])
        s = setup(run, algo_cfg)
        if args.sampled and isinstance(s.env, envs.BatchEnv):
            raise ConfigError(f"--sampled is for JAX envs; {run.env} is evaluated at its "
                              "eval_epsilon")
        num_runs = s.num_runs
        if not 0 <= args.seed_index < num_runs:
            raise ConfigError(f"--seed-index must be in [0, {num_runs}), got {args.seed_index}")
    except ConfigError as e:
        print(f"jaxrl.evaluate: error: {e}", file=sys.stderr)
        return 2
    if not args.no_compile_cache:
        from jaxrl.run import enable_compile_cache

        enable_compile_cache()
    states = s.trainer.init(jax.random.key(run.seed), s.hp, seeds_per_member=run.num_seeds)
    if args.best:
        params, extra = checkpoint.load_tree(
            best_file, jax.tree.map(np.asarray, jax.vmap(s.algo.policy_params)(states)))
        if min(extra["chunks"]) < 0:  # no scored chunk: that seed's final policy, as in training
            final = jax.vmap(s.algo.policy_params)(restore_states(saved[-1], states, s.env))
            params = or_final(params, extra["chunks"], jax.tree.map(np.asarray, final))
        source = f"{BEST_FILE} (training chunk per seed {extra['chunks']})"
    else:
        params = jax.vmap(s.algo.policy_params)(restore_states(saved[-1], states, s.env))
        source = os.path.basename(saved[-1])
    print(f"evaluating {source}: {args.episodes} {'sampled' if args.sampled else 'greedy'} "
          f"episodes per seed, {s.num_runs} seed(s) (compiling the episodes first) ...",
          flush=True)
    result = evaluate_policy(dataclasses.replace(run, eval_episodes=args.episodes), s.algo,
                             s.env, s.env_params, params, jax.random.key(run.seed + 7),
                             greedy=not args.sampled)
    returns = np.asarray(result.returns)
    ok = success(s.env, result, s.env_params)
    mode = "sampled" if args.sampled else "greedy"
    report = {"checkpoint": BEST_FILE if args.best else os.path.basename(saved[-1]),
              **({"best_chunk_per_seed": extra["chunks"]} if args.best else {}),
              "episodes_per_seed": args.episodes,
              "actions": mode,
              "return_mean": float(returns.mean()),
              "return_per_seed": [round(float(x), 3) for x in returns.mean(1)],
              "success_rate_per_seed": None if ok is None
              else [round(float(x), 4) for x in np.asarray(ok).mean(1)],
              "endings_per_seed": ending_rates(s.env, result, s.env_params)}
    print(f"{run.algo} on {run.env}, {source}: {mode} return "
          f"{returns.mean():.2f} (per seed {report['return_per_seed']})"
          + ("" if ok is None else f", success rate {float(np.asarray(ok).mean()):.3f}"))
    if report["endings_per_seed"]:
        print("endings: " + format_endings(report["endings_per_seed"]))
    if not args.no_gif and can_render(s.env, s.env_params):
        path, ret, length, gif_endings = save_episode_gif(
            s.env, s.env_params, s.algo, None, args.seed_index,
            args.gif or os.path.join(args.run_dir, "episode_best.gif" if args.best
                                     else "episode.gif"), jax.random.key(run.seed + 11),
            args.max_frames, args.fps, args.gif_episodes, params=params)
        report["gif"] = path
        report["gif_endings"] = gif_endings
        what = "" if args.gif_episodes == 1 else f"{args.gif_episodes} episodes, mean "
        how = "" if gif_endings is None else \
            "; " + ", ".join(e.replace("_", " ") for e in gif_endings)
        print(f"wrote {path}: seed {args.seed_index}, {what}{length:g} steps, return {ret:.2f}"
              + how)
    name = ("eval_best" if args.best else "eval") + ("_sampled" if args.sampled else "") + ".json"
    tmp = os.path.join(args.run_dir, name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(report, f, indent=2)
    os.replace(tmp, os.path.join(args.run_dir, name))
    print(f"wrote {os.path.join(args.run_dir, name)}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
