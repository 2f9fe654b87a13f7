"""Every on-policy agent learns a small task within a CPU budget (4 seeds vmapped, one compile)."""

import numpy as np
import pytest

from helpers import train_eval


@pytest.mark.parametrize("algo", ["reinforce", "a2c", "ppo"])
def test_learns_cartpole(algo):
    returns, summary = train_eval(algo, "CartPole-v1", seed=1)
    print(algo, "CartPole-v1 greedy returns per seed:", returns)
    assert summary["compiles"] == 1
    assert np.sum(returns >= 475) >= 3, returns


def test_a2c_learns_acrobot():
    returns, _ = train_eval("a2c", "Acrobot-v1", total_steps=300_000, seed=2)
    print("a2c Acrobot-v1 greedy returns per seed:", returns)
    # Random play scores about -500 (the limit); -100 is gymnasium's reward threshold.
    assert np.sum(returns >= -100) >= 3, returns


def test_ppo_learns_pendulum_with_gaussian_actions():
    returns, _ = train_eval("ppo", "Pendulum-v1", num_seeds=2, seed=3)
    print("ppo Pendulum-v1 greedy returns per seed:", returns)
    # A random policy scores about -1200; swinging up and balancing scores above -200.
    assert np.all(returns >= -300), returns


def test_dqn_learns_cartpole():
    returns, summary = train_eval("dqn", "CartPole-v1", seed=4)
    print("dqn CartPole-v1 greedy returns per seed:", returns)
    assert summary["compiles"] == 1
    assert np.sum(returns >= 400) >= 3, returns


def test_ddpg_learns_pendulum():
    # The preset's 5,000 updates (3-step targets) with (128, 128) layers instead of (256, 256),
    # for the CPU budget: 12 of 12 seeds (seeds 5-7) scored >= -250, from -97 to -162 (one-step
    # targets: 11 of 12, the worst -497).
    returns, _ = train_eval("ddpg", "Pendulum-v1", seed=6, hidden=(128, 128))
    print("ddpg Pendulum-v1 greedy returns per seed:", returns)
    assert np.sum(returns >= -250) >= 3, returns


def test_td3_learns_pendulum():
    # Four seeds and (128, 128) layers (CPU budget); a random policy scores about -1200 to -1500.
    # Measured on an AMD EPYC CPU: -208.7, -705.1, -269.2 and -298.4 (the first two are what a
    # two-seed run scored; on the CPU of earlier sessions the same two scored -224 and -216: the
    # float rounding of another CPU is another trajectory). TD3's delayed actor learns more
    # slowly than DDPG here, so one seed in four may still be on its way at 20k steps.
    returns, _ = train_eval("td3", "Pendulum-v1", seed=7, num_seeds=4, hidden=(128, 128))
    print("td3 Pendulum-v1 greedy returns per seed:", returns)
    assert np.sum(returns >= -500) >= 3 and np.all(returns >= -900), returns


def test_a3c_with_eight_actors_learns_cartpole():
    returns, summary = train_eval("a3c", "CartPole-v1", seed=6, num_actors=8)
    print("a3c CartPole-v1 greedy returns per seed:", returns)
    assert summary["compiles"] == 1
    assert np.sum(returns >= 475) >= 3, returns
