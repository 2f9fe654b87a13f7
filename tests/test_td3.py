"""TD3 = DDPG's machinery with twin critics, target smoothing and a delayed actor: the twin
critic loss and the min-target by hand, the smoothing noise's clip, and the update schedule."""

import jax
import jax.numpy as jnp
import numpy as np

import envs
from jaxrl.agents import off_policy, td3
from jaxrl.networks import QCritic


class _Linear:
    """A stand-in critic with a closed form: Q_w(s, a) = w * (s + a) (one weight per critic)."""

    def init(self, key, obs, action):
        return {"w": jnp.float32(1.0)}

    def apply(self, params, obs, action):
        return params["w"] * (obs.sum(-1) + action.sum(-1))


def test_twin_critic_loss_and_min_target_by_hand():
    critics = off_policy.Critics(_Linear(), twin=True)
    params = {"w": jnp.array([1.0, 2.0])}  # two critics: Q1 = s + a, Q2 = 2 (s + a)
    obs, act = jnp.array([[1.0], [2.0]]), jnp.array([[0.0], [1.0]])
    q = critics.all(params, obs, act)
    np.testing.assert_allclose(q, [[1.0, 3.0], [2.0, 6.0]])
    np.testing.assert_allclose(jnp.min(q, axis=0), [1.0, 3.0])  # the target takes the minimum
    # The critic DDPG's and TD3's actor climbs: the first, from its own parameters alone.
    np.testing.assert_allclose(critics.first(params, obs, act), [1.0, 3.0])
    target = jnp.array([0.0, 1.0])
    loss, m = critics.loss(params, {"obs": obs, "action": act}, target)
    # Q1: 0.5 * mean((1-0)^2, (3-1)^2) = 1.25; Q2: 0.5 * mean((2-0)^2, (6-1)^2) = 7.25; sum 8.5
    np.testing.assert_allclose(loss, 8.5, rtol=1e-6)
    np.testing.assert_allclose(m["q_mean"], 2.0)  # reported for the first critic
    single = off_policy.Critics(_Linear(), twin=False)
    loss1, _ = single.loss({"w": jnp.float32(1.0)}, {"obs": obs, "action": act}, target)
    np.testing.assert_allclose(loss1, 1.25, rtol=1e-6)  # DDPG: the one critic's loss


def test_twin_critics_are_initialised_apart():
    critics = off_policy.Critics(QCritic((8,), "relu"), twin=True)
    params = critics.init(jax.random.key(0), jnp.zeros(3), jnp.zeros(1))
    leaves = jax.tree.leaves(params)
    assert all(x.shape[0] == 2 for x in leaves)
    assert any(not np.allclose(x[0], x[1]) for x in leaves)


def _algo(**kw):
    env, params = envs.make("Pendulum-v1")
    cfg = td3.TD3Config(num_envs=2, learning_starts=4, batch_size=4, buffer_size=64,
                        hidden=(8,), **kw)
    return td3.make(env, params, cfg)


def test_the_actor_and_targets_move_every_second_critic_step():
    algo = _algo(gradient_steps=1)
    state = algo.init(jax.random.key(0))
    update = jax.jit(algo.update)
    for _ in range(2):  # fill the buffer past learning_starts (2 envs per update)
        state, _ = update(state)
    moved = []
    for _ in range(4):
        before = state
        state, _ = update(state)
        changed = lambda a, b: not all(  # noqa: E731
            np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
        moved.append((changed(state.critic, before.critic), changed(state.actor, before.actor),
                      changed(state.critic_target, before.critic_target)))
    # Global critic steps 0, 1, 2, 3 (updates 2..5 with one step each): critic every step, the
    # actor and targets on even steps only.
    assert [m[0] for m in moved] == [True] * 4
    assert [m[1] for m in moved] == [True, False, True, False]
    assert [m[2] for m in moved] == [True, False, True, False]


def _critic_after_learning(**kw):
    algo = _algo(**kw)
    state = algo.init(jax.random.key(1))
    update = jax.jit(algo.update)
    for _ in range(4):
        state, metrics = update(state)
    assert np.isfinite(float(metrics["critic_loss"]))
    return jax.tree.leaves(state.critic)


def test_target_smoothing_noise_is_clipped():
    # With a zero clip any noise std gives the same targets (the same keys are drawn either way);
    # with a positive clip the std matters.
    a = _critic_after_learning(target_noise=0.2, target_noise_clip=0.0)
    b = _critic_after_learning(target_noise=5.0, target_noise_clip=0.0)
    c = _critic_after_learning(target_noise=5.0, target_noise_clip=0.5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_grouped_delayed_steps_equal_the_masked_ones(monkeypatch):
    """With gradient_steps a multiple of policy_delay, the scan runs over groups whose first
    step moves the actor and the targets and whose others move the critic alone: after updates
    that straddle the learning start, every leaf of the state equals the masked update's (each
    step computing the actor's move and a mask keeping it on even steps only) up to XLA's
    rounding of the other program in the last bits (relative differences ~1e-7 on this CPU),
    and so does the critic loss reported; the actor loss is the mean over the steps the actor
    moved."""
    from jaxrl.agents import ddpg

    def run(grouped, **kw):
        monkeypatch.setattr(ddpg, "GROUP_DELAYED", grouped)
        algo = _algo(**kw)
        state = algo.init(jax.random.key(3))
        update = jax.jit(algo.update)
        metrics = []
        for _ in range(5):
            state, m = update(state)
            metrics.append(m)
        return state, metrics

    for steps in (2, 4):
        masked, m_masked = run(False, gradient_steps=steps)
        grouped, m_grouped = run(True, gradient_steps=steps)
        assert int(grouped.updates) == 5 and int(grouped.buffer.size) == 10
        for x, y in zip(jax.tree.leaves(masked), jax.tree.leaves(grouped), strict=True):
            if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
                x, y = jax.random.key_data(x), jax.random.key_data(y)
            if jnp.issubdtype(x.dtype, jnp.floating):  # another program: XLA's last bits
                np.testing.assert_allclose(x, y, rtol=2e-5, atol=1e-8)
            else:
                np.testing.assert_array_equal(x, y)
        np.testing.assert_allclose([m["critic_loss"] for m in m_masked],
                                   [m["critic_loss"] for m in m_grouped], rtol=2e-5)
        assert float(m_grouped[-1]["critic_loss"]) > 0.0
        assert m_grouped[-1].keys() == m_masked[-1].keys()  # the actor's loss too
        assert np.isfinite(float(m_grouped[-1]["actor_loss"]))
    # gradient_steps 3 is not a multiple of 2: the masked path either way, the same program,
    # so bit for bit the same states.
    on, _ = run(True, gradient_steps=3)
    off, _ = run(False, gradient_steps=3)
    assert int(on.updates) == 5
    for x, y in zip(jax.tree.leaves(off), jax.tree.leaves(on), strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(x, y)
