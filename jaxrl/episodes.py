"""Evaluation episodes as building blocks: greedy (or sampled) episodes of batched policy
params, their success and endings under the env's own rules (`Env.success_rule`,
`Env.endings`), and GIFs of episodes. `jaxrl.run` evaluates with these; `python -m
jaxrl.evaluate RUN_DIR` is their command line."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs
from envs.core import Env, EnvParams
from envs.wrappers import ClipAction


@struct.dataclass
class EpisodeResult:
    returns: jax.Array  # [num_episodes]
    lengths: jax.Array  # [num_episodes]
    terminated: jax.Array  # [num_episodes] the episode ended by termination, not the limit
    last_reward: jax.Array  # [num_episodes] the reward of the episode's final step


def _env(env):
    """An env given as itself or by its registered id."""
    return envs.make(env)[0] if isinstance(env, str) else env


def success_rule(env, env_params):
    """The env's success rule (`Env.success_rule`; an Env, a BatchEnv or a registered id)."""
    return _env(env).success_rule(env_params)


def success(env, result: EpisodeResult, env_params):
    """Per-episode success flags under the env's own rule (None if the env has none)."""
    fn = success_rule(env, env_params)
    return None if fn is None else fn(result.returns, result.lengths, result.terminated,
                                        result.last_reward)


def endings(env, result: EpisodeResult, env_params):
    """Per-episode ending flags `{name: bool array}` under the env's rules (None if it has
    none): each episode is in exactly one (`Env.endings`)."""
    rules = _env(env).endings(env_params)
    if rules is None:
        return None
    args = (result.returns, result.lengths, result.terminated, result.last_reward)
    return {name: rule(*args) for name, rule in rules.items()}


def ending_rates(env, result: EpisodeResult, env_params):
    """`{name: [rate per seed]}` of a [seeds, episodes] result (None for envs without endings)."""
    flags = endings(env, result, env_params)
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


def reset_keys(key, num_episodes: int):
    """The keys `run_episodes(..., key, num_episodes)` resets its episodes with, one per episode:
    a reference policy (`benchmarks/pendulum_optimum.py`) plays the same episodes from them."""
    return jax.random.split(jax.random.split(key)[0], num_episodes)


def seed_keys(key, num_seeds: int):
    """The key of each seed's episodes in `evaluate_params(..., key)` (its `run_episodes` key)."""
    return jax.random.split(key, num_seeds)


@functools.partial(jax.jit, static_argnums=(0, 2, 5, 7))
def _run_episodes(env, env_params, act, policy_params, key, num_episodes, greedy, max_steps):
    # `greedy` is an argument of the program, not a constant of it: greedy and sampled episodes
    # of one policy are one compiled program (a lander's takes tens of seconds to compile), and
    # `act` keeps its contract of a Python bool (both actions are made, the flag picks one; the
    # network's forward pass is shared, and the greedy action is exactly the one it was).
    env = ClipAction(env)
    k_run = jax.random.split(key)[1]
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(reset_keys(key, num_episodes), env_params)

    keys = jax.random.split(k_run, max_steps)

    def body(carry):
        t, obs, state, alive, ret, length, term_flag, last = carry
        k_act, k_env = jax.random.split(keys[t])
        act_keys = jax.random.split(k_act, num_episodes)
        both = [jax.vmap(act, in_axes=(None, 0, 0, None))(policy_params, obs, act_keys, mode)
                for mode in (True, False)]
        action = jax.tree.map(lambda g, s: jnp.where(greedy, g, s), *both)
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


def evaluate_params(algo, env, env_params, params, key, num_episodes: int = 32, greedy=True,
                    populations: int | None = None):
    """Greedy episodes for every seed of batched policy params [S, ...] (`algo.policy_params`
    vmapped over seeds): EpisodeResult [S, episodes]. Each seed plays episodes of its own;
    with `populations` P, run r plays the episodes of key r % P instead, so that the members
    of one population (run r is member r // P of population r % P, as in `jaxrl.pbt`) are
    compared on the same episodes, and populations on independent ones."""
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    keys = seed_keys(key, num_seeds) if populations is None else \
        seed_keys(key, populations)[np.arange(num_seeds) % populations]
    max_steps = int(env_params.max_steps_in_episode)
    return jax.vmap(
        lambda p, k: _run_episodes(
            env, env_params, algo.act, p, k, num_episodes, greedy, max_steps
        )
    )(params, keys)


# --------------------------------------------------------------------------------------------
# Episodes drawn frame by frame
# --------------------------------------------------------------------------------------------
def episode_recorder(env, env_params, act, policy_params, renderer, max_frames: int = 1000):
    """`record(key)`: one greedy episode of one seed, drawn frame by frame, as (frames,
    return, length, terminated, final reward). Reset, step and policy are compiled once, for
    every episode it records; the step is the evaluation's (`ClipAction`, `step_no_reset`)."""
    import numpy as np

    env = ClipAction(env)
    # The env's and the policy's params are arguments, not constants of the programs: an env
    # recorded under other params (a shorter episode limit) reuses them, and so does a later
    # recorder of the same env (the compile cache keys on the program).
    reset = jax.jit(env.reset)
    step = jax.jit(env.step_no_reset)
    policy = jax.jit(lambda p, o, k: act(p, o, k, True))

    def record(key):
        k_reset, key = jax.random.split(key)
        obs, state = reset(k_reset, env_params)
        frames, total, t, terminated, truncated = [], 0.0, 0, False, False
        while not (terminated or truncated):
            key, k_act, k_env = jax.random.split(key, 3)
            action = policy(policy_params, obs, k_act)
            if len(frames) < max_frames:
                frames.append(renderer(state, action))
            obs, state, reward, terminated, truncated, _ = step(k_env, state, action, env_params)
            total, t = total + float(reward), t + 1
            terminated, truncated = bool(terminated), bool(truncated)
        if len(frames) < max_frames:
            frames.append(renderer(state, None))
        return np.stack(frames), total, t, terminated, float(reward)

    return record


def save_episode_gif(env, env_params, algo, states, index: int, path: str, key,
                     max_frames: int = 600, fps: int = 30, episodes: int = 1, params=None):
    """Render greedy episodes of run `index` of the batched agent `states` (or of the batched
    policy params `params`, [S, ...], where given) to a GIF at `path`:
    `episodes` of them one after another (keys split from `key`, none picked), up to
    `max_frames` frames each. Returns (path, return, length, endings): the mean return and
    length over the episodes, and how each one ended (`Env.endings`: "landed",
    "crashed", ...; None for envs without endings), so a reader knows what the GIF shows."""
    import numpy as np

    from envs.render import Renderer, save_gif

    if params is None:
        params = jax.vmap(algo.policy_params)(states)
    params = jax.tree.map(lambda x: x[index], params)
    renderer = Renderer(env, env_params)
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
    flags = endings(env, played, env_params)  # the evaluation's rules, one per episode
    how = None if flags is None else [next(name for name, f in flags.items() if f[i])
                                      for i in range(len(runs))]
    return save_gif(frames, path, fps), ret, length, how
