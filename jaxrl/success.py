"""Success per env, one rule for training-time metrics and for evaluation (README, "Runs").

  CartPole-v1               the episode reaches the 500-step limit (return 500)
  Acrobot-v1                the goal is reached (terminated) before the 500-step limit
  MountainCar-v0            the flag is reached (terminated) before the 200-step limit
  MountainCarContinuous-v0  the flag is reached (terminated) before the 999-step limit
  Pendulum-v1               episode return >= -200
  LunarLander-v3 (both)     episode return >= 200 (gymnasium's reward_threshold)
  MarsLander-v0 (both)      landed: the episode terminates with the landing bonus (+150, or the
                            params' `landing_bonus`), which the env pays exactly when its
                            "landed" rule holds (envs/lander/mars.py)
"""

from __future__ import annotations

import jax.numpy as jnp

from envs.lander import lunar_lander


def success_fn(env_id: str, params):
    """The env's success rule under its params as `f(episode_return, episode_length,
    terminated, last_reward) -> bool array`, elementwise and jit-able (None if the env has
    none); `last_reward` is the reward of the episode's final step. One place for training and
    evaluation."""
    max_steps = params.max_steps_in_episode
    if env_id == "CartPole-v1":
        return lambda ret, length, term, last: length >= max_steps
    if env_id in ("Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0"):
        return lambda ret, length, term, last: term
    if env_id == "Pendulum-v1":
        return lambda ret, length, term, last: ret >= -200.0
    if env_id in ("LunarLander-v3", "LunarLanderContinuous-v3"):
        return lambda ret, length, term, last: ret >= 200.0
    if env_id in ("MarsLander-v0", "MarsLanderContinuous-v0"):
        return endings_fn(env_id, params)["landed"]
    return None


def endings_fn(env_id: str, params):
    """How an episode ended, for the landers under their params: `{name: f(episode_return,
    episode_length, terminated, last_reward) -> bool array}`, rules that split every episode
    into exactly one of them (None for other envs). Each lander pays a fixed reward on its
    terminal step, so the final reward names the ending without more state:

      landed          terminated with the landing bonus (Mars: +150, or `landing_bonus`;
                      LunarLander: +100)
      crashed         terminated with the crash penalty: hull contact or out of frame
                      (Mars: -200, or `crash_penalty`; LunarLander: -100)
      asleep_off_flag Mars only: came to rest, legs down or not, away from the flag
      time_limit      still flying at the episode limit (a lander that hovers)
    """
    # Each lander's terminal rewards, paid in place of the step's reward: the landing bonus and
    # the crash penalty (hull contact or out of frame).
    if env_id in ("LunarLander-v3", "LunarLanderContinuous-v3"):
        bonus, penalty = lunar_lander.LANDING_BONUS, lunar_lander.CRASH_PENALTY
    elif env_id in ("MarsLander-v0", "MarsLanderContinuous-v0"):
        # As float32, the env's reward dtype: a final reward read back as a Python float (one
        # recorded episode) then still equals a bonus like 150.1.
        bonus, penalty = (jnp.asarray(x, jnp.float32)
                          for x in (params.landing_bonus, params.crash_penalty))
    else:
        return None
    rules = {
        "landed": lambda ret, length, term, last: term & (last == bonus),
        "crashed": lambda ret, length, term, last: term & (last == penalty),
        "asleep_off_flag": lambda ret, length, term, last:
            term & (last != bonus) & (last != penalty),
        "time_limit": lambda ret, length, term, last: ~term,
    }
    if env_id.startswith("LunarLander"):
        # LunarLander's rest is its landing (+100 wherever it rests): no third terminal ending.
        del rules["asleep_off_flag"]
    return rules
