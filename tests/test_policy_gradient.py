"""The policy-gradient family's parts, each against a hand computation: per-network gradient
clipping, PyTorch's RMSProp, the reward normaliser, the tanh-squashed Gaussian, A2C's
minibatches, REINFORCE's and A3C's options, and a resumed run with reward normalisation."""

import dataclasses
import math
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from jaxrl import checkpoint
from jaxrl.agents import a2c, a3c, common, on_policy, ppo, reinforce
from jaxrl.distributions import TanhNormal


def _norm(tree):
    return float(np.sqrt(sum(np.sum(np.square(x)) for x in jax.tree.leaves(tree))))


def test_a_huge_critic_gradient_no_longer_shrinks_the_actor_step():
    grads = {"policy": {"w": jnp.full((4,), 0.1)}, "value": {"w": jnp.full((4,), 1e3)}}
    params = jax.tree.map(jnp.zeros_like, grads)
    per_net = common.make_optimizer("sgd", 1.0, clip="per_network")
    out, _ = per_net.update(grads, per_net.init(params), params)
    np.testing.assert_allclose(out["policy"]["w"], 0.1)  # norm 0.2 < 1: untouched
    assert _norm(out["value"]) == pytest.approx(1.0, rel=1e-6)
    # The global clip (kept for replicating papers) lets the critic set the factor for both:
    glob = common.make_optimizer("sgd", 1.0, clip="global")
    out, _ = glob.update(grads, glob.init(params), params)
    assert _norm(out["policy"]) == pytest.approx(0.2 / math.hypot(0.2, 2e3), rel=1e-5)
    with pytest.raises(ValueError, match="grad_clip"):
        common.make_optimizer("sgd", 1.0, clip="sideways")


def test_the_per_network_clip_is_the_on_policy_agents_default():
    for cfg in (a2c.A2CConfig(), a3c.A3CConfig(), ppo.PPOConfig(), reinforce.ReinforceConfig()):
        assert cfg.grad_clip == "per_network", type(cfg).__name__
    # and through a real actor-critic: critic grads scaled by 1e4 leave the actor's step alone
    env, params = envs.make("CartPole-v1")
    algo = a2c.make(env, params, a2c.A2CConfig(optimizer="sgd", max_grad_norm=1e-3))
    p = algo.init(jax.random.key(0)).params
    grads = jax.tree.map(jnp.ones_like, p)
    big = {**grads, "value": jax.tree.map(lambda g: g * 1e4, grads["value"])}
    tx = common.make_optimizer("sgd", 1e-3, clip="per_network")
    small_out, _ = tx.update(grads, tx.init(p), p)
    big_out, _ = tx.update(big, tx.init(p), p)
    for a, b in zip(jax.tree.leaves(small_out["policy"]), jax.tree.leaves(big_out["policy"])):
        np.testing.assert_array_equal(a, b)


def test_rmsprop_is_pytorchs_eps_outside_the_square_root():
    decay, eps, lr = 0.99, 1e-5, 0.1
    g1, g2 = np.array([1e-4, -2.0, 0.0]), np.array([3e-4, 1.0, 5e-6])
    tx = common.make_optimizer("rmsprop", 1e9, eps=eps)
    p = jnp.zeros(3)
    state = tx.init(p)
    nu, hand = np.zeros(3), np.zeros(3)
    for g in (g1, g2):
        p, state = common.apply_gradients(tx, jnp.asarray(g, jnp.float32), state, p, lr)
        nu = decay * nu + (1 - decay) * g**2
        hand = hand - lr * g / (np.sqrt(nu) + eps)
    np.testing.assert_allclose(p, hand, rtol=1e-5)
    # the first step of a 1e-4 gradient: 1e-4 / (sqrt(1e-10) + 1e-5) = 1e-4 / 2e-5 = 5 (x lr)
    one, _ = tx.update(jnp.full(1, 1e-4), tx.init(jnp.zeros(1)))
    assert float(one[0]) == pytest.approx(5.0, rel=1e-4)
    # TF1's form keeps eps inside and starts its statistics at 1
    tf = common.make_optimizer("rmsprop_tf", 1e9, eps=eps)
    one, _ = tf.update(jnp.full(1, 1e-4), tf.init(jnp.zeros(1)))
    assert float(one[0]) == pytest.approx(1e-4 / math.sqrt(0.99 + 1e-10 + eps), rel=1e-4)


def test_adam_eps_is_a_hyper_parameter():
    env, params = envs.make("CartPole-v1")
    for eps in (1e-8, 1e-3):
        algo = a2c.make(env, params, a2c.A2CConfig(opt_eps=eps))
        state = algo.init(jax.random.key(0))
        assert float(state.hp["opt_eps"]) == pytest.approx(eps)
    g = jnp.full(1, 1e-6)
    steps = []
    for eps in (1e-8, 1e-5):
        tx = common.make_optimizer("adam", 1e9, eps=eps)
        out, _ = tx.update(g, tx.init(jnp.zeros(1)))
        steps.append(float(out[0]))
    # Adam's first step: m_hat / (sqrt(v_hat) + eps) = g / (|g| + eps)
    assert steps == pytest.approx([1e-6 / (1e-6 + 1e-8), 1e-6 / (1e-6 + 1e-5)], rel=1e-4)


def _numpy_reward_norm(reward, done, gamma):
    ret, mean, var, count = np.zeros(reward.shape[1]), 0.0, 1.0, 1e-4
    out = np.zeros_like(reward)
    for t in range(reward.shape[0]):
        ret = ret * gamma * (1 - done[t]) + reward[t]
        n = len(ret)
        bm, bv = ret.mean(), ret.var()
        delta, tot = bm - mean, count + n
        mean = mean + delta * n / tot
        var = (var * count + bv * n + delta**2 * count * n / tot) / tot
        count = tot
        out[t] = reward[t] / np.sqrt(var + 1e-8)
    return out, ret, mean, var, count


def test_the_reward_normaliser_equals_a_numpy_computation():
    rng = np.random.default_rng(0)
    reward = rng.normal(3.0, 2.0, (50, 6)).astype(np.float32)
    done = rng.random((50, 6)) < 0.1
    gamma = 0.97
    stats = on_policy.reward_norm_init(6)
    half, scaled_a = on_policy.reward_norm_apply(stats, jnp.asarray(reward[:20]),
                                                 jnp.asarray(done[:20]), gamma)
    stats, scaled_b = on_policy.reward_norm_apply(half, jnp.asarray(reward[20:]),
                                                  jnp.asarray(done[20:]), gamma)
    out, ret, mean, var, count = _numpy_reward_norm(reward, done, gamma)
    np.testing.assert_allclose(np.concatenate([scaled_a, scaled_b]), out, rtol=2e-5)
    np.testing.assert_allclose(stats["return"], ret, rtol=1e-5)
    assert float(stats["mean"]) == pytest.approx(mean, rel=1e-5)
    assert float(stats["var"]) == pytest.approx(var, rel=1e-4)
    assert float(stats["count"]) == pytest.approx(count, rel=1e-6)


def test_reward_normalisation_lives_in_the_state_and_vmaps_over_seeds():
    env, params = envs.make("CartPole-v1")
    algo = a2c.make(env, params, a2c.A2CConfig(num_envs=4, normalize_rewards=True))
    states = jax.vmap(algo.init)(jax.random.split(jax.random.key(0), 3))
    assert states.reward_norm["return"].shape == (3, 4)
    states, _ = jax.jit(jax.vmap(algo.update))(states)
    # CartPole's reward is 1 a step and no episode of these seeds ends in its first 8 steps:
    # each seed's statistics are those of eight steps of ones
    _, _, mean, var, count = _numpy_reward_norm(np.ones((8, 4)), np.zeros((8, 4)), 0.99)
    np.testing.assert_allclose(states.reward_norm["var"], [var] * 3, rtol=1e-5)
    np.testing.assert_allclose(states.reward_norm["count"], [count] * 3, rtol=1e-6)
    assert a2c.make(env, params, a2c.A2CConfig()).init(jax.random.key(0)).reward_norm is None


def test_a_resumed_run_with_reward_normalisation_is_bit_for_bit(tmp_path):
    from jaxrl.config import RunConfig
    from jaxrl.run import train

    run = RunConfig(algo="a2c", total_steps=5_120, chunk_updates=10, checkpoint_every=1,
                    keep_checkpoints=10, eval_episodes=2)
    cfg = a2c.A2CConfig(normalize_rewards=True, normalize_obs=True)
    base = tmp_path / "base"
    os.makedirs(base)
    train(run, cfg, out_dir=str(base))  # 4 chunks
    ckpts = checkpoint.list_checkpoints(str(base / "checkpoints"))
    final = open(ckpts[-1], "rb").read()
    cut = tmp_path / "cut"
    shutil.copytree(base, cut)
    for path in checkpoint.list_checkpoints(str(cut / "checkpoints"))[2:]:
        os.remove(path)  # as if it had stopped after chunk 2 of 4
    train(run, cfg, out_dir=str(cut), resume=True)
    assert open(checkpoint.list_checkpoints(str(cut / "checkpoints"))[-1], "rb").read() == final


def test_tanh_normal_log_prob_is_the_change_of_variables():
    from scipy.stats import norm

    mean, log_std = jnp.array([0.3, -1.0]), jnp.array([-0.5, 0.2])
    dist = TanhNormal(mean, log_std)
    u = jnp.array([0.7, -2.5])
    a = np.tanh(np.asarray(u, np.float64))
    # the density of a = tanh(u), each dimension by a numerical derivative of its CDF
    h = 1e-6
    density = 1.0
    for i in range(2):
        cdf = lambda x: norm.cdf((np.arctanh(x) - float(mean[i])) / math.exp(float(log_std[i])))  # noqa: E731
        density *= (cdf(a[i] + h) - cdf(a[i] - h)) / (2 * h)
    assert float(dist.log_prob(u)) == pytest.approx(math.log(density), abs=1e-4)
    # far out in the tails the log-det stays finite (tanh(20) is 1.0 in float32)
    assert np.isfinite(float(TanhNormal(jnp.zeros(1), jnp.zeros(1)).log_prob(jnp.full(1, 20.0))))


def test_tanh_normal_entropy_estimate_is_unbiased():
    dist = TanhNormal(jnp.array([0.5, -0.2]), jnp.array([0.0, -1.0]))
    keys = jax.random.split(jax.random.key(0), 20_000)
    estimates = jax.vmap(dist.entropy)(keys)
    monte_carlo = -jax.vmap(lambda k: dist.log_prob(dist.sample(k)))(
        jax.random.split(jax.random.key(1), 20_000))
    assert float(estimates.mean()) == pytest.approx(float(monte_carlo.mean()), abs=0.03)
    # bounded actions: the squashed entropy is below the Gaussian's
    gaussian = dist._gaussian().entropy()
    assert float(estimates.mean()) < float(gaussian)


def test_a_squashed_policy_acts_inside_the_bounds_and_learns_from_u():
    env, params = envs.make("Pendulum-v1")  # actions in [-2, 2]
    algo = a2c.make(env, params, a2c.A2CConfig(squash=True, init_log_std=1.0))
    state = algo.init(jax.random.key(0))
    assert float(state.params["policy"]["params"]["log_std"][0]) == pytest.approx(1.0)
    obs = jnp.zeros((1000, 3))
    acts = jax.vmap(lambda o, k: algo.act(state.params, o, k))(
        obs, jax.random.split(jax.random.key(1), 1000))
    assert float(jnp.max(jnp.abs(acts))) <= 2.0 and float(jnp.max(jnp.abs(acts))) > 1.5
    state, metrics = jax.jit(algo.update)(state)
    assert np.isfinite(float(metrics["loss"])) and np.isfinite(float(metrics["entropy"]))


def test_a2c_minibatches_take_one_step_each_over_a_shuffled_pass():
    # Same rollout (same keys); SGD at a small rate: four steps on disjoint quarters (each the
    # mean over its quarter) move the parameters four times as far as one step on the whole.
    env, params = envs.make("CartPole-v1")
    key = jax.random.key(0)
    one = a2c.make(env, params, a2c.A2CConfig(num_envs=8, rollout_len=4, optimizer="sgd",
                                              max_grad_norm=1e9, ent_coef=0.0, lr=1e-4))
    four = a2c.make(env, params, dataclasses.replace(one.config, num_minibatches=4))
    start = one.init(key).params
    s1, _ = jax.jit(one.update)(one.init(key))
    s4, _ = jax.jit(four.update)(four.init(key))
    biases = [(a, b) for a, b, p0 in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s4.params),
                                         jax.tree.leaves(start)) if not np.any(p0)]
    assert biases
    for d1, d4 in biases:  # biases start at 0: the leaf is its own step
        np.testing.assert_allclose(d4, 4 * d1, rtol=2e-2, atol=1e-9)
    assert max(float(jnp.abs(d1).max()) for d1, _ in biases) > 1e-6
    with pytest.raises(ValueError, match="num_minibatches"):
        a2c.make(env, params, a2c.A2CConfig(num_envs=3, rollout_len=5, num_minibatches=4))


def test_reinforce_and_a3c_take_observation_normalisation():
    env, params = envs.make("CartPole-v1")
    r = reinforce.make(env, params, reinforce.ReinforceConfig(num_envs=4, normalize_obs=True))
    s, _ = jax.jit(r.update)(r.init(jax.random.key(0)))
    assert float(s.params["obs_norm"]["count"]) > 4 * 500 - 1
    algo = a3c.make(env, params, a3c.A3CConfig(num_actors=3, envs_per_actor=2, t_max=5,
                                               normalize_obs=True, normalize_rewards=True))
    s, _ = jax.jit(algo.update)(algo.init(jax.random.key(0)))
    # every actor's 2 x 5 observations reached the global statistics, at its push
    assert float(s.params["obs_norm"]["count"]) == pytest.approx(30 + 1e-4)
    assert s.reward_norm["return"].shape == (3, 2)


def test_a3c_does_not_standardise_advantages_by_default():
    assert a3c.A3CConfig().normalize_advantages is False
    assert a3c.A3CConfig().scale_lr is True
