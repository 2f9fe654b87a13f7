"""Greedy evaluation episodes and their success rate (the rules: `jaxrl.success`), and
`python -m jaxrl.evaluate RUN_DIR`."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Env, EnvParams
from envs.wrappers import ClipAction
from jaxrl.success import endings_fn, success_fn


@struct.dataclass
class EpisodeResult:
    returns: jax.Array  # [num_episodes]
    lengths: jax.Array  # [num_episodes]
    terminated: jax.Array  # [num_episodes] the episode ended by termination, not the limit
    last_reward: jax.Array  # [num_episodes] the reward of the episode's final step


def success(env_id: str, result: EpisodeResult, env_params):
    """Per-episode success flags under the env's definition (None if the env has none)."""
    fn = success_fn(env_id, env_params)
    return None if fn is None else fn(result.returns, result.lengths, result.terminated,
                                        result.last_reward)


def endings(env_id: str, result: EpisodeResult, env_params):
    """Per-episode ending flags `{name: bool array}` under the env's rules (None if it has
    none): each episode is in exactly one (`jaxrl.success.endings_fn`)."""
    rules = endings_fn(env_id, env_params)
    if rules is None:
        return None
    args = (result.returns, result.lengths, result.terminated, result.last_reward)
    return {name: rule(*args) for name, rule in rules.items()}


def ending_rates(env_id: str, result: EpisodeResult, env_params):
    """`{name: [rate per seed]}` of a [seeds, episodes] result (None for envs without endings)."""
    flags = endings(env_id, result, env_params)
    if flags is None:
        return None
    return {name: [round(float(x), 4) for x in np.asarray(f).mean(axis=-1)]
            for name, f in flags.items()}


def format_endings(rates) -> str:
    """`ending_rates` as one line, means over seeds: "landed 59%, crashed 22%, ..."."""
    return ", ".join(f"{name.replace('_', ' ')} {np.mean(r):.0%}" for name, r in rates.items())


def run_episodes(env: Env, env_params: EnvParams, act, policy_params, key, num_episodes: int,
                 greedy: bool = True, max_steps: int | None = None) -> EpisodeResult:
    """Play `num_episodes` episodes in parallel with `act(params, obs, key, greedy)`.

    Each env plays exactly one episode (steps after its end are ignored); the loop stops when
    every episode has ended, after `max_steps` at most (default: the env's episode limit, which
    must then be a concrete number). Step t uses the t-th of `max_steps` keys split up front, so
    the result does not depend on where the loop stops.
    """
    if max_steps is None:
        max_steps = int(env_params.max_steps_in_episode)
    return _run_episodes(env, env_params, act, policy_params, key, num_episodes, greedy, max_steps)


@functools.partial(jax.jit, static_argnums=(0, 2, 5, 6, 7))
def _run_episodes(env, env_params, act, policy_params, key, num_episodes, greedy, max_steps):
    env = ClipAction(env)
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(k_reset, num_episodes), env_params
    )

    keys = jax.random.split(k_run, max_steps)

    def body(carry):
        t, obs, state, alive, ret, length, term_flag, last = carry
        k_act, k_env = jax.random.split(keys[t])
        action = jax.vmap(act, in_axes=(None, 0, 0, None))(
            policy_params, obs, jax.random.split(k_act, num_episodes), greedy
        )
        # Without the auto-reset: each env plays one episode and is ignored after its end.
        obs, state, reward, term, trunc, _ = jax.vmap(env.step_no_reset, in_axes=(0, 0, 0, None))(
            jax.random.split(k_env, num_episodes), state, action, env_params
        )
        ret = ret + jnp.where(alive, reward, 0.0)
        length = length + alive.astype(jnp.int32)
        term_flag = term_flag | (alive & term)
        last = jnp.where(alive, reward, last)
        alive = alive & ~(term | trunc)
        return (t + 1, obs, state, alive, ret, length, term_flag, last)

    init = (
        0,
        obs,
        state,
        jnp.ones(num_episodes, bool),
        jnp.zeros(num_episodes),
        jnp.zeros(num_episodes, jnp.int32),
        jnp.zeros(num_episodes, bool),
        jnp.zeros(num_episodes),
    )
    _, _, _, _, ret, length, term, last = jax.lax.while_loop(
        lambda c: (c[0] < max_steps) & jnp.any(c[3]), body, init)
    return EpisodeResult(ret, length, term, last)


def run_batch_env_episodes(vec_env, act, policy_params, key, max_steps: int,
                           epsilon: float = 0.0) -> EpisodeResult:
    """One episode in each of a batch-level env's `num_envs` games (Atari): act greedily, or
    epsilon-greedily (the Atari protocol evaluates at epsilon 0.05, so that a policy that never
    presses FIRE after a lost life cannot stall a game for 27k steps). Stops when every game
    is over or after `max_steps`; an unfinished game scores what it has (terminated False)."""
    n = vec_env.num_envs

    def run(policy_params, key):
        k_reset, key = jax.random.split(key)
        obs, state = vec_env.reset(k_reset)

        def body(carry):
            obs, state, finished, ret, length, t, key = carry
            key, k_act, k_eps, k_rand, k_env = jax.random.split(key, 5)
            action = jax.vmap(act, in_axes=(None, 0, 0, None))(
                policy_params, obs, jax.random.split(k_act, n), True)
            action = jnp.where(jax.random.uniform(k_eps, (n,)) < epsilon,
                               vec_env.sample_actions(k_rand), action)
            obs, state, _, _, _, info = vec_env.step(k_env, state, action)
            new = info["episode_done"] & ~finished
            ret = jnp.where(finished, ret, info["episode_return"])
            length = jnp.where(finished, length, info["episode_length"])
            return obs, state, finished | new, ret, length, t + 1, key

        def cond(carry):
            return ~jnp.all(carry[2]) & (carry[5] < max_steps)

        zeros = jnp.zeros(n)
        carry = (obs, state, jnp.zeros(n, bool), zeros, zeros.astype(jnp.int32), 0, key)
        _, _, finished, ret, length, _, _ = jax.lax.while_loop(cond, body, carry)
        return EpisodeResult(ret, length, finished, zeros)

    return jax.jit(run)(policy_params, key)


def evaluate_seeds(algo, env, env_params, states, key, num_episodes: int = 32, greedy=True):
    """Greedy episodes for every seed of a vmapped training state: EpisodeResult [S, episodes]."""
    return evaluate_params(algo, env, env_params, jax.vmap(algo.policy_params)(states), key,
                           num_episodes, greedy)


def evaluate_params(algo, env, env_params, params, key, num_episodes: int = 32, greedy=True):
    """Greedy episodes for every seed of batched policy params [S, ...] (`algo.policy_params`
    vmapped over seeds): EpisodeResult [S, episodes]."""
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    keys = jax.random.split(key, num_seeds)
    max_steps = int(env_params.max_steps_in_episode)
    return jax.vmap(
        lambda p, k: _run_episodes(
            env, env_params, algo.act, p, k, num_episodes, greedy, max_steps
        )
    )(params, keys)


# --------------------------------------------------------------------------------------------
# python -m jaxrl.evaluate RUN_DIR
# --------------------------------------------------------------------------------------------
def episode_recorder(env, env_params, act, policy_params, renderer, max_frames: int = 1000):
    """`record(key)`: one greedy episode of one seed, drawn frame by frame, as (frames,
    return, length, terminated, final reward). Reset, step and policy are compiled once, for
    every episode it records; the step is the evaluation's (`ClipAction`, `step_no_reset`)."""
    import numpy as np

    env = ClipAction(env)
    reset = jax.jit(lambda k: env.reset(k, env_params))
    step = jax.jit(lambda k, s, a: env.step_no_reset(k, s, a, env_params))
    policy = jax.jit(lambda o, k: act(policy_params, o, k, True))

    def record(key):
        k_reset, key = jax.random.split(key)
        obs, state = reset(k_reset)
        frames, total, t, terminated, truncated = [], 0.0, 0, False, False
        while not (terminated or truncated):
            key, k_act, k_env = jax.random.split(key, 3)
            action = policy(obs, k_act)
            if len(frames) < max_frames:
                frames.append(renderer(state, action))
            obs, state, reward, terminated, truncated, _ = step(k_env, state, action)
            total, t = total + float(reward), t + 1
            terminated, truncated = bool(terminated), bool(truncated)
        if len(frames) < max_frames:
            frames.append(renderer(state, None))
        return np.stack(frames), total, t, terminated, float(reward)

    return record


def save_episode_gif(env_id: str, env, env_params, algo, states, index: int, path: str, key,
                     max_frames: int = 600, fps: int = 30, episodes: int = 1, params=None):
    """Render greedy episodes of run `index` of the batched agent `states` (or of the batched
    policy params `params`, [S, ...], where given) to a GIF at `path`:
    `episodes` of them one after another (keys split from `key`, none picked), up to
    `max_frames` frames each. Returns (path, return, length, endings): the mean return and
    length over the episodes, and how each one ended (`jaxrl.success.endings_fn`: "landed",
    "crashed", ...; None for envs without endings), so a reader knows what the GIF shows."""
    import numpy as np

    from envs.render import Renderer, save_gif

    if params is None:
        params = jax.vmap(algo.policy_params)(states)
    params = jax.tree.map(lambda x: x[index], params)
    renderer = Renderer(env_id, env_params)
    keys = [key] if episodes == 1 else list(jax.random.split(key, episodes))
    try:
        record = episode_recorder(env, env_params, algo.act, params, renderer, max_frames)
        runs = [record(k) for k in keys]
    finally:
        renderer.close()
    frames = np.concatenate([r[0] for r in runs])
    ret = float(np.mean([r[1] for r in runs]))
    length = float(np.mean([r[2] for r in runs]))
    played = EpisodeResult(*(np.asarray([r[i] for r in runs], dtype)
                             for i, dtype in ((1, np.float32), (2, np.int32), (3, bool),
                                              (4, np.float32))))
    flags = endings(env_id, played, env_params)  # the evaluation's rules, one per episode
    how = None if flags is None else [next(name for name, f in flags.items() if f[i])
                                      for i in range(len(runs))]
    return save_gif(frames, path, fps), ret, length, how


def main(argv=None) -> int:
    import argparse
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
    from jaxrl.train import evaluate_policy, parse_args, restore_states, setup

    p = argparse.ArgumentParser(
        prog="python -m jaxrl.evaluate",
        description="Greedy episodes from a run folder's newest checkpoint: return and success "
                    "rate per seed (eval.json), and a GIF of one episode for envs that render. "
                    "--sampled plays the agent's training-time actions instead; --best, each "
                    "seed's best policy of a run trained with --keep-best.")
    p.add_argument("run_dir", help="a folder written by `python -m jaxrl.train`")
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
    args = p.parse_args(argv)
    try:
        config = os.path.join(args.run_dir, "config.json")
        if not os.path.isfile(config):
            raise ConfigError(f"{args.run_dir}: no config.json, so not a run folder")
        for flag in ("episodes", "gif_episodes", "max_frames", "fps"):
            if getattr(args, flag) <= 0:
                raise ConfigError(f"--{flag.replace('_', '-')} must be positive, got "
                                  f"{getattr(args, flag)}")
        saved = checkpoint.list_checkpoints(os.path.join(args.run_dir, "checkpoints"))
        if not saved:
            raise ConfigError(f"{args.run_dir}: no checkpoint in checkpoints/ to evaluate")
        best_file = os.path.join(args.run_dir, BEST_FILE)
        if args.best and not os.path.isfile(best_file):
            raise ConfigError(f"{args.run_dir}: no {BEST_FILE} (train with --keep-best)")
        run, algo_cfg, _ = parse_args(["--config", config])
        s = setup(run, algo_cfg)
        if args.sampled and getattr(s.env, "is_batch_env", False):
            raise ConfigError(f"--sampled is for JAX envs; {run.env} is evaluated at its "
                              "eval_epsilon")
        num_runs = s.num_runs
        if not 0 <= args.seed_index < num_runs:
            raise ConfigError(f"--seed-index must be in [0, {num_runs}), got {args.seed_index}")
    except ConfigError as e:
        print(f"jaxrl.evaluate: error: {e}", file=sys.stderr)
        return 2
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
    result = evaluate_policy(dataclasses.replace(run, eval_episodes=args.episodes), s.algo,
                             s.env, s.env_params, params, jax.random.key(run.seed + 7),
                             greedy=not args.sampled)
    returns = np.asarray(result.returns)
    ok = success(run.env, result, s.env_params)
    mode = "sampled" if args.sampled else "greedy"
    report = {"checkpoint": BEST_FILE if args.best else os.path.basename(saved[-1]),
              **({"best_chunk_per_seed": extra["chunks"]} if args.best else {}),
              "episodes_per_seed": args.episodes,
              "actions": mode,
              "return_mean": float(returns.mean()),
              "return_per_seed": [round(float(x), 3) for x in returns.mean(1)],
              "success_rate_per_seed": None if ok is None
              else [round(float(x), 4) for x in np.asarray(ok).mean(1)],
              "endings_per_seed": ending_rates(run.env, result, s.env_params)}
    print(f"{run.algo} on {run.env}, {source}: {mode} return "
          f"{returns.mean():.2f} (per seed {report['return_per_seed']})"
          + ("" if ok is None else f", success rate {float(np.asarray(ok).mean()):.3f}"))
    if report["endings_per_seed"]:
        print("endings: " + format_endings(report["endings_per_seed"]))
    if not args.no_gif and can_render(run.env):
        path, ret, length, gif_endings = save_episode_gif(
            run.env, s.env, s.env_params, s.algo, None, args.seed_index,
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
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
