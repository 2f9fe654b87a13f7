"""The Brax adapter's contract on a tiny Ant batch (MJX, the default backend), and short DDPG and
A2C runs on Brax's trivial `fast` env that move (its reward is the position; pushing forward
more often than a random policy is learning)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.brax import BraxEnv

N = 4


@pytest.fixture(scope="module")
def ant():
    env, params = envs.make("brax-ant", max_steps_in_episode=5)
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    return env, params, reset, step


def test_spaces_and_fresh_resets(ant):
    env, params, reset, _ = ant
    assert env.observation_space(params).shape == (27,)
    assert env.action_space(params).shape == (8,)
    obs, state = reset(jax.random.split(jax.random.key(0), N), params)
    obs = np.asarray(obs)
    assert obs.shape == (N, 27) and np.all(np.isfinite(obs))
    # Brax's reset noise (0.1) differs per key: no two initial states alike.
    assert len({tuple(np.round(o, 6)) for o in obs}) == N
    z0 = float(env.brax_env(params).sys.init_q[2])  # the model's torso height
    assert np.all(np.abs(obs[:, 0] - z0) <= 0.1 + 1e-6)  # plus Brax's uniform reset noise


def test_the_observation_space_compiles_almost_nothing():
    """Brax's `observation_size` runs the env's reset op by op (the Hopper: 764 small XLA
    compiles, the Ant ~1,000); the adapter reads the shape from an abstract evaluation, and
    only the Box's own bounds compile (3 measured)."""
    import jax.monitoring

    env, params = envs.make("brax-hopper")
    env.brax_env(params)  # building the MJX model itself puts arrays on the device
    compiles, listening = [], [True]

    def listen(event, duration, **kwargs):
        if listening[0] and event.endswith("backend_compile_duration"):
            compiles.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        shape = env.observation_space(params).shape
    finally:
        listening[0] = False
    assert shape == (11,) and env.action_space(params).shape == (3,)  # Brax's Hopper
    assert len(compiles) < 10, len(compiles)


def test_truncation_at_the_limit_then_a_fresh_initial_state(ant):
    env, params, reset, step = ant
    obs, state = reset(jax.random.split(jax.random.key(1), N), params)
    start = np.asarray(obs)
    for t in range(5):
        obs, state, reward, terminated, truncated, info = step(
            jax.random.split(jax.random.key(10 + t), N), state, jnp.zeros((N, 8)), params)
        assert not np.any(terminated)
        assert np.all(np.asarray(truncated) == (t == 4))
    final, obs = np.asarray(info["final_obs"]), np.asarray(obs)
    assert not np.allclose(final, obs)  # the returned obs belongs to the next episode
    assert np.all(np.asarray(state.time) == 0)
    # A fresh draw, not a replay of the first initial state (Brax's AutoResetWrapper would).
    assert not np.allclose(obs, start)


def test_an_unhealthy_ant_terminates_not_truncates(ant):
    env, params, reset, step = ant
    obs, state = reset(jax.random.split(jax.random.key(2), N), params)
    ps = state.brax.pipeline_state
    # Brax's Ant is unhealthy when its torso leaves z in [0.2, 1.0]: lift it to 3 m.
    high = ps.replace(qpos=ps.qpos.at[:, 2].set(3.0))
    state = state.replace(brax=state.brax.replace(pipeline_state=high))
    obs, state, reward, terminated, truncated, info = step(
        jax.random.split(jax.random.key(3), N), state, jnp.zeros((N, 8)), params)
    assert np.all(np.asarray(terminated)) and not np.any(np.asarray(truncated))
    assert np.all(np.asarray(info["final_obs"])[:, 0] > 2.9)  # the lifted torso's height
    z0 = float(env.brax_env(params).sys.init_q[2])
    assert np.all(np.abs(np.asarray(obs)[:, 0] - z0) <= 0.1 + 1e-6)  # reset in the same step


def test_bad_backend_and_id_give_one_line_errors():
    # envs.make checks the params (what the CLI's validation calls), before anything is built ...
    with pytest.raises(ValueError, match="param 'backend' of brax-fast must be one of mjx"):
        envs.make("brax-fast", backend="nope")
    # ... and params built by hand meet the same check where the Brax env is made.
    env, params = envs.make("brax-fast")
    with pytest.raises(ValueError, match="unknown Brax backend 'nope'"):
        env.observation_space(params.replace(backend="nope"))
    with pytest.raises(ValueError, match="unknown Brax env"):
        BraxEnv("brax-nope")


def _greedy_return(algo, extra, total_steps, num_seeds=2):
    from jaxrl.flags import parse_args
    from jaxrl.run import train

    argv = ["--algo", algo, "--env", "brax-fast", "--env-param", "max_steps_in_episode=50",
            "--num-seeds", str(num_seeds), "--total-steps", str(total_steps), "--eval-episodes",
            "2", *extra]
    run, cfg, _ = parse_args(argv)
    return np.array(train(run, cfg, quiet=True)["eval_return_per_seed"])


def _random_return(episode_len=50, episodes=64):
    env, params = envs.make("brax-fast", max_steps_in_episode=episode_len)
    rng = np.random.default_rng(0)
    pos = np.zeros(episodes)
    vel = np.zeros(episodes)
    ret = np.zeros(episodes)
    for _ in range(episode_len):  # the fast env's own dynamics, dt = 0.02
        vel += (rng.uniform(-1, 1, episodes) > 0) * 0.02
        pos += vel * 0.02
        ret += pos
    return ret.mean()


# DDPG: the fast env pushes when the action is > 0, a step in the action, so the critic's action
# gradient vanishes away from 0 and an actor that drifts negative early stays there: about half
# the seeds find the push (measured over 12 seeds and 4 settings). A slower actor (the critic
# leads) and wide exploration; at least one of 4 seeds must learn it. A2C: both seeds.
@pytest.mark.parametrize("algo,extra,steps,seeds,needed", [
    ("ddpg", ["--learning-starts", "500", "--num-envs", "8", "--exploration-noise", "0.5",
              "--actor-lr", "1e-4", "--seed", "1"], 4000, 4, 1),
    ("a2c", ["--num-envs", "16"], 20000, 2, 2),
])
def test_short_runs_on_the_fast_env_move(algo, extra, steps, seeds, needed):
    returns = _greedy_return(algo, extra, steps, seeds)
    best = 0.02 * 0.02 * sum(t * (t + 1) / 2 for t in range(1, 51))  # always push forward
    random = _random_return()
    print(f"{algo} brax-fast greedy returns {returns}; random {random:.2f}, best {best:.2f}")
    assert np.sum(returns > random + 0.5 * (best - random)) >= needed, (returns, random, best)
