"""gymnasium envs that are not JAX, trained through host callbacks (envs.gym_import): the
batch env matches gymnasium step for step, keeps our auto-reset contract (final_obs, truncation
apart from termination), and an agent's unchanged update function learns on it."""

import json

import gymnasium as gym
import jax
import numpy as np
import pytest

from envs import gym_import


def _play(env, actions, seed=0):
    def run(key):
        obs0, state = env.reset(key)

        def body(state, a):
            obs, state, reward, term, trunc, info = env.step(key, state, a)
            return state, (obs, reward, term, trunc, info["final_obs"], info["episode_done"],
                           info["episode_length"])

        return obs0, jax.lax.scan(body, state, actions)[1]

    return jax.tree.map(np.asarray, jax.jit(run)(jax.random.key(seed)))


def test_matches_gymnasium_step_for_step_through_resets():
    env = gym_import.HostVecEnv("gym:CartPole-v1", 3, max_episode_steps=15)
    actions = np.random.default_rng(0).integers(0, 2, (60, 3)).astype(np.int32)
    obs0, (obs, reward, term, trunc, final, done, length) = _play(env, actions)
    env.close()
    seeds = np.asarray(jax.random.randint(jax.random.key(0), (3,), 0, 2**31 - 1))
    ref = gym.make_vec("CartPole-v1", 3, vectorization_mode="sync", vector_kwargs={
        "autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}, max_episode_steps=15)
    ref_obs, _ = ref.reset(seed=[int(s) for s in seeds])
    np.testing.assert_allclose(obs0, ref_obs)
    for t in range(60):
        o, r, te, tr, info = ref.step(actions[t])
        np.testing.assert_allclose(obs[t], o, rtol=1e-6)
        np.testing.assert_array_equal(term[t], te)
        np.testing.assert_array_equal(trunc[t], tr)
        for i in np.nonzero(te | tr)[0]:  # the finished episode's last observation
            np.testing.assert_allclose(final[t, i], info["final_obs"][i], rtol=1e-6)
            assert not np.allclose(final[t, i], obs[t, i])  # obs is already the next episode's
    assert trunc.any() and term.any(), "15-step limit and random play give both endings"
    assert np.all(length[done] <= 15) and np.all(reward == 1.0)


def test_continuous_actions_are_clipped_to_the_bounds():
    env = gym_import.HostVecEnv("gym:Pendulum-v1", 2)
    assert not env.discrete and env.action_dim == 1
    seen, host_step = [], env._host_step
    env._host_step = lambda a: (seen.append(np.asarray(a)), host_step(a))[1]
    actions = np.array([[[10.0], [-0.5]], [[-7.0], [2.0]]], np.float32)
    _play(env, actions)
    env.close()
    np.testing.assert_array_equal(np.stack(seen), [[[2.0], [-0.5]], [[-2.0], [2.0]]])


def test_bad_ids_are_one_line_errors(capsys):
    from jaxrl.train import main

    with pytest.raises(ValueError, match="cannot make gymnasium env 'NoSuchEnv-v0'"):
        gym_import.HostVecEnv("gym:NoSuchEnv-v0", 2)
    assert main(["--algo", "ppo", "--env", "gym:CartPole-v1", "--num-seeds", "2"]) == 2
    assert "one seed per process" in capsys.readouterr().err
    assert main(["--algo", "ddpg", "--env", "gym:CartPole-v1"]) == 2
    assert "continuous action space" in capsys.readouterr().err


def test_ppo_learns_cartpole_through_the_host_path(tmp_path):
    from jaxrl.train import main

    out = tmp_path / "run"
    assert main(["--algo", "ppo", "--env", "gym:CartPole-v1", "--num-envs", "8",
                 "--total-steps", "40000", "--eval-episodes", "8", "--out", str(out),
                 "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["eval_epsilon"] == 0.0 and summary["compiles"] == 1
    assert summary["eval_return_mean"] > 150, summary["eval_return_mean"]  # random: ~22
