"""A3C emulation: K=1 is A2C exactly, staleness has its expected value, runs are reproducible."""

import jax
import numpy as np
import pytest

import envs
from jaxrl.agents import a2c, a3c


def _make(total_steps=None, **kw):
    env, params = envs.make("CartPole-v1")
    return env, params, a3c.make(env, params, a3c.A3CConfig(**kw), total_steps)


def _run(algo, state, n):
    update = jax.jit(algo.update)
    history = []
    for _ in range(n):
        state, m = update(state)
        history.append(jax.device_get(m))
    return state, history


NORMALISED = {"normalize_obs": True, "normalize_rewards": True}


@pytest.mark.parametrize("optimizer,anneal,extra", [
    ("rmsprop", False, {}), ("adam", False, {}), ("adam", True, {}),
    ("rmsprop", False, NORMALISED), ("adam", False, {"grad_clip": "global"})])
def test_one_actor_performs_exactly_the_updates_of_a2c(optimizer, anneal, extra):
    steps = 20 * 4 * 5  # the 20 updates below are the whole run: annealed to ~0 by the last
    env, params, algo = _make(steps, num_actors=1, envs_per_actor=4, t_max=5,
                              optimizer=optimizer, anneal_lr=anneal, **extra)
    ref = a2c.make(env, params, a2c.A2CConfig(num_envs=4, rollout_len=5, optimizer=optimizer,
                                              anneal_lr=anneal, **extra), steps)
    key = jax.random.key(3)
    s3, _ = _run(algo, algo.init(key), 20)
    s2, _ = _run(ref, ref.init(a3c.actor_keys(key, 1)[0]), 20)
    for x, y in zip(jax.tree.leaves(s3.params), jax.tree.leaves(s2.params), strict=True):
        np.testing.assert_array_equal(x, y)  # bit for bit
    assert not np.allclose(jax.tree.leaves(s3.params)[0],
                           jax.tree.leaves(algo.init(key).params)[0])  # it did learn


def test_an_annealed_rate_falls_per_push_to_zero_at_the_end_of_the_run():
    K, rounds, lr = 4, 5, 1e-3
    _, _, algo = _make(rounds * K * 2 * 3, num_actors=K, envs_per_actor=2, t_max=3, lr=lr,
                       anneal_lr=True, scale_lr=False)
    _, history = _run(algo, algo.init(jax.random.key(0)), rounds)
    # the last push of round r is global push r*K + K-1 of the run's rounds*K
    expected = [lr * (1 - (r * K + K - 1) / (rounds * K)) for r in range(rounds)]
    np.testing.assert_allclose([float(m["lr"]) for m in history], expected, rtol=1e-5)
    assert float(history[-1]["lr"]) == pytest.approx(lr / (rounds * K))
    _, _, constant = _make(rounds * K * 2 * 3, num_actors=K, envs_per_actor=2, t_max=3, lr=lr,
                           scale_lr=False)
    _, flat = _run(constant, constant.init(jax.random.key(0)), 2)
    assert [float(m["lr"]) for m in flat] == pytest.approx([lr, lr])
    # scale_lr (the default): each push steps lr / K, so that a round moves as far as one step
    _, _, scaled = _make(rounds * K * 2 * 3, num_actors=K, envs_per_actor=2, t_max=3, lr=lr,
                         anneal_lr=True)
    _, history = _run(scaled, scaled.init(jax.random.key(0)), rounds)
    np.testing.assert_allclose([float(m["lr"]) for m in history],
                               [e / K for e in expected], rtol=1e-5)


@pytest.mark.parametrize("timing,expected", [("after_push", lambda k: k - 1),
                                             ("end_of_round", lambda k: (k - 1) / 2)])
def test_mean_staleness_has_its_expected_value(timing, expected):
    K = 8
    _, _, algo = _make(num_actors=K, envs_per_actor=1, t_max=2, pull_timing=timing)
    _, history = _run(algo, algo.init(jax.random.key(0)), 200)
    mean = np.mean([float(m["staleness_mean"]) for m in history[1:]])  # round 0 starts fresh
    assert mean == pytest.approx(expected(K), abs=0.25)
    assert max(float(m["staleness_max"]) for m in history) <= 2 * (K - 1)


def test_pulling_less_often_means_more_staleness():
    K = 4
    _, _, every = _make(num_actors=K, envs_per_actor=1, t_max=2, pull_every=1)
    _, _, rarely = _make(num_actors=K, envs_per_actor=1, t_max=2, pull_every=3)
    _, h1 = _run(every, every.init(jax.random.key(0)), 60)
    _, h3 = _run(rarely, rarely.init(jax.random.key(0)), 60)
    s1 = np.mean([float(m["staleness_mean"]) for m in h1[1:]])
    s3 = np.mean([float(m["staleness_mean"]) for m in h3[1:]])
    # pulling after every 3rd push: on average one extra round (K pushes) of staleness
    assert s3 == pytest.approx(s1 + K, abs=1.0)


def test_same_seed_same_result_and_actors_differ():
    _, _, algo = _make(num_actors=4, envs_per_actor=2, t_max=3, shared_optimizer=False)
    a, _ = _run(algo, algo.init(jax.random.key(5)), 5)
    b, _ = _run(algo, algo.init(jax.random.key(5)), 5)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(jax.random.key_data(x) if
                                                 jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)
                                                 else x),
                                      np.asarray(jax.random.key_data(y) if
                                                 jax.dtypes.issubdtype(y.dtype, jax.dtypes.prng_key)
                                                 else y))
    w = jax.tree.leaves(a.local_params)[0]
    assert not np.allclose(w[0], w[1])  # the copies are pulled at different times


def test_continuous_actions_give_finite_updates():
    env, params = envs.make("Pendulum-v1")
    algo = a3c.make(env, params, a3c.A3CConfig(num_actors=3, envs_per_actor=2, t_max=4))
    state, history = _run(algo, algo.init(jax.random.key(1)), 5)
    assert all(np.isfinite(float(m["loss"])) for m in history)
    assert np.all(np.isfinite(jax.tree.leaves(state.params)[0]))
