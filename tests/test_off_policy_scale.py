"""The off-policy scale recipe's parts (DDPG, TD3, SAC): the categorical (C51) critic's
projection and loss by hand, its clipped double-Q target, a categorical critic fitting a fixed
return distribution, per-env exploration noise, wide LayerNorm critics, and the recipe's
settings running end to end at a small size with the code a GPU preset runs."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import envs
from jaxrl import losses
from jaxrl.agents import ddpg, off_policy, sac, td3
from jaxrl.networks import QCritic

SUPPORT = jnp.array([0.0, 1.0, 2.0])


def test_projection_by_hand():
    probs = jnp.array([[0.0, 1.0, 0.0],   # all mass at z = 1, moved to 0.5 + 1 = 1.5
                       [0.2, 0.3, 0.5],   # terminal: every atom moves to r = 0.25
                       [0.2, 0.3, 0.5]])  # r = 5: every atom past v_max, clipped to 2
    reward = jnp.array([0.5, 0.25, 5.0])
    discount = jnp.array([1.0, 0.0, 0.9])
    out = losses.categorical_projection(probs, SUPPORT, reward, discount)
    np.testing.assert_allclose(out, [[0.0, 0.5, 0.5], [0.75, 0.25, 0.0], [0.0, 0.0, 1.0]],
                               atol=1e-6)


def test_projection_keeps_mass_and_mean_inside_the_support():
    k = 51
    support = jnp.linspace(-10.0, 10.0, k)
    probs = jax.nn.softmax(jax.random.normal(jax.random.key(0), (64, k)), axis=-1)
    reward = jax.random.uniform(jax.random.key(1), (64,), minval=-0.5, maxval=0.5)
    discount = jnp.full((64,), 0.5)  # 0.5 z + r stays inside [-10, 10]: no clipping
    bonus = jnp.full((64,), 0.3)
    out = losses.categorical_projection(probs, support, reward, discount, bonus)
    np.testing.assert_allclose(out.sum(-1), 1.0, rtol=1e-5)
    assert float(out.min()) >= 0.0
    # the linear split between neighbours keeps the mean exactly: r + d (E z + bonus)
    np.testing.assert_allclose(out @ support, reward + 0.5 * (probs @ support + 0.3), atol=1e-4)


def test_categorical_loss_by_hand():
    logits = jnp.zeros((1, 2))  # p = [0.5, 0.5]
    assert float(losses.categorical_td_loss(logits, jnp.array([[1.0, 0.0]]))) == \
        pytest.approx(np.log(2.0), rel=1e-6)
    # no gradient into the target
    g = jax.grad(lambda t: losses.categorical_td_loss(logits, t))(jnp.array([[1.0, 0.0]]))
    np.testing.assert_allclose(g, 0.0)


def test_categorical_target_takes_the_critic_with_the_smaller_mean_per_sample():
    critics = off_policy.Critics(None, twin=True, support=SUPPORT)
    big = jnp.log(jnp.array([1e-6, 1e-6, 1.0]))  # mean ~2
    small = jnp.log(jnp.array([1.0, 1e-6, 1e-6]))  # mean ~0
    next_out = jnp.stack([jnp.stack([big, small]), jnp.stack([small, big])])  # [2 critics, 2, 3]
    target = critics.target(next_out, jnp.zeros(2), jnp.ones(2))
    np.testing.assert_allclose(target, [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(critics.value(next_out)[:, 0], [2.0, 0.0], atol=1e-5)


def test_a_categorical_critic_fits_a_fixed_return_distribution():
    """Returns of 1 or 3 with equal chance: the critic's distribution puts half its mass at
    each, its mean 2 (a scalar critic would only learn the mean)."""
    support = jnp.linspace(0.0, 4.0, 5)
    critics = off_policy.Critics(QCritic((32,), "relu", True, 5), twin=False, support=support)
    obs, act = jnp.ones((8, 3)), jnp.zeros((8, 1))
    params = critics.init(jax.random.key(0), obs[0], act[0])
    target = jnp.tile(jnp.array([0.0, 0.5, 0.0, 0.5, 0.0]), (8, 1))
    tx = optax.adam(1e-2)
    opt = tx.init(params)
    for _ in range(300):
        g, _ = jax.grad(critics.loss, has_aux=True)(params, {"obs": obs, "action": act}, target)
        u, opt = tx.update(g, opt)
        params = optax.apply_updates(params, u)
    p = jax.nn.softmax(critics.apply(params, obs, act)[0, 0])
    np.testing.assert_allclose(p, [0.0, 0.5, 0.0, 0.5, 0.0], atol=0.02)
    assert float(critics.first(params, obs, act)[0]) == pytest.approx(2.0, abs=0.05)


def _pendulum(make, cfg_cls, **kw):
    env, params = envs.make("Pendulum-v1")
    kw = {"num_envs": 4, "learning_starts": 8, "batch_size": 16, "buffer_size": 64,
          "hidden": (8,), **kw}
    cfg = cfg_cls(**kw)
    return make(env, params, cfg)


def test_per_env_noise_draws_one_std_per_env_in_range_and_redraws_at_episode_ends():
    algo = _pendulum(ddpg.make, ddpg.DDPGConfig, per_env_noise=True, exploration_noise=0.4,
                     exploration_noise_min=0.05, num_envs=64)
    state = algo.init(jax.random.key(0))
    s0 = np.asarray(state.noise_scale)[:, 0]
    assert s0.shape == (64,) and s0.min() >= 0.05 and s0.max() <= 0.4
    assert len(np.unique(s0)) == 64  # one draw per env
    update = jax.jit(algo.update)
    state, _ = update(state)
    np.testing.assert_array_equal(state.noise_scale[:, 0], s0)  # no episode ended yet
    # a Pendulum episode ends at step 200 (truncation): every env redraws there
    for _ in range(199):
        state, _ = update(state)
    s1 = np.asarray(state.noise_scale)[:, 0]
    assert not np.any(s1 == s0) and s1.min() >= 0.05 and s1.max() <= 0.4
    with pytest.raises(ValueError, match="exploration_noise_min"):
        _pendulum(ddpg.make, ddpg.DDPGConfig, per_env_noise=True, exploration_noise=0.1,
                  exploration_noise_min=0.2)


def test_wide_layernorm_critics_and_a_narrow_actor():
    algo = _pendulum(td3.make, td3.TD3Config, critic_hidden=(32, 16), layer_norm=True)
    state = algo.init(jax.random.key(0))
    flat = {jax.tree_util.keystr(p): x.shape
            for p, x in jax.tree_util.tree_leaves_with_path(state.critic)}
    assert any("LayerNorm" in k for k in flat)
    assert any(s == (2, 4, 32) for s in flat.values())  # twin critics: (obs 3 + action 1) -> 32
    assert all("LayerNorm" not in jax.tree_util.keystr(p)
               for p, _ in jax.tree_util.tree_leaves_with_path(state.actor))
    assert state.actor["params"]["Dense_0"]["kernel"].shape == (3, 8)


@pytest.mark.parametrize("make,cfg_cls", [(td3.make, td3.TD3Config), (sac.make, sac.SACConfig),
                                          (ddpg.make, ddpg.DDPGConfig)],
                         ids=["td3", "sac", "ddpg"])
def test_the_scale_recipe_runs_end_to_end_at_a_small_size(make, cfg_cls):
    """The Ant presets' structure (categorical wide LayerNorm critics, n-step, per-env noise
    for the deterministic actors, several gradient steps) on Pendulum at a toy size: finite
    losses, Q-values inside the support, and the same state from the same seed."""
    kw = {"per_env_noise": True} if cfg_cls is not sac.SACConfig else {}
    algo = _pendulum(make, cfg_cls, num_atoms=11, v_min=-50.0, v_max=0.0, critic_hidden=(16,),
                     layer_norm=True, n_step=3, gradient_steps=2, **kw)
    update = jax.jit(algo.update)

    def run(seed):
        state = algo.init(jax.random.key(seed))
        for _ in range(12):
            state, m = update(state)
        return state, m

    state, m = run(0)
    assert np.isfinite(float(m["critic_loss"])) and float(m["critic_loss"]) > 0
    assert -50.0 <= float(m["q_mean"]) <= 0.0
    again, _ = run(0)
    for a, b in zip(jax.tree.leaves(state.critic), jax.tree.leaves(again.critic), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="v_min"):
        _pendulum(make, cfg_cls, num_atoms=11, v_min=1.0, v_max=0.0)
