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
    # Two seeds and (128, 128) layers (CPU budget); a random policy scores about -1200 to -1500.
    # 30k steps, not the preset's 20k: at 20k seed 7's second seed scored -705 on an AMD EPYC
    # CPU (-216 on the CPU of earlier sessions: another CPU's rounding, another trajectory);
    # at 30k, -104 and -156 there (TD3's delayed actor learns more slowly than DDPG here).
    returns, _ = train_eval("td3", "Pendulum-v1", total_steps=30_000, seed=7, num_seeds=2,
                            hidden=(128, 128))
    print("td3 Pendulum-v1 greedy returns per seed:", returns)
    assert np.all(returns >= -500), returns


def test_sac_learns_pendulum():
    # 12k steps, 4 gradient steps per update of 4 envs, (64, 64) layers (CPU budget, ~45 s):
    # seeds 0-2 (12 seeds) all scored >= -250 on this CPU, from -106 to -192; a random policy
    # scores about -1200 to -1500.
    returns, summary = train_eval("sac", "Pendulum-v1", total_steps=12_000, seed=0,
                                  hidden=(64, 64), gradient_steps=4, learning_starts=1_000)
    print("sac Pendulum-v1 greedy returns per seed:", returns)
    assert summary["compiles"] == 1
    assert np.sum(returns >= -250) >= 3, returns


def test_a3c_with_eight_actors_learns_cartpole():
    returns, summary = train_eval("a3c", "CartPole-v1", seed=6, num_actors=8)
    print("a3c CartPole-v1 greedy returns per seed:", returns)
    assert summary["compiles"] == 1
    assert np.sum(returns >= 475) >= 3, returns
