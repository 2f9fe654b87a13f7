"""Success per env, one rule for training-time metrics and for evaluation (README, "Runs").

  CartPole-v1               the episode reaches the 500-step limit (return 500)
  Acrobot-v1                the goal is reached (terminated) before the 500-step limit
  MountainCar-v0            the flag is reached (terminated) before the 200-step limit
  MountainCarContinuous-v0  the flag is reached (terminated) before the 999-step limit
  Pendulum-v1               episode return >= -200
  LunarLander-v3 (both)     episode return >= 200 (gymnasium's reward_threshold)
  MarsLander-v0 (both)      landed: the episode terminates with the landing bonus (+150), which
                            the env pays exactly when its "landed" rule holds (envs/lander/mars.py)
"""

from __future__ import annotations


def success_fn(env_id: str, max_steps):
    """The env's success rule as `f(episode_return, episode_length, terminated, last_reward)
    -> bool array`, elementwise and jit-able (None if the env has none); `last_reward` is the
    reward of the episode's final step. One place for training and evaluation."""
    if env_id == "CartPole-v1":
        return lambda ret, length, term, last: length >= max_steps
    if env_id in ("Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0"):
        return lambda ret, length, term, last: term
    if env_id == "Pendulum-v1":
        return lambda ret, length, term, last: ret >= -200.0
    if env_id in ("LunarLander-v3", "LunarLanderContinuous-v3"):
        return lambda ret, length, term, last: ret >= 200.0
    if env_id in ("MarsLander-v0", "MarsLanderContinuous-v0"):
        return lambda ret, length, term, last: term & (last == MARS_LANDING_BONUS)
    return None


MARS_LANDING_BONUS = 150.0  # envs/lander/mars.py: the reward of a landed terminal step
