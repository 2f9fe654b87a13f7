"""Evaluation episodes: the loop stops once every episode has ended, with the same result as
stepping every env for the whole episode limit."""

import jax
import numpy as np

import envs
from envs.wrappers import ClipAction
from jaxrl.evaluate import run_episodes


def _full_length_reference(env, params, act, key, n, max_steps):
    """Every env stepped max_steps times, with the keys run_episodes uses; only the steps
    before each episode's end count."""
    env = ClipAction(env)
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, n), params)
    ret, length = np.zeros(n), np.zeros(n, int)
    alive, term_flag = np.ones(n, bool), np.zeros(n, bool)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    for k in jax.random.split(k_run, max_steps):
        k_act, k_env = jax.random.split(k)
        action = jax.vmap(act, in_axes=(None, 0, 0, None))(None, obs, jax.random.split(k_act, n),
                                                          False)
        obs, state, reward, term, trunc, _ = step(jax.random.split(k_env, n), state, action,
                                                  params)
        ret += np.where(alive, np.asarray(reward), 0.0)
        length += alive
        term_flag |= alive & np.asarray(term)
        alive &= ~np.asarray(term | trunc)
    return ret, length, term_flag


def test_episodes_stop_early_and_equal_a_full_length_run():
    env, params = envs.make("CartPole-v1")
    space = env.action_space(params)

    def act(p, obs, key, greedy):
        return space.sample(key)

    key = jax.random.key(5)
    result = run_episodes(env, params, act, None, key, 8, greedy=False, max_steps=60)
    ret, length, term = _full_length_reference(env, params, act, key, 8, 60)
    np.testing.assert_allclose(np.asarray(result.returns), ret)
    np.testing.assert_array_equal(np.asarray(result.lengths), length)
    np.testing.assert_array_equal(np.asarray(result.terminated), term)
    # Random CartPole episodes last ~22 steps: all ended before the limit, and one that had not
    # ended by 60 steps would show length 60 without termination.
    assert np.all(length < 60) and np.all(term)
    # No pole falls in 5 steps: cut by max_steps, every episode has length 5, not terminated.
    short = run_episodes(env, params, act, None, key, 8, greedy=False, max_steps=5)
    np.testing.assert_array_equal(np.asarray(short.lengths), 5)
    assert not np.any(np.asarray(short.terminated))


def test_greedy_and_sampled_episodes_are_one_program_and_greedy_acts_greedily():
    """`greedy` is an argument of the episode program: one trace (and compile) serves both
    modes, the greedy episodes are those of a policy that always takes its greedy action, and
    the sampled ones those of a policy that always samples."""
    env, params = envs.make("CartPole-v1")
    space = env.action_space(params)
    traces = []

    def act(p, obs, key, greedy):
        traces.append(greedy)
        return (obs[2] + obs[3] > 0).astype(jax.numpy.int32) if greedy else space.sample(key)

    def only(mode):
        return lambda p, obs, key, greedy: act(p, obs, key, mode)

    key = jax.random.key(3)
    greedy = run_episodes(env, params, act, None, key, 8, greedy=True, max_steps=100)
    assert sorted(traces) == [False, True]  # both actions are made in the one trace
    sampled = run_episodes(env, params, act, None, key, 8, greedy=False, max_steps=100)
    assert sorted(traces) == [False, True]  # the second mode did not trace (or compile) again
    for result, mode in ((greedy, True), (sampled, False)):
        alone = run_episodes(env, params, only(mode), None, key, 8, greedy=mode, max_steps=100)
        np.testing.assert_array_equal(np.asarray(result.lengths), np.asarray(alone.lengths))
        np.testing.assert_allclose(np.asarray(result.returns), np.asarray(alone.returns))
    # Pushing toward where the pole falls keeps it up far longer than random actions do.
    assert np.mean(np.asarray(greedy.lengths)) > 2 * np.mean(np.asarray(sampled.lengths))


def test_lunar_lander_endings_by_hand_and_none_for_other_envs():
    from jaxrl.evaluate import EpisodeResult, ending_rates, format_endings

    # Two seeds x three episodes: a landing (+100 last), a crash (-100 last), one at the limit.
    term = np.array([[True, True, False], [True, True, True]])
    last = np.array([[100.0, -100.0, 0.3], [100.0, 100.0, -100.0]])
    result = EpisodeResult(np.zeros((2, 3)), np.full((2, 3), 10), term, last)
    lunar = envs.make("LunarLander-v3")[1]
    rates = ending_rates("LunarLander-v3", result, lunar)
    assert rates == {"landed": [0.3333, 0.6667], "crashed": [0.3333, 0.3333],
                     "time_limit": [0.3333, 0.0]}
    assert format_endings(rates) == "landed 50%, crashed 33%, time limit 17%"
    assert ending_rates("CartPole-v1", result, envs.make("CartPole-v1")[1]) is None


def test_a_gif_says_how_each_of_its_episodes_ended(tmp_path):
    """LunarLander with the engines off: the lander falls and crashes (-100 last) in each
    episode; cut at 20 steps it is still flying (time limit). CartPole has no endings."""
    from types import SimpleNamespace

    import jax.numpy as jnp

    from jaxrl.evaluate import save_episode_gif

    noop = SimpleNamespace(policy_params=lambda s: s, act=lambda p, o, k, greedy: jnp.int32(0))
    env, params = envs.make("LunarLander-v3")
    for limit, want in ((1000, ["crashed", "crashed"]), (20, ["time_limit", "time_limit"])):
        path, ret, length, ends = save_episode_gif(
            env, params.replace(max_steps_in_episode=limit), noop,
            jnp.zeros(1), 0, str(tmp_path / f"{limit}.gif"), jax.random.key(0), max_frames=4,
            episodes=2)
        assert ends == want, (limit, ends, ret, length)
        assert (length < limit) == (want[0] == "crashed")
    env, params = envs.make("CartPole-v1")
    *_, ends = save_episode_gif(env, params, noop, jnp.zeros(1), 0,
                                str(tmp_path / "cp.gif"), jax.random.key(0), max_frames=4)
    assert ends is None
