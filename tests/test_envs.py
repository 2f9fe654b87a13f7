"""The env contract for every registered env: reset ranges, vmapping, auto-reset, long runs."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import resets
from envs.wrappers import EpisodeStats

ALL = [e for e in envs.list_envs() if not e.startswith("brax-")]  # tests/test_brax.py

# gymnasium's documented reset ranges: (low, high) per state field.
RESET_RANGES = {
    "CartPole-v1": {f: (-0.05, 0.05) for f in ("x", "x_dot", "theta", "theta_dot")},
    "Acrobot-v1": {f: (-0.1, 0.1) for f in ("theta1", "theta2", "dtheta1", "dtheta2")},
    "MountainCar-v0": {"position": (-0.6, -0.4), "velocity": (0.0, 0.0)},
    "MountainCarContinuous-v0": {"position": (-0.6, -0.4), "velocity": (0.0, 0.0)},
    "Pendulum-v1": {"theta": (-np.pi, np.pi), "theta_dot": (-1.0, 1.0)},
}
# Envs whose reset is checked against their reference elsewhere (tests/test_lander.py).
LANDERS = {"LunarLander-v3", "LunarLanderContinuous-v3", "MarsLander-v0", "MarsLanderContinuous-v0"}
RESET_CHECKED_ELSEWHERE = LANDERS  # tests/test_lander.py, tests/test_mars.py
# The million-step run on this CPU uses the landers' fast solver mode (30/10 iterations); the
# default 180/60 mode's NaN check runs in benchmarks/lander_throughput.py on the GPU.
# gymnasium declares LunarLander's observation box but nothing clips to it: a lander spinning on
# the ground or flying off the top leaves it, in Box2D as here (the spec's section 1.5).
OBS_MAY_LEAVE_SPACE = LANDERS
LONG_RUN_PARAMS = {env_id: dict(velocity_iterations=30, position_iterations=10) for env_id in LANDERS}


def test_every_registered_env_has_a_reset_range():
    assert set(RESET_RANGES) | RESET_CHECKED_ELSEWHERE == set(ALL)


@pytest.mark.parametrize("env_id", list(RESET_RANGES))
def test_reset_distribution_over_4096_keys(env_id):
    env, params = envs.make(env_id)
    keys = jax.random.split(jax.random.key(0), 4096)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    assert obs.shape == (4096, *env.observation_space(params).shape)
    assert np.all(np.asarray(state.time) == 0)
    for field, (low, high) in RESET_RANGES[env_id].items():
        x = np.asarray(getattr(state, field))
        assert x.min() >= low and x.max() <= high, field
        if high > low:  # uniform: mean in the middle, spread ~ (high-low)/sqrt(12)
            width = high - low
            assert abs(x.mean() - (low + high) / 2) < 0.05 * width, field
            assert abs(x.std() - width / np.sqrt(12)) < 0.05 * width, field


# One lander stands for all four. A continuous lander's params and physics are its discrete
# twin's (only the action mapping differs, and that takes no params). MarsLanderParams extends
# LunarLanderParams, and MarsLander runs LunarLander's start and step (`start`, `_advance`) with
# more of its code reading params (the random flag and terrain, the zone bonus, the sleep rule);
# only LunarLander's fixed-pad terrain draw (`smooth_terrain`) is not under batched params here.
# Each lander left out saves one lander compile (~35 s) of the CPU budget.
PARAM_BATCH_ENVS = [e for e in ALL if e not in LANDERS] + ["MarsLander-v0"]


@pytest.mark.parametrize("env_id", PARAM_BATCH_ENVS)
def test_vmap_over_a_batch_of_params(env_id):
    env, params = envs.make(env_id)
    n = 8
    batch = jax.tree.map(lambda x: jnp.full((n,), x), params)
    batch = batch.replace(max_steps_in_episode=jnp.arange(1, n + 1))
    keys = jax.random.split(jax.random.key(1), n)
    obs, state = jax.jit(jax.vmap(env.reset))(keys, batch)  # jit: the landers' eager reset is slow
    space = env.action_space(params)
    actions = jax.vmap(space.sample)(keys)
    step = jax.jit(jax.vmap(env.step))
    truncations = []
    for _ in range(3):
        obs, state, reward, term, trunc, info = step(keys, state, actions, batch)
        truncations.append(np.asarray(trunc))
    # The env with max_steps_in_episode=1 truncates on every step, the one with 2 on the 2nd...
    assert truncations[0][0] and truncations[1][0] and truncations[2][0]
    assert truncations[1][1] and not truncations[0][1]
    assert not np.any(np.stack(truncations)[:, 3:])


@functools.partial(jax.jit, static_argnums=(0, 3, 4))
def _random_run(env, params, key, num_envs, num_steps):
    space = env.action_space(params)
    obs_space = env.observation_space(params)
    keys = jax.random.split(key, num_envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

    def body(carry, _):
        state, key, bad, outside, episodes = carry
        key, k_act, k_step = jax.random.split(key, 3)
        actions = jax.vmap(space.sample)(jax.random.split(k_act, num_envs))
        if isinstance(space, envs.Box):  # beyond the bounds too: the env must clip
            actions = actions * 1.5
        obs, state, rew, term, trunc, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k_step, num_envs), state, actions, params
        )
        finite = jnp.all(jnp.isfinite(obs)) & jnp.all(jnp.isfinite(rew))
        finite &= jnp.all(jnp.isfinite(info["final_obs"]))
        inside = jax.vmap(obs_space.contains)(obs).all() & jax.vmap(obs_space.contains)(
            info["final_obs"]
        ).all()
        episodes = episodes + jnp.sum(term | trunc)
        return (state, key, bad | ~finite, outside | ~inside, episodes), None

    init = (state, key, jnp.bool_(False), jnp.bool_(False), jnp.int32(0))
    (_, _, bad, outside, episodes), _ = jax.lax.scan(body, init, None, length=num_steps)
    return bad, outside, episodes


# The long random run, per env. Of the landers, MarsLanderContinuous-v0 alone: rough terrain,
# every throttle level, and the auto-reset (final_obs) path of a lander. The other three are
# checked for a finite step in the long runs their own files already make:
# tests/test_lander.py replays 1040 episodes per action space at the full solver (1.76e5
# steps each, heuristic and random policies), and tests/test_mars.py's flat batch plays 1200
# discrete Mars episodes. Each lander run here costs ~50 s of the CPU budget.
LONG_RUN_ENVS = [e for e in ALL if e not in LANDERS] + ["MarsLanderContinuous-v0"]


@pytest.mark.parametrize("env_id", LONG_RUN_ENVS)
def test_a_million_random_steps_stay_finite_and_inside_the_space(env_id):
    env, params = envs.make(env_id, **LONG_RUN_PARAMS.get(env_id, {}))
    # 10^6 steps (1000 envs x 1000) for the classic envs; the landers' contact solver costs
    # ~75 s per 10^6 steps on a 2-core CPU, so they take 2.5 x 10^5 (250 envs x 1000), which
    # still covers thousands of episodes and every ending.
    num_envs = 250 if env_id in LANDERS else 1000
    bad, outside, episodes = _random_run(env, params, jax.random.key(2), num_envs, 1000)
    assert not bool(bad), "NaN or inf"
    if env_id not in OBS_MAY_LEAVE_SPACE:
        assert not bool(outside), "observation outside the declared space"
    assert int(episodes) > 0


@pytest.mark.parametrize("env_id", ALL)
def test_an_env_that_says_its_step_draws_no_random_numbers_ignores_the_key(env_id):
    # Env.step hands such an env's key whole to the reset: the claim must be true.
    env, params = envs.make(env_id, **LONG_RUN_PARAMS.get(env_id, {}))
    if env.step_uses_key(params):
        pytest.skip(f"{env_id}'s step is random")
    _, state = env.reset(jax.random.key(0), params)
    action = env.action_space(params).sample(jax.random.key(1))
    outs = [jax.jit(env.step_env)(jax.random.key(k), state, action, params) for k in (2, 3)]
    jax.tree.map(np.testing.assert_array_equal, outs[0], outs[1])


def test_acrobot_with_torque_noise_splits_its_key():
    env, params = envs.make("Acrobot-v1")
    assert not env.step_uses_key(params)
    assert env.step_uses_key(params.replace(torque_noise_max=0.1))


def test_auto_reset_returns_the_next_episode_and_keeps_the_final_obs():
    env, params = envs.make("CartPole-v1", max_steps_in_episode=3)
    obs, state = env.reset(jax.random.key(0), params)
    for t in range(3):
        obs, state, reward, term, trunc, info = env.step(jax.random.key(t + 1), state, 0, params)
    assert bool(trunc) and not bool(term)
    assert int(state.time) == 0  # the next episode has begun
    assert not np.allclose(obs, info["final_obs"])
    assert np.all(np.abs(np.asarray(obs)) <= 0.05)  # a fresh reset


def test_episode_stats_report_the_finished_episode():
    env, params = envs.make("CartPole-v1", max_steps_in_episode=5)
    env = EpisodeStats(env)
    obs, state = env.reset(jax.random.key(0), params)
    for t in range(5):
        obs, state, reward, term, trunc, info = env.step(jax.random.key(t), state, t % 2, params)
    assert bool(info["episode_done"])
    assert float(info["episode_return"]) == 5.0 and int(info["episode_length"]) == 5
    assert float(state.episode_return) == 0.0 and int(state.episode_length) == 0


def test_a_step_without_reset_is_the_steps_transition_and_stays_in_the_ended_episode():
    """`step_no_reset` (the evaluation's step): the auto-resetting step's reward, flags, info
    and final observation from the same key, through the wrappers too (the clip, the episode
    statistics); where the episode ends, its last state instead of a fresh one."""
    from envs.wrappers import ClipAction

    cases = [(envs.make("Acrobot-v1", torque_noise_max=0.1, max_steps_in_episode=4), 1),
             (envs.make("Pendulum-v1", max_steps_in_episode=4), jnp.array([5.0])),
             (envs.make("CartPole-v1", max_steps_in_episode=4), 1)]
    for (env, params), action in cases:
        for wrapped in (env, ClipAction(env), EpisodeStats(env)):
            _, state = wrapped.reset(jax.random.key(0), params)
            for t in range(4):
                key = jax.random.key(t + 1)
                obs, after, *flags, info = wrapped.step_no_reset(key, state, action, params)
                _, reset, *flags_ref, info_ref = wrapped.step(key, state, action, params)
                np.testing.assert_array_equal(obs, info_ref.pop("final_obs"))
                jax.tree.map(np.testing.assert_array_equal, (flags, info), (flags_ref, info_ref))
                state = after
            assert bool(flags[2])  # truncated at step 4: `step` began the next episode
            inner = state.env_state if isinstance(wrapped, EpisodeStats) else state
            fresh = reset.env_state if isinstance(wrapped, EpisodeStats) else reset
            assert int(inner.time) == 4 and int(fresh.time) == 0
    # The clip reaches the env: Pendulum's torque 5 is clipped to 2, as `step` clips it.
    env, params = envs.make("Pendulum-v1")
    _, state = env.reset(jax.random.key(0), params)
    clipped = ClipAction(env).step_no_reset(jax.random.key(1), state, jnp.array([5.0]), params)
    at_two = env.step_no_reset(jax.random.key(1), state, jnp.array([2.0]), params)
    jax.tree.map(np.testing.assert_array_equal, clipped, at_two)


def test_make_rejects_unknown_ids_and_params_with_the_valid_choices():
    with pytest.raises(ValueError, match="CartPole-v1") as e:
        envs.make("CartPole-v0")
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="gravity"):
        envs.make("CartPole-v1", gravityy=9.8)
    # A value of the wrong kind (the CLI's --env-param hands text on when it is no number or
    # true/false) is refused by name, before anything runs; arrays (a batch of params) pass.
    with pytest.raises(ValueError, match="'gravity' of CartPole-v1 must be a number, got 'abc'"):
        envs.make("CartPole-v1", gravity="abc")
    with pytest.raises(ValueError, match="'sleep_ends_episode' of MarsLander-v0 must be true or"):
        envs.make("MarsLander-v0", sleep_ends_episode="maybe")
    with pytest.raises(ValueError, match="'enable_wind' of LunarLander-v3 must be true or false"):
        envs.make("LunarLander-v3", enable_wind=1)
    _, params = envs.make("CartPole-v1", gravity=10, length=np.array([0.5, 0.6]))
    assert params.gravity == 10 and params.length.shape == (2,)


def test_make_overrides_params():
    env, params = envs.make("Pendulum-v1", g=9.81)
    assert params.g == 9.81 and params.max_steps_in_episode == 200


def test_a_stateless_env_equals_another_of_its_class_and_jit_reuses_the_compile():
    a, params = envs.make("CartPole-v1")
    b, _ = envs.make("CartPole-v1")
    assert a == b and hash(a) == hash(b)
    assert a != envs.make("Acrobot-v1")[0]
    assert envs.make("LunarLander-v3")[0] != envs.make("LunarLanderContinuous-v3")[0]  # subclass
    # A wrapper holds state (its inner env): identity, as before.
    w = EpisodeStats(a)
    assert w == w and w != EpisodeStats(a) and hash(w) != hash(EpisodeStats(a))
    traces = []

    @functools.partial(jax.jit, static_argnums=0)
    def first_obs(env, key):
        traces.append(env)
        return env.reset(key, params)[0]

    key = jax.random.key(0)
    assert np.array_equal(first_obs(a, key), first_obs(b, key))
    assert len(traces) == 1


def test_resetting_only_the_envs_that_ended_equals_the_per_env_select():
    """`reset_batch_fraction` (Brax's envs use it) changes how the auto-reset is computed, never
    what it returns: CartPole with it, 64 envs x 300 random steps, bitwise equal to CartPole
    without it, alone and under a second vmap over 3 seeds, on steps where more envs ended than
    one round resets (m = 8) as well; and a single unbatched env (a plain conditional)."""
    env, params = envs.make("CartPole-v1")

    class Pooled(type(env)):
        def reset_batch_fraction(self, params):
            return 1 / 8

    n = 64
    assert n >= resets.SMALL_BATCH  # else the rule takes the per-env select too

    def run(e, key):
        k0, k1 = jax.random.split(key)
        _, state = jax.vmap(e.reset, in_axes=(0, None))(jax.random.split(k0, n), params)

        def body(state, k):
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (n,), 0, 2)
            obs, state, r, term, trunc, info = jax.vmap(e.step, in_axes=(0, 0, 0, None))(
                jax.random.split(ks, n), state, a, params)
            return state, (obs, term | trunc, info["final_obs"], state.time)

        return jax.lax.scan(body, state, jax.random.split(k1, 300))[1]

    keys = jax.random.split(jax.random.key(0), 3)
    for pooled, plain in ((jax.jit(functools.partial(run, Pooled()))(keys[0]),
                           jax.jit(functools.partial(run, env))(keys[0])),
                          (jax.jit(jax.vmap(functools.partial(run, Pooled())))(keys),
                           jax.jit(jax.vmap(functools.partial(run, env)))(keys))):
        for x, y in zip(pooled, plain):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    done_per_step = np.asarray(plain[1]).reshape(-1, n).sum(axis=1)
    assert done_per_step.max() > 8, "no step needed a second round: the loop is untested"

    _, state = env.reset(jax.random.key(1), params)
    step_pooled = jax.jit(lambda k, s: Pooled().step(k, s, 1, params))
    step_plain = jax.jit(lambda k, s: env.step(k, s, 1, params))
    ended = False
    for k in jax.random.split(jax.random.key(2), 30):  # pushing right ends an episode in ~10
        a, b = step_pooled(k, state), step_plain(k, state)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        ended |= bool(a[3] | a[4])
        state = a[1]
    assert ended
