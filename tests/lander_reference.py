"""Gymnasium's Box2D LunarLander-v3 as the reference, and the JAX lander driven by its RNG draws.

gymnasium seeds its env with ``np.random.Generator(PCG64(SeedSequence(seed)))`` — the generator
``np.random.default_rng(seed)`` builds — and draws, in order: 12 terrain heights, 2 initial-force
components, (2 wind indices with wind on), then 2 dispersions on every step, the reset's own step
included. `draws` replays that sequence, so the JAX env sees exactly the reference's randomness.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.envs.box2d.lunar_lander import heuristic as box2d_heuristic

from envs import lander

MAX_STEPS = 1000
ENDINGS = ("sleep", "crash", "out", "timeout")


def draws(seed: int, steps: int = MAX_STEPS, height: float = 400 / 30):
    rng = np.random.default_rng(seed)
    heights = rng.uniform(0, height / 2, size=(12,))
    force = np.array([rng.uniform(-1000, 1000), rng.uniform(-1000, 1000)])
    # Two draws a step, in the order gymnasium makes them: one array draw of (steps + 1, 2) fills
    # row by row from the same stream, so it equals the per-call draws bit for bit (5 s faster
    # for the suite's 1,040 episodes).
    dispersion = rng.uniform(-1, 1, size=(steps + 1, 2)) / 30
    return heights, force, np.zeros(2, np.int64), dispersion


def batched_draws(seeds, steps: int = MAX_STEPS):
    h, f, w, d = zip(*[draws(s, steps) for s in seeds])
    return (jnp.asarray(np.stack(h), jnp.float32), jnp.asarray(np.stack(f), jnp.float32),
            jnp.asarray(np.stack(w), jnp.int32), jnp.asarray(np.stack(d), jnp.float32))


def random_actions(continuous: bool, n: int, steps: int = MAX_STEPS, seed: int = 12345):
    rng = np.random.default_rng(seed)
    if continuous:
        return rng.uniform(-1, 1, (n, steps, 2)).astype(np.float32)
    return rng.integers(0, 4, (n, steps)).astype(np.int32)


def reference_episode(seed: int, continuous: bool, actions=None):
    """One reference episode: the heuristic (actions None) or fixed actions.

    Returns (observations (T+1, 8), rewards (T,), ending)."""
    env = gym.make("LunarLander-v3", continuous=continuous)
    obs, _ = env.reset(seed=seed)
    observations, rewards, ending = [obs], [], "timeout"
    for t in range(MAX_STEPS):
        if actions is None:
            a = box2d_heuristic(env, obs)
        else:
            a = actions[t] if continuous else int(actions[t])
        obs, r, terminated, truncated, _ = env.step(a)
        observations.append(obs)
        rewards.append(r)
        if terminated:
            u = env.unwrapped
            ending = "sleep" if not u.lander.awake else ("crash" if u.game_over else "out")
        if terminated or truncated:
            break
    env.close()
    return np.array(observations), np.array(rewards), ending


@functools.cache
def jax_runner(continuous: bool, params: lander.LunarLanderParams):
    """jit of a batched run on replayed draws: per row, the heuristic where `use_heuristic`, else
    the given actions. Steps until every episode of the batch has ended (a while loop, so a batch
    of short episodes costs short ones). Returns (obs (B, T+1, 8), rewards (B, T), length (B,),
    ending code (B,): 0 sleep, 1 crash, 2 out, 3 timeout); after an episode's end its rows are 0."""
    env = lander.LunarLanderContinuous() if continuous else lander.LunarLander()
    reset = jax.vmap(env.reset_from, in_axes=(0, 0, 0, 0, None))

    def step(obs, state, disp, fixed, use_heuristic):
        a = jnp.where(use_heuristic, lander.heuristic(obs, continuous), fixed)
        obs2, state2, r, term, info = env.step_from(state, a, disp, params)
        code = jnp.where(info["landed"], 0, jnp.where(info["crashed"], 1,
                                                      jnp.where(info["out_of_bounds"], 2, 3)))
        return obs2, state2, r, term | (state2.time >= MAX_STEPS), code

    def run(heights, force, wind, dispersion, actions, use_heuristic):
        b = heights.shape[0]
        obs, state = reset(heights, force, wind, dispersion[:, 0], params)
        obs_buf = jnp.zeros((b, MAX_STEPS + 1, obs.shape[-1]), obs.dtype).at[:, 0].set(obs)
        init = (0, obs, state, jnp.zeros(b, bool), jnp.zeros(b, jnp.int32),
                jnp.full(b, 3, jnp.int32), obs_buf, jnp.zeros((b, MAX_STEPS), jnp.float32))

        def cond(c):
            return (c[0] < MAX_STEPS) & ~c[3].all()

        def body(c):
            t, obs, state, done, length, ending, obs_buf, rew_buf = c
            obs2, state2, r, end, code = jax.vmap(step)(
                obs, state, dispersion[:, t + 1], actions[:, t], use_heuristic)
            live = ~done
            obs_buf = obs_buf.at[:, t + 1].set(jnp.where(live[:, None], obs2, 0.0))
            rew_buf = rew_buf.at[:, t].set(jnp.where(live, r, 0.0))
            ending = jnp.where(live & end, code, ending)
            return (t + 1, obs2, state2, done | end, length + live, ending, obs_buf, rew_buf)

        _, _, _, _, length, ending, obs_buf, rew_buf = jax.lax.while_loop(cond, body, init)
        return obs_buf, rew_buf, length, ending

    return jax.jit(run)


def run_in_groups(runner, args, length_hint, groups: int):
    """`runner(*args)` over rows sorted by `length_hint` and cut into `groups` equal batches (the
    last padded with copies of a row): each batch runs only as long as its longest episode, and
    every batch has one shape, so one compile. Returns the outputs in the rows' original order."""
    n = len(length_hint)
    size = -(-n // groups)
    order = np.argsort(np.asarray(length_hint), kind="stable")
    order = np.concatenate([order, np.full(size * groups - n, order[-1])])
    parts = [runner(*(x[jnp.asarray(order[g * size:(g + 1) * size])] for x in args))
             for g in range(groups)]
    merged = [np.concatenate([np.asarray(p[k]) for p in parts]) for k in range(len(parts[0]))]
    inverse = np.empty(n, int)
    inverse[order[:n]] = np.arange(n)
    return tuple(m[inverse] for m in merged)


def endings_of(codes) -> np.ndarray:
    return np.array([ENDINGS[int(c)] for c in np.asarray(codes)])
