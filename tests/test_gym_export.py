"""Our envs as gymnasium envs: gymnasium's own checker, the same episodes as the JAX env, the
same-step auto-reset of the vector env, registration, and one-line errors."""

import warnings

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import envs
from envs.to_gym import GymEnv, GymVectorEnv, register_gymnasium

# Every classic-control env and one of each lander family (a lander's compile is the slow part).
CHECKED = ["CartPole-v1", "Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0",
           "Pendulum-v1", "LunarLander-v3", "MarsLanderContinuous-v0"]
# The only warnings gymnasium's checker may give: Pendulum's [-2, 2] action box is gymnasium's
# own; alternative render modes are tested only for envs made through `gymnasium.make`; the Mars
# lander's observation has no bounds (the spec gives none; it is measured from a random flag).
ALLOWED = ("symmetric and normalized space", "alternative render modes",
           "minimum value is -infinity", "maximum value is infinity")


@pytest.mark.parametrize("env_id", CHECKED)
def test_gymnasiums_env_checker_passes(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(GymEnv(env_id), skip_render_check=True)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED)]
    assert unexpected == []


def test_rendering_returns_gymnasiums_frame():
    env = GymEnv("CartPole-v1", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_an_episode_equals_the_jax_env_driven_with_the_same_keys():
    env_id, seed = "Acrobot-v1", 7
    genv = GymEnv(env_id)
    jenv, params = envs.make(env_id)
    obs, _ = genv.reset(seed=seed)
    key, k = jax.random.split(jax.random.key(seed))
    jobs, state = jenv.reset_env(k, params)
    np.testing.assert_array_equal(obs, np.asarray(jobs))
    step = jax.jit(lambda k, s, a: jenv.step_env(k, s, a, params))  # jitted, as the export is
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = int(rng.integers(3))
        obs, reward, terminated, truncated, _ = genv.step(a)
        key, k = jax.random.split(key)
        jobs, state, jrew, jterm, _ = step(k, state, a)
        np.testing.assert_array_equal(obs, np.asarray(jobs))
        assert reward == float(jrew) and terminated == bool(jterm) and not truncated


def test_the_single_env_truncates_at_the_limit_and_does_not_auto_reset():
    env = GymEnv("CartPole-v1", max_steps_in_episode=5)
    env.reset(seed=0)
    flags = [env.step(i % 2)[2:4] for i in range(5)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])
    state_after = env._state
    assert int(state_after.time) == 5  # still the finished episode: the caller resets


def test_seeded_resets_repeat_and_unseeded_ones_differ():
    env = GymEnv("Pendulum-v1")
    a, b = env.reset(seed=3)[0], env.reset(seed=3)[0]
    c = env.reset()[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_the_vector_env_auto_resets_in_the_same_step_with_the_final_obs():
    n = 16
    venv = GymVectorEnv("CartPole-v1", num_envs=n)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert venv.observation_space.shape == (n, 4) and venv.action_space.shape == (n,)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (n, 4) and obs.dtype == np.float32
    ended = np.zeros(n, bool)
    for _ in range(200):  # all-ones pushes every pole over within ~10-60 steps
        obs, reward, terminated, truncated, info = venv.step(np.ones(n, np.int64))
        assert reward.shape == (n,) and terminated.dtype == np.bool_ and truncated.shape == (n,)
        done = info["_final_obs"]
        np.testing.assert_array_equal(done, terminated | truncated)
        if done.any():
            final = info["final_obs"][done]
            assert np.all(np.abs(final[:, 2]) > 0.2094 - 1e-6) or np.all(np.abs(final[:, 0]) > 2.4)
            assert np.all(np.abs(obs[done]) <= 0.05)  # a fresh reset, in the same step
        ended |= done
        if ended.all():
            break
    assert ended.all()


def test_the_vector_env_matches_our_vmapped_env():
    n, env_id, seed = 8, "MountainCarContinuous-v0", 1
    venv = GymVectorEnv(env_id, num_envs=n)
    jenv, params = envs.make(env_id)
    obs, _ = venv.reset(seed=seed)
    key, k = jax.random.split(jax.random.key(seed))
    jobs, state = jax.vmap(jenv.reset, in_axes=(0, None))(jax.random.split(k, n), params)
    np.testing.assert_array_equal(obs, np.asarray(jobs))
    actions = np.linspace(-1, 1, n, dtype=np.float32)[:, None]
    step = jax.jit(lambda k, s, a: jax.vmap(jenv.step, in_axes=(0, 0, 0, None))(
        jax.random.split(k, n), s, a, params))  # jitted, as the export is
    for _ in range(20):
        obs, reward, *_ = venv.step(actions)
        key, k = jax.random.split(key)
        jobs, state, jrew, *_ = step(k, state, actions)
        np.testing.assert_array_equal(obs, np.asarray(jobs))
        np.testing.assert_allclose(reward, np.asarray(jrew), rtol=0, atol=0)


def test_registered_with_gymnasium_make_and_make_vec():
    ids = register_gymnasium()
    assert "jaxrl/LunarLander-v3" in ids and len(ids) == len(envs.list_envs())
    env = gymnasium.make("jaxrl/CartPole-v1")
    assert env.reset(seed=0)[0].shape == (4,)
    venv = gymnasium.make_vec("jaxrl/CartPole-v1", num_envs=3,
                              vectorization_mode="vector_entry_point")
    assert isinstance(venv, GymVectorEnv) and venv.reset(seed=0)[0].shape == (3, 4)


def test_bad_input_gives_one_line_errors():
    env = GymEnv("CartPole-v1")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step(5)
    venv = GymVectorEnv("CartPole-v1", num_envs=4)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="expected"):
        venv.step(np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="num_envs"):
        GymVectorEnv("CartPole-v1", num_envs=0)
    with pytest.raises(ValueError, match="unknown env"):
        GymEnv("Nope-v0")
