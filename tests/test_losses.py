"""Losses, returns and distributions against numbers computed by hand (jit and no-jit)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl import losses
from jaxrl.distributions import Categorical, DiagGaussian

JIT = pytest.mark.parametrize("jit", [False, True], ids=["nojit", "jit"])


def maybe_jit(f, jit):
    return jax.jit(f) if jit else f


@JIT
def test_discounted_returns_by_hand(jit):
    # r = [1, 2, 3], gamma 0.5, an episode end after step 1 (discount 0 there), bootstrap 10.
    r = jnp.array([1.0, 2.0, 3.0])
    d = jnp.array([0.5, 0.0, 0.5])
    g = maybe_jit(losses.discounted_returns, jit)(r, d, jnp.float32(10.0))
    # G2 = 3 + 0.5*10 = 8; G1 = 2 + 0*8 = 2; G0 = 1 + 0.5*2 = 2
    np.testing.assert_allclose(g, [2.0, 2.0, 8.0], rtol=1e-6)


@JIT
def test_gae_by_hand_with_truncation_and_termination(jit):
    # Three steps. Step 0 continues; step 1 is truncated (bootstrap from final obs value, but
    # advantages stop there); step 2 terminates (no bootstrap).
    r = jnp.array([1.0, 1.0, 1.0])
    v_tm1 = jnp.array([0.5, 0.4, 0.3])
    v_t = jnp.array([0.4, 2.0, 9.0])  # V(next obs); 2.0 is V(final obs) of the truncated step
    gamma, lam = 0.9, 0.8
    disc = gamma * jnp.array([1.0, 1.0, 0.0])
    cont = jnp.array([1.0, 0.0, 0.0])
    adv, target = maybe_jit(losses.gae_advantages, jit)(r, v_tm1, v_t, disc, cont, lam)
    d2 = 1.0 - 0.3  # terminated: no bootstrap
    d1 = 1.0 + 0.9 * 2.0 - 0.4  # truncated: bootstrap from V(final obs) = 2.0
    d0 = 1.0 + 0.9 * 0.4 - 0.5
    a2, a1 = d2, d1  # the truncated step's advantage does not see step 2 (another episode)
    a0 = d0 + 0.9 * 0.8 * a1
    np.testing.assert_allclose(adv, [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(target, [a0 + 0.5, a1 + 0.4, a2 + 0.3], rtol=1e-6)


@JIT
def test_gae_with_lambda_one_is_the_n_step_return(jit):
    r = jnp.array([1.0, 2.0, 3.0])
    v_tm1 = jnp.zeros(3)
    v_t = jnp.array([0.0, 0.0, 5.0])
    disc = jnp.full(3, 0.5)
    adv, _ = maybe_jit(losses.gae_advantages, jit)(r, v_tm1, v_t, disc, jnp.ones(3), 1.0)
    # n-step returns bootstrapped from V(s_3) = 5: G2 = 3 + 2.5 = 5.5, G1 = 2 + 2.75, G0 = 1 + ..
    np.testing.assert_allclose(adv, [1 + 0.5 * 4.75, 4.75, 5.5], rtol=1e-6)


@JIT
def test_policy_gradient_and_value_losses_by_hand(jit):
    logp = jnp.array([-1.0, -2.0])
    adv = jnp.array([3.0, -1.0])
    mask = jnp.array([1.0, 0.0])
    pg = maybe_jit(losses.policy_gradient_loss, jit)(logp, adv)
    assert float(pg) == pytest.approx(-((-1.0 * 3.0) + (-2.0 * -1.0)) / 2)  # = 0.5
    assert float(losses.policy_gradient_loss(logp, adv, mask)) == pytest.approx(3.0)
    vl = maybe_jit(losses.value_loss, jit)(jnp.array([1.0, 2.0]), jnp.array([0.0, 4.0]))
    assert float(vl) == pytest.approx(0.5 * (1.0 + 4.0) / 2)  # 1.25
    # No gradient flows into the advantages or targets.
    g = jax.grad(lambda a: losses.policy_gradient_loss(logp, a))(adv)
    np.testing.assert_array_equal(g, 0.0)


@JIT
def test_ppo_clip_loss_by_hand(jit):
    ratio = jnp.array([1.5, 0.5, 1.1])
    adv = jnp.array([1.0, 1.0, -2.0])
    loss = maybe_jit(losses.ppo_clip_loss, jit)(ratio, adv, 0.2)
    # min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-2.2, -2.2) = -2.2 -> -(1.2+0.5-2.2)/3
    assert float(loss) == pytest.approx(-(1.2 + 0.5 - 2.2) / 3)


@JIT
def test_q_learning_targets_by_hand(jit):
    q_t = jnp.array([[1.0, 3.0], [2.0, 0.5]])
    r = jnp.array([1.0, -1.0])
    disc = jnp.array([0.9, 0.0])  # the second transition terminated
    t = maybe_jit(losses.q_learning_target, jit)(r, disc, q_t)
    np.testing.assert_allclose(t, [1.0 + 0.9 * 3.0, -1.0])
    q_online = jnp.array([[5.0, 0.0], [0.0, 5.0]])  # picks action 0 then 1
    t2 = losses.double_q_learning_target(r, jnp.array([0.9, 0.9]), q_t, q_online)
    np.testing.assert_allclose(t2, [1.0 + 0.9 * 1.0, -1.0 + 0.9 * 0.5])
    err = losses.td_error(jnp.array([[1.0, 2.0]]), jnp.array([1]), jnp.array([3.5]))
    np.testing.assert_allclose(err, [1.5])


@JIT
def test_n_step_return_by_hand(jit):
    # Three transitions (time-major) of four envs, gamma 0.5. Columns: the episode goes on;
    # truncated at step 1; terminated at step 0; terminated at step 2.
    r = jnp.array([[1.0, 1.0, 1.0, 1.0], [2.0, 2.0, 2.0, 2.0], [4.0, 4.0, 4.0, 4.0]])
    term = jnp.array([[0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 1]])
    done = jnp.array([[0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    ret, disc, last = maybe_jit(losses.n_step_return, jit)(r, term, done, jnp.float32(0.5))
    # 1 + 0.5*2 + 0.25*4 = 3 (bootstrap gamma^3); 1 + 0.5*2 = 2 (truncated: bootstrap gamma^2
    # from its final obs); 1 (terminated: no bootstrap); 3 (terminated at the last step).
    np.testing.assert_allclose(ret, [3.0, 2.0, 1.0, 3.0], rtol=1e-6)
    np.testing.assert_allclose(disc, [0.125, 0.25, 0.0, 0.0], rtol=1e-6)
    np.testing.assert_array_equal(last, [2, 1, 0, 2])
    # n = 1 is the one-step target's discount.
    ret1, disc1, _ = losses.n_step_return(r[:1], term[:1], done[:1], 0.5)
    np.testing.assert_allclose(ret1, r[0])
    np.testing.assert_allclose(disc1, 0.5 * (1 - term[0]))


def test_huber_by_hand():
    x = jnp.array([0.5, -2.0, 3.0])
    np.testing.assert_allclose(losses.huber(x, 1.0), [0.125, 1.5, 2.5])


def test_polyak_by_hand():
    out = losses.polyak({"w": jnp.array([0.0, 10.0])}, {"w": jnp.array([1.0, 0.0])}, 0.1)
    np.testing.assert_allclose(out["w"], [0.1, 9.0])


def test_normalize_ignores_masked_entries():
    x = jnp.array([1.0, 3.0, 100.0])
    out = losses.normalize(x, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(out[:2], [-1.0, 1.0], rtol=1e-5)


def test_categorical_by_hand():
    d = Categorical(jnp.log(jnp.array([0.25, 0.75])))
    assert float(d.log_prob(jnp.int32(1))) == pytest.approx(np.log(0.75))
    assert float(d.entropy()) == pytest.approx(-(0.25 * np.log(0.25) + 0.75 * np.log(0.75)))
    assert int(d.mode()) == 1
    samples = jax.vmap(d.sample)(jax.random.split(jax.random.key(0), 20000))
    assert abs(float(samples.mean()) - 0.75) < 0.02


def test_gaussian_by_hand():
    d = DiagGaussian(jnp.array([0.0, 1.0]), jnp.log(jnp.array([1.0, 2.0])))
    x = jnp.array([1.0, 1.0])
    expected = (-0.5 * 1.0 - 0.5 * np.log(2 * np.pi)) + (-np.log(2.0) - 0.5 * np.log(2 * np.pi))
    assert float(d.log_prob(x)) == pytest.approx(expected, rel=1e-6)
    h = 0.5 * np.log(2 * np.pi * np.e * 1.0) + 0.5 * np.log(2 * np.pi * np.e * 4.0)
    assert float(d.entropy()) == pytest.approx(h, rel=1e-6)
    s = jax.vmap(d.sample)(jax.random.split(jax.random.key(0), 20000))
    np.testing.assert_allclose(s.std(0), [1.0, 2.0], rtol=0.03)


class _TableQ:
    """Q(s) = row s of a table: one-hot observations pick a row."""

    @staticmethod
    def apply(params, obs):
        return obs @ params


def test_dqn_loss_with_a_reward_scale_by_hand():
    from jaxrl.agents.dqn import dqn_loss

    table = jnp.array([[0.0, 1.0], [2.0, 4.0]])  # Q(s0) = (0, 1), Q(s1) = (2, 4)
    s0, s1 = jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0])
    # Two transitions s0 -a1-> s1: a +150 reward that goes on (gamma 0.5), a -200 that ends it.
    batch = {"obs": jnp.stack([s0, s0]), "next_obs": jnp.stack([s1, s1]),
             "action": jnp.array([1, 1]), "reward": jnp.array([150.0, -200.0]),
             "discount": jnp.array([0.5, 0.0])}

    def loss(scale, kind):
        return float(dqn_loss(_TableQ, table, table, batch, False, kind, reward_scale=scale)[0])

    # Unscaled: targets 150 + 0.5*4 = 152 and -200; errors 151 and -201, both in Huber's linear
    # part: (150.5 + 200.5) / 2.
    assert loss(1.0, "huber") == pytest.approx((150.5 + 200.5) / 2)
    # Scaled by 0.01: targets 1.5 + 2 = 3.5 and -2; errors 2.5 and -3: (2.0 + 2.5) / 2.
    assert loss(0.01, "huber") == pytest.approx((2.0 + 2.5) / 2)
    # By 0.002: errors 0.3 + 2 - 1 = 1.3 and -0.4 - 1 = -1.4; Huber (0.8 + 0.9) / 2, MSE halves
    # their squares.
    assert loss(0.002, "huber") == pytest.approx((0.8 + 0.9) / 2)
    assert loss(0.002, "mse") == pytest.approx((0.5 * 1.3**2 + 0.5 * 1.4**2) / 2)


def test_dqn_loss_weighs_each_item_by_its_importance_weight_by_hand():
    from jaxrl.agents.dqn import dqn_loss

    table = jnp.array([[0.0, 1.0], [2.0, 4.0]])
    s0, s1 = jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0])
    batch = {"obs": jnp.stack([s0, s0]), "next_obs": jnp.stack([s1, s1]),
             "action": jnp.array([1, 1]), "reward": jnp.array([2.0, -1.0]),
             "discount": jnp.array([0.5, 0.0]), "weight": jnp.array([1.0, 0.25])}
    loss, aux = dqn_loss(_TableQ, table, table, batch, False, "huber")
    # Targets 2 + 0.5*4 = 4 and -1; errors 3 and -2 (Huber 2.5 and 1.5), weighted 1 and 1/4.
    assert float(loss) == pytest.approx((2.5 + 0.25 * 1.5) / 2)
    np.testing.assert_allclose(aux["td_abs"], [3.0, 2.0])  # the new priorities, unweighted


def test_dqn_prioritized_replay_keeps_a_priority_per_filled_slot():
    """After some updates: every filled slot has a priority (a replayed one |TD error| + 1e-6,
    a new one the largest yet), the empty ones 0; the largest yet is at least the initial 1;
    the importance-sampling exponent rises linearly from priority_beta to 1."""
    import envs
    from jaxrl.agents import dqn

    env, env_params = envs.make("CartPole-v1")
    updates = 40
    cfg = dqn.DQNConfig(num_envs=4, buffer_size=256, learning_starts=32, batch_size=16,
                        gradient_steps=2, hidden=(16, 16), prioritized=True, priority_beta=0.5)
    algo = dqn.make(env, env_params, cfg, total_steps=updates * 4)
    state, metrics = jax.jit(lambda s: jax.lax.scan(lambda s, _: algo.update(s), s, None,
                                                    updates))(algo.init(jax.random.key(0)))
    p, size = np.asarray(state.priorities.p), int(state.buffer.size)
    assert size == 160 and (p[:size] > 0).all() and (p[size:] == 0).all()
    assert float(state.priorities.max) >= 1.0 and p.max() <= float(state.priorities.max)
    # Replayed slots got their TD errors: not all priorities are still the entry value.
    assert len(np.unique(p[:size])) > 10
    np.testing.assert_allclose(metrics["priority_beta"],
                               0.5 + 0.5 * np.arange(updates) / updates, rtol=1e-5)
    with pytest.raises(ValueError, match="one-step targets"):
        dqn.make(env, env_params, dataclasses.replace(cfg, n_step=3), total_steps=160)
    # Without the flag its exponents would do nothing: refused, not ignored.
    with pytest.raises(ValueError, match="add --prioritized"):
        dqn.make(env, env_params, dataclasses.replace(cfg, prioritized=False), total_steps=160)


def test_prioritized_replay_never_draws_a_reset_step():
    """A batch env's reset steps (mask 0, as Atari's) enter at priority 0 and so are never
    drawn; the other filled slots keep priorities > 0. Env 0 of this CartPole batch env marks
    every step a reset step."""
    import envs
    from jaxrl import replay
    from jaxrl.agents import dqn
    from jaxrl.rollout import VecEnv

    env, env_params = envs.make("CartPole-v1")

    class EnvZeroResets(VecEnv):
        host_state = True  # as a batch env with host state (Atari) would be

        def __init__(self):
            super().__init__(env, env_params, 4)
            self.masks_steps = True

        def step(self, key, state, action):
            obs, state, reward, term, trunc, info = super().step(key, state, action)
            return obs, state, reward, term, trunc, {**info, "valid": jnp.arange(4) > 0}

    updates = 40
    cfg = dqn.DQNConfig(num_envs=4, buffer_size=256, learning_starts=32, batch_size=16,
                        gradient_steps=2, hidden=(16, 16), prioritized=True)
    algo = dqn.make(EnvZeroResets(), env_params, cfg, total_steps=updates * 4)
    state = jax.jit(lambda s: jax.lax.scan(lambda s, _: algo.update(s), s, None, updates)[0])(
        algo.init(jax.random.key(0)))
    mask = np.asarray(state.buffer.data["mask"])
    p, size = np.asarray(state.priorities.p), int(state.buffer.size)
    assert size == 160 and mask[:size].sum() == 120  # a quarter of the slots are reset steps
    assert (p[:size][mask[:size] == 0] == 0).all() and (p[:size][mask[:size] == 1] > 0).all()
    # And so no draw lands on one, whatever the key.
    idx, _ = replay.sample_prioritized(state.buffer, state.priorities.p, jax.random.key(1),
                                       4096, cfg.priority_alpha)
    assert mask[np.asarray(idx)].min() == 1
    np.testing.assert_array_equal(
        dqn.masked_priority(jnp.array([2.0, 3.0]), {"mask": jnp.array([1.0, 0.0])}), [2.0, 0.0])
    assert dqn.masked_priority(2.5, {"reward": jnp.zeros(2)}) == 2.5  # no mask: as written


def test_the_layer_norm_q_net_normalises_each_hidden_layer():
    from jaxrl.agents.dqn import DQNConfig, make_q_net

    obs = jax.random.normal(jax.random.key(0), (5, 8))
    nets = {ln: make_q_net(DQNConfig(hidden=(32, 16), layer_norm=ln), 4, (8,)) for ln in (0, 1)}
    params = {ln: net.init(jax.random.key(1), obs[0]) for ln, net in nets.items()}
    assert sorted(params[1]["params"]) == ["Dense_0", "Dense_1", "Dense_2", "LayerNorm_0",
                                           "LayerNorm_1"]
    assert sorted(params[0]["params"]) == ["Dense_0", "Dense_1", "Dense_2"]
    # Dense biases start at 0, so at initialisation scaling the input scales every plain hidden
    # layer (ReLU is positively homogeneous) and is undone by each LayerNorm.
    q = {ln: (nets[ln].apply(params[ln], obs), nets[ln].apply(params[ln], 100.0 * obs))
         for ln in (0, 1)}
    np.testing.assert_allclose(q[1][1], q[1][0], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(q[0][1], 100.0 * q[0][0], rtol=1e-4, atol=1e-5)
    # Off by default: the config's default builds the plain network.
    assert not DQNConfig().layer_norm


@pytest.mark.parametrize("double", [False, True], ids=["dqn", "double"])
def test_dqn_loss_in_stacked_or_fused_forward_passes_equals_separate_passes(double):
    from jaxrl.agents.dqn import dqn_loss
    from jaxrl.networks import QNet

    net = QNet(3, (8, 8))
    k = jax.random.split(jax.random.key(0), 6)
    params, target = net.init(k[0], jnp.zeros(4)), net.init(k[1], jnp.zeros(4))
    batch = {"obs": jax.random.normal(k[2], (5, 4)), "next_obs": jax.random.normal(k[3], (5, 4)),
             "action": jax.random.randint(k[4], (5,), 0, 3),
             "reward": jax.random.normal(k[5], (5,)),
             "terminated": jnp.array([0.0, 1.0, 0.0, 0.0, 1.0])}
    batch["discount"] = 0.9 * (1 - batch["terminated"])

    def by_hand(p):  # the textbook loss, each net applied on its own
        q, q_next = net.apply(p, batch["obs"]), net.apply(target, batch["next_obs"])
        a_next = (jnp.argmax(net.apply(p, batch["next_obs"]), -1) if double
                  else jnp.argmax(q_next, -1))
        y = batch["reward"] + 0.9 * (1 - batch["terminated"]) * q_next[jnp.arange(5), a_next]
        err = jax.lax.stop_gradient(y) - q[jnp.arange(5), batch["action"]]
        return jnp.mean(0.5 * err**2)

    want, want_grad = jax.value_and_grad(by_hand)(params)
    q_t = net.apply(target, batch["next_obs"])  # fused: the target's pass, made before the loss
    for stacked, fused in ((False, False), (True, False), (False, True), (True, True)):
        f = lambda p: dqn_loss(net, p, target, batch, double, "mse", stacked,  # noqa: E731
                               q_t=q_t if fused else None)[0]
        got, grad = jax.value_and_grad(f)(params)
        np.testing.assert_allclose(got, want, rtol=1e-6)
        jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
                     grad, want_grad)


def test_dqn_updates_fused_or_unrolled_equal_the_plain_ones():
    """`fused_forward` batches the same Q-values into fewer passes (the target's for all TD
    steps of an update at once) and `unroll_gradient_steps` writes the TD steps out without a
    loop: 30 updates of 3 TD steps, past learning_starts, give the same parameters and losses
    as the plain updates, up to float rounding (XLA fuses each program differently; over
    10,000s of updates the runs drift apart, as any rounding change makes them)."""
    import envs
    from jaxrl.agents import dqn

    env, env_params = envs.make("CartPole-v1")

    def run(fused, unrolled=False):
        cfg = dqn.DQNConfig(num_envs=4, learning_starts=32, batch_size=16, gradient_steps=3,
                            hidden=(16, 16), tau=0.5, fused_forward=fused,
                            unroll_gradient_steps=unrolled)
        algo = dqn.make(env, env_params, cfg, total_steps=1_000)
        state = algo.init(jax.random.key(0))
        state, metrics = jax.lax.scan(lambda s, _: algo.update(s), state, None, 30)
        return state.params, metrics["loss"]

    run = jax.jit(run, static_argnums=(0, 1))
    p_plain, loss_plain = run(False)
    assert float(jnp.sum(loss_plain > 0)) >= 20  # most updates learned
    for p_other, loss_other in (run(True), run(False, True)):
        np.testing.assert_allclose(loss_other, loss_plain, rtol=1e-4, atol=1e-6)
        jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5),
                     p_other, p_plain)


def test_dqn_anneal_lr_decays_the_rate_linearly_to_zero_over_the_run():
    """`anneal_lr`: update u of a run of N uses lr (1 - u/N), logged as "lr"; the TD steps
    take it (the parameters differ from a constant-rate run's once learning starts)."""
    import envs
    from jaxrl.agents import dqn

    env, env_params = envs.make("CartPole-v1")
    updates, lr = 30, 1e-3

    def run(anneal):
        cfg = dqn.DQNConfig(num_envs=4, learning_starts=32, batch_size=16, gradient_steps=2,
                            hidden=(16, 16), lr=lr, anneal_lr=anneal)
        algo = dqn.make(env, env_params, cfg, total_steps=updates * 4)
        state, metrics = jax.lax.scan(lambda s, _: algo.update(s), algo.init(jax.random.key(0)),
                                      None, updates)
        return state.params, metrics["lr"]

    run = jax.jit(run, static_argnums=0)
    p_anneal, lrs = run(True)
    np.testing.assert_allclose(lrs, lr * (1 - np.arange(updates) / updates), rtol=1e-5)
    p_const, flat = run(False)
    np.testing.assert_allclose(flat, np.full(updates, lr), rtol=1e-6)
    assert not np.allclose(jax.tree.leaves(p_anneal)[0], jax.tree.leaves(p_const)[0])


@pytest.mark.parametrize("algo_name,env_id", [("dqn", "CartPole-v1"), ("ddpg", "Pendulum-v1")])
def test_n_step_minibatches_of_a_real_buffer_match_a_python_loop(algo_name, env_id):
    """An agent's n-step minibatch, against the same sums written as a loop over its buffer:
    3 steps, episodes cut at 7 (Pendulum) or 15 (CartPole) steps (truncation) and, for
    CartPole, ended by its own termination, so that windows cross both kinds of end."""
    import envs
    from jaxrl.agents import ddpg, dqn
    from jaxrl.agents.common import replay_batch

    env, env_params = envs.make(env_id)
    env_params = env_params.replace(max_steps_in_episode=7 if env_id == "Pendulum-v1" else 15)
    n, num_envs, gamma = 3, 4, 0.9
    mod = dqn if algo_name == "dqn" else ddpg
    cfg_cls = mod.DQNConfig if algo_name == "dqn" else mod.DDPGConfig
    cfg = cfg_cls(num_envs=num_envs, n_step=n, buffer_size=999, learning_starts=10_000,
                  batch_size=16, hidden=(8,), gamma=gamma)
    algo = mod.make(env, env_params, cfg, total_steps=1_000)
    state = jax.lax.scan(lambda s, _: (algo.update(s)[0], None), algo.init(jax.random.key(0)),
                         None, 40)[0]
    buf = state.buffer
    assert buf.capacity == 1000  # rounded up to a multiple of num_envs
    batch = replay_batch(buf, jax.random.key(1), 512, n, num_envs, jnp.float32(gamma))
    data = jax.tree.map(np.asarray, buf.data)
    filled = int(buf.size)
    seen = set()
    for b in range(512):
        slot = int(np.flatnonzero(np.all(data["obs"][:filled] == np.asarray(batch["obs"][b]),
                                         axis=-1))[0])
        assert slot + (n - 1) * num_envs < filled  # its env's next n-1 transitions are stored
        ret, k = 0.0, 0
        while True:
            i = slot + k * num_envs
            ret += gamma ** k * data["reward"][i]
            if data["done"][i] or k == n - 1:
                break
            k += 1
        want_disc = gamma ** (k + 1) * (1.0 - data["terminated"][i])
        np.testing.assert_allclose(batch["reward"][b], ret, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(batch["discount"][b], want_disc, rtol=1e-5)
        np.testing.assert_array_equal(batch["next_obs"][b], data["next_obs"][i])
        np.testing.assert_array_equal(batch["action"][b], data["action"][slot])
        seen.add((k, bool(data["terminated"][i])))
    # full windows, windows cut short by a truncation, and (CartPole) by a termination
    assert {(2, False), (1, False), (0, False)} <= seen, seen
    assert any(term for _, term in seen) == (env_id == "CartPole-v1"), seen
