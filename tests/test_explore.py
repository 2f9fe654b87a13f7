"""DQN's temporally-extended epsilon-greedy exploration (`explore_mu`): the duration law, one step
of the option logic by hand, and a real agent's buffer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl.agents import dqn


@pytest.mark.parametrize("mu", [2.0, 3.0])
def test_durations_follow_their_tail_law(mu):
    """P(n >= k) = k^(1 - mu), within 4 standard errors over 400,000 draws; n >= 1, capped."""
    n = np.asarray(jax.jit(dqn.explore_duration, static_argnums=(1,))(
        jax.random.key(0), (400_000,), mu))
    assert n.min() == 1 and n.max() <= dqn.MAX_EXPLORE_STEPS
    for k in (1, 2, 4, 25, 100):
        p = k ** (1.0 - mu)
        se = np.sqrt(p * (1 - p) / n.size) + 1e-12
        assert abs(np.mean(n >= k) - p) < 4 * se + 1e-9, (k, np.mean(n >= k), p)
    # mu = 2: half the options last exactly one step (floor(1/u) = 1 for u in (1/2, 1]).
    if mu == 2.0:
        assert abs(np.mean(n == 1) - 0.5) < 0.005


def test_one_step_of_the_options_by_hand():
    """Four envs: 0 and 3 are mid-option (they take their held action; the count goes down),
    1 and 2 are free. At eps 0 the free ones act greedily; at eps 1 they start options."""
    greedy = jnp.array([0, 1, 2, 3], jnp.int32)
    state = dqn.Explore(action=jnp.array([3, 3, 0, 0], jnp.int32),
                        steps_left=jnp.array([2, 0, 0, 1], jnp.int32))
    key = jax.random.key(1)

    def step(eps):
        action, after = dqn.explore_actions(key, greedy, state, eps, 2.0, 4)
        return np.asarray(action), jax.tree.map(np.asarray, after)

    action, after = step(0.0)
    np.testing.assert_array_equal(action, [3, 1, 2, 0])
    np.testing.assert_array_equal(after.steps_left, [1, 0, 0, 0])
    np.testing.assert_array_equal(after.action[[0, 3]], [3, 0])

    action, after = step(1.0)
    np.testing.assert_array_equal(action[[0, 3]], [3, 0])
    np.testing.assert_array_equal(after.steps_left[[0, 3]], [1, 0])
    # The new options' actions are what the env took and what it holds; the count is n - 1.
    np.testing.assert_array_equal(after.action[[1, 2]], action[[1, 2]])
    assert np.all((action >= 0) & (action < 4)) and np.all(after.steps_left[[1, 2]] >= 0)
    k_start, k_action, k_len = jax.random.split(key, 3)
    want = np.asarray(dqn.explore_duration(k_len, (4,), 2.0))[[1, 2]] - 1
    np.testing.assert_array_equal(after.steps_left[[1, 2]], want)


def _buffer_actions(explore_mu):
    """Actions of 4 CartPole envs over 300 updates at epsilon 1 (all exploration): [T, 4], with
    the episode ends [T, 4] (all terminations: no episode reaches the 500-step limit)."""
    import envs

    env, env_params = envs.make("CartPole-v1")
    cfg = dqn.DQNConfig(num_envs=4, buffer_size=1_200, learning_starts=1_200, hidden=(8,),
                        eps_start=1.0, eps_end=1.0, explore_mu=explore_mu)
    algo = dqn.make(env, env_params, cfg, total_steps=1_200)

    @jax.jit
    def run():
        state = algo.init(jax.random.key(0))
        state, _ = jax.lax.scan(lambda s, _: algo.update(s), state, None, 300)
        return state.buffer.data

    data = run()
    ends = np.asarray(data["terminated"]) > 0
    return np.asarray(data["action"]).reshape(300, 4), ends.reshape(300, 4)


def test_an_agent_holds_its_exploratory_actions():
    """Plain epsilon-greedy at eps 1 repeats the last action half the time (two actions);
    with mu = 2 an env repeats it far more often. A repeat is P(the option goes on) + P(a new
    one draws the same action): here ~0.5 + 0.5 * 0.5 * (1 - 1 / E[n]) > 0.75."""
    def repeat_rate(explore_mu):
        actions, ends = _buffer_actions(explore_mu)
        same = actions[1:] == actions[:-1]
        within = ~ends[:-1]  # both steps in one episode
        return same[within].mean()

    plain, extended = repeat_rate(0.0), repeat_rate(2.0)
    assert abs(plain - 0.5) < 0.05
    assert extended > 0.75, extended


def test_a_bad_mu_is_refused():
    import envs

    env, env_params = envs.make("CartPole-v1")
    with pytest.raises(ValueError, match="explore_mu must be 0"):
        dqn.make(env, env_params, dqn.DQNConfig(explore_mu=0.5), total_steps=100)


def test_mu_is_static_not_a_swept_hyper_parameter():
    """explore_mu decides what state DQN keeps, so it is no hyper-parameter leaf (a run without
    it restores from checkpoints written before it existed) and --sweep refuses it."""
    from jaxrl.agents.common import hyperparams
    from jaxrl.config import ConfigError, validate
    from jaxrl.flags import parse_args

    assert "explore_mu" not in hyperparams(dqn.DQNConfig()) and "lr" in hyperparams(dqn.DQNConfig())
    for name, refused in (("explore_mu", True), ("lr", False)):
        run, cfg, _ = parse_args(["--algo", "dqn", "--env", "CartPole-v1", "--sweep",
                                  f"{name}=2.0,3.0"])
        if refused:
            with pytest.raises(ConfigError, match="only float hyper-parameters"):
                validate(run, cfg)
        else:
            validate(run, cfg)
