"""SAC: the soft target, the temperature's loss and its target entropy by hand, the squashed
actor's log-prob against a numerical change of variables, the temperature's direction inside
the agent, and a resumed run bit for bit."""

import math
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from jaxrl import checkpoint
from jaxrl.agents import off_policy, sac
from jaxrl.networks import SquashedGaussianActor


def test_the_soft_target_takes_the_min_of_the_twin_critics_and_the_next_log_prob():
    next_q = jnp.array([[1.0, 3.0], [2.0, 0.0]])  # [critic, batch]: the min is [1, 0]
    reward, discount = jnp.array([0.5, 1.0]), jnp.array([0.9, 0.0])
    next_log_prob, alpha = jnp.array([-1.0, 2.0]), 0.5
    # 0.5 + 0.9 (1 - 0.5 (-1)) = 1.85; 1 + 0 (...) = 1 (a terminal transition)
    critics = off_policy.Critics(None, twin=True)  # SAC's learn step: the bonus -alpha log pi
    np.testing.assert_allclose(critics.target(next_q, reward, discount,
                                              bonus=-alpha * next_log_prob),
                               [1.85, 1.0], rtol=1e-6)


def test_the_temperature_loss_and_its_gradient_by_hand():
    log_prob = jnp.array([-1.0, -2.0, 0.5])
    target_entropy = -1.0  # SB3's "auto" for one action dimension
    log_alpha = jnp.float32(math.log(2.0))
    # mean(log_prob + target) = (-2 - 3 - 0.5) / 3 = -11/6; loss = -log(2) * -11/6
    loss = sac.temperature_loss(log_alpha, log_prob, target_entropy)
    assert float(loss) == pytest.approx(math.log(2.0) * 11 / 6, rel=1e-6)
    # d loss / d log_alpha = 11/6 > 0: the entropy estimate (-mean log_prob = 5/6) is above
    # the target -1, so gradient descent lowers alpha
    assert float(jax.grad(sac.temperature_loss)(log_alpha, log_prob, target_entropy)) == \
        pytest.approx(11 / 6, rel=1e-6)
    # no gradient reaches the policy through the temperature loss
    assert float(jnp.abs(jax.grad(sac.temperature_loss, argnums=1)(
        log_alpha, log_prob, target_entropy)).sum()) == 0.0


def test_the_squashed_actors_log_prob_is_the_change_of_variables():
    from scipy.stats import norm

    low, high = jnp.array([-2.0, 0.0]), jnp.array([2.0, 1.0])
    actor = SquashedGaussianActor(2, (8,), "relu")
    obs = jnp.array([0.3, -0.7, 1.1])
    params = actor.init(jax.random.key(0), obs)
    action, log_prob = sac.sample_action(actor, params, obs, jax.random.key(1), low, high)
    assert bool(jnp.all((action >= low) & (action <= high)))
    dist = actor.apply(params, obs)
    assert bool(jnp.all(dist.log_std >= -5.0) & jnp.all(dist.log_std <= 2.0))
    # the density of the squashed action y = tanh(u) = 2 (a - low) / (high - low) - 1, per
    # dimension by a numerical derivative of its CDF, P(Y <= y) = Phi((atanh(y) - mean) / std)
    y = 2.0 * (np.asarray(action, np.float64) - np.asarray(low)) / np.asarray(high - low) - 1.0
    h, density = 1e-6, 1.0
    for i in range(2):
        m, s = float(dist.mean[i]), math.exp(float(dist.log_std[i]))
        cdf = lambda x: norm.cdf((np.arctanh(x) - m) / s)  # noqa: B023, E731
        density *= (cdf(y[i] + h) - cdf(y[i] - h)) / (2 * h)
    assert float(log_prob) == pytest.approx(math.log(density), abs=1e-3)


def _algo(**kw):
    env, params = envs.make("Pendulum-v1")
    cfg = sac.SACConfig(num_envs=2, learning_starts=4, batch_size=8, buffer_size=64,
                        hidden=(8,), **kw)
    return sac.make(env, params, cfg)


def _alpha_after(updates, **kw):
    algo = _algo(**kw)
    state = algo.init(jax.random.key(0))
    update = jax.jit(algo.update)
    for _ in range(updates):
        state, metrics = update(state)
    assert all(np.isfinite(float(metrics[k])) for k in ("critic_loss", "actor_loss", "alpha",
                                                         "entropy", "q_mean"))
    return float(jnp.exp(state.log_alpha))


def test_the_temperature_moves_toward_its_target_entropy():
    # Pendulum has one action dimension: the target entropy is the scale itself. A target far
    # above any squashed policy's entropy raises alpha; one far below lowers it; autotune off
    # leaves it at init_alpha.
    assert _alpha_after(6, target_entropy_scale=50.0, alpha_lr=0.01) > 1.0
    assert _alpha_after(6, target_entropy_scale=-50.0, alpha_lr=0.01) < 1.0
    assert _alpha_after(6, autotune=False, init_alpha=0.3) == pytest.approx(0.3, rel=1e-6)
    # before learning_starts nothing learns: alpha is where it started
    assert _alpha_after(1, target_entropy_scale=50.0, alpha_lr=0.01) == pytest.approx(1.0)


def test_greedy_actions_are_the_squashed_mean_inside_the_bounds():
    algo = _algo()
    state = algo.init(jax.random.key(0))
    params = algo.policy_params(state)
    obs = jnp.zeros(3)
    greedy = [algo.act(params, obs, jax.random.key(k), greedy=True) for k in range(3)]
    assert all(np.array_equal(greedy[0], g) for g in greedy)
    sampled = jax.vmap(lambda k: algo.act(params, obs, k))(jax.random.split(jax.random.key(1),
                                                                           500))
    assert float(jnp.max(jnp.abs(sampled))) <= 2.0 and float(jnp.std(sampled)) > 0.1


def test_a_resumed_sac_run_with_n_step_targets_and_obs_normalisation_is_bit_for_bit(tmp_path):
    from jaxrl.config import RunConfig
    from jaxrl.run import train

    run = RunConfig(algo="sac", env="Pendulum-v1", total_steps=1_600, chunk_updates=100,
                    checkpoint_every=1, keep_checkpoints=10, eval_episodes=2)
    cfg = sac.SACConfig(num_envs=4, learning_starts=200, batch_size=32, buffer_size=1_000,
                        hidden=(16,), n_step=3, normalize_obs=True)
    base = tmp_path / "base"
    os.makedirs(base)
    train(run, cfg, out_dir=str(base))  # 4 chunks
    ckpts = checkpoint.list_checkpoints(str(base / "checkpoints"))
    assert len(ckpts) == 4
    with open(ckpts[-1], "rb") as f:
        final = f.read()
    cut = tmp_path / "cut"
    shutil.copytree(base, cut)
    for path in checkpoint.list_checkpoints(str(cut / "checkpoints"))[2:]:
        os.remove(path)  # as if it had stopped after chunk 2 of 4
    train(run, cfg, out_dir=str(cut), resume=True)
    with open(checkpoint.list_checkpoints(str(cut / "checkpoints"))[-1], "rb") as f:
        assert f.read() == final
