"""The Mars lander has no reference simulator: its tests are invariants (../shared/specs/mars_lander.md).

Terrain statistics over many keys, the observation relative to the flag, free fall under gravity,
the reward's terminal values, a heuristic retargeted to the flag that lands on flat ground and a
random policy that almost never does — the last two in one compiled batch.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.lander import mars, physics as ph
from envs.lander.lunar_lander import scene_of, terrain_x


def success_fn(env_id, params):
    return envs.make(env_id)[0].success_rule(params)


def endings_fn(env_id, params):
    return envs.make(env_id)[0].endings(params)

# The fast solver mode keeps the CPU runs short; the invariants do not depend on it.
FAST = dict(velocity_iterations=30, position_iterations=10)
PARAMS = mars.MarsLanderParams(**FAST)
KEYS = jax.random.split(jax.random.key(0), 1000)
# One compiled step for every test here: params are an argument (their leaves traced).
STEP = jax.jit(mars.MarsLander().step_env)


@functools.cache
def terrains():
    y, (fx, fy) = jax.jit(jax.vmap(mars.mars_terrain, in_axes=(0, None)))(KEYS, PARAMS)
    return np.asarray(y), np.asarray(fx), np.asarray(fy)


def test_registered_with_both_action_spaces():
    env, params = envs.make("MarsLander-v0")
    assert isinstance(params, mars.MarsLanderParams) and env.action_space(params).n == 4
    env_c, params_c = envs.make("MarsLanderContinuous-v0")
    assert env_c.action_space(params_c).shape == (2,)
    assert env.observation_space(params).shape == (8,)
    assert env.observation_space(params.replace(lookahead=3)).shape == (11,)


def test_the_pad_under_the_flag_is_flat_and_wide_and_the_terrain_below_the_spawn():
    y, fx, fy = terrains()
    x = np.asarray(terrain_x(PARAMS))
    seg = x[1] - x[0]
    leg_span = 2 * PARAMS.leg_away / PARAMS.scale
    on_pad = np.abs(x[None, :] - fx[:, None]) <= PARAMS.pad_chunks * seg / 2 + 1e-4
    assert (on_pad.sum(1) == PARAMS.pad_chunks + 1).all()
    np.testing.assert_allclose(np.where(on_pad, y, 0).max(1), fy, atol=1e-5)
    np.testing.assert_allclose(np.where(on_pad, y, np.inf).min(1), fy, atol=1e-5)
    assert PARAMS.pad_chunks * seg >= 2.5 * leg_span
    assert y.max() <= PARAMS.height / 2 < PARAMS.height  # the spawn height is the viewport's top
    # The flag lands anywhere but the edges, and the ground is rough off the pad.
    assert fx.min() < 0.3 * PARAMS.width and fx.max() > 0.7 * PARAMS.width
    assert fx.min() > 2 * seg and fx.max() < PARAMS.width - 2 * seg
    off_pad_slope = np.abs(np.diff(y, axis=1))[~(on_pad[:, 1:] & on_pad[:, :-1])]
    assert np.median(off_pad_slope) > 0.3 and off_pad_slope.max() > 1.5  # metres per 1 m chunk
    assert np.std(fx) > 2.0 and np.std(fy) > 0.3


def test_roughness_zero_is_flat_ground():
    y, _ = mars.mars_terrain(KEYS[0], PARAMS.replace(roughness=0.0))
    assert np.ptp(np.asarray(y)) < 1e-6


def test_reset_observes_the_flag_and_free_fall_follows_gravity():
    env = mars.MarsLander()
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(KEYS[:256], PARAMS)
    obs = np.asarray(obs)
    # A still flag carries no track (no leaf): checkpoints written before flag_speed restore.
    assert state.flag_track is None
    scene = scene_of(PARAMS)
    px, _ = jax.vmap(ph.hull_origin, in_axes=(None, 0, 0))(
        scene, state.physics.bodies.c[:, 0], state.physics.bodies.a[:, 0])
    np.testing.assert_allclose(obs[:, 0], (np.asarray(px) - np.asarray(state.flag[:, 0]))
                               / (PARAMS.width / 2), atol=1e-5)
    assert (obs[:, 1] > 0).all() and (obs[:, 6:] == 0).all()
    # No engines for 20 steps after a force-free reset: the centre of mass of the three bodies
    # falls with vy = g t (the leg motors' forces are internal), no drag.
    params = PARAMS.replace(initial_random=0.0)
    obs0, st = jax.jit(env.reset)(KEYS[0], params)
    for k in jax.random.split(KEYS[1], 20):
        obs1, st, _, term, _ = STEP(k, st, jnp.int32(0), params)
        assert not term
    m = np.array([scene.hull_mass, scene.leg_mass, scene.leg_mass])
    vy = float(m @ np.asarray(st.physics.bodies.v[:, 1]) / m.sum())
    np.testing.assert_allclose(vy, params.gravity * 21 / params.fps, rtol=1e-4)


def batch_runs(continuous: bool, n_heuristic: int, n_random: int, roughness: float, **changes):
    """One compiled batch: the retargeted heuristic on n_heuristic episodes, uniform random actions
    on n_random; it stops when every episode has ended. Returns per episode: return, length,
    final reward and the ending's info, then the final observations and states."""
    env = mars.MarsLanderContinuous() if continuous else mars.MarsLander()
    params = PARAMS.replace(roughness=roughness, **changes)
    space = env.action_space(params)
    n = n_heuristic + n_random
    use = jnp.arange(n) < n_heuristic
    names = ("landed", "crashed", "out_of_bounds", "asleep_elsewhere")

    def step(key, obs, state, done, use_heuristic):
        k_act, k_step = jax.random.split(key)
        a = jnp.where(use_heuristic, mars.heuristic(obs, continuous, params), space.sample(k_act))
        obs2, state2, r, term, info = env.step_env(k_step, state, a, params)
        end = ~done & (term | (state2.time >= params.max_steps_in_episode))
        keep = lambda new, old: jnp.where(done, old, new)  # noqa: E731
        return keep(obs2, obs), jax.tree.map(keep, state2, state), r, end, info

    @jax.jit
    def run(keys):
        k_reset, k_run = jax.random.split(keys[0])
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, n), params)
        blank = {k: jnp.zeros(n, bool) for k in names}
        zeros = jnp.zeros(n)
        init = (k_run, obs, state, jnp.zeros(n, bool), zeros, jnp.zeros(n, jnp.int32), zeros, blank)

        def body(carry):
            key, obs, state, done, ret, length, last, ending = carry
            key, k = jax.random.split(key)
            obs, state, r, end, info = jax.vmap(step)(jax.random.split(k, n), obs, state, done, use)
            ending = {k: jnp.where(end, info[k], v) for k, v in ending.items()}
            live = ~done
            return (key, obs, state, done | end, ret + jnp.where(live, r, 0.0), length + live,
                    jnp.where(live, r, last), ending)

        carry = jax.lax.while_loop(lambda c: ~jnp.all(c[3]), body, init)
        return carry[4:], carry[1:3]

    out, final = run(jax.random.split(jax.random.key(7), 1))
    return jax.tree.map(np.asarray, out), n_heuristic, final


@functools.cache
def flat_batch():
    return batch_runs(False, 200, 1000, roughness=0.0)


def test_heuristic_lands_on_flat_ground_and_random_actions_almost_never_land():
    (ret, length, last, ending), n, (obs, _) = flat_batch()
    landed = ending["landed"]
    h, r = slice(0, n), slice(n, None)
    # The discrete lander's long-run NaN check (tests/test_envs.py runs the continuous one's): a
    # NaN at any live step would reach the return through the shaping.
    assert np.isfinite(ret).all() and np.isfinite(np.asarray(obs)).all()
    assert length.sum() > 100_000, length.sum()
    assert landed[h].mean() > 0.5, landed[h].mean()  # measured 0.785 (measured on the CPU)
    assert landed[r].mean() < 0.02 and ret[r].mean() < ret[h].mean() - 300  # measured 0 of 1000
    # Terminal rewards replace the shaping: +150 for a landing, -200 for a crash or leaving.
    np.testing.assert_array_equal(last[landed], 150.0)
    bad = ending["crashed"] | ending["out_of_bounds"]
    assert bad[r].mean() > 0.9
    np.testing.assert_array_equal(last[bad & ~landed], -200.0)
    # Every episode ended by one of the four rules or the 1000-step limit.
    ended = landed | bad | ending["asleep_elsewhere"] | (length >= 1000)
    assert ended.all()
    # The success rule (training metrics and evaluation) sees exactly the env's landings.
    rule = success_fn("MarsLander-v0", PARAMS)
    terminated = landed | bad | ending["asleep_elsewhere"]
    np.testing.assert_array_equal(np.asarray(rule(ret, length, terminated, last)), landed)
    # The evaluation's endings, read from the final reward alone, are the env's own account.
    got = {k: np.asarray(f(ret, length, terminated, last))
           for k, f in endings_fn("MarsLander-v0", PARAMS).items()}
    np.testing.assert_array_equal(got["landed"], landed)
    np.testing.assert_array_equal(got["crashed"], bad & ~landed)
    np.testing.assert_array_equal(got["asleep_off_flag"],
                                  ending["asleep_elsewhere"] & ~bad & ~landed)
    np.testing.assert_array_equal(got["time_limit"], ~terminated)
    assert (sum(v.astype(int) for v in got.values()) == 1).all()
    # At rest on the pad the observation's y reads ~0, as LunarLander's does, so the +0.5 zone
    # (distance <= 0.05) is the landing zone (|x| <= 0.05).
    y = np.asarray(obs)[landed, 1]
    assert np.abs(y).max() < 0.003, np.abs(y).max()
    assert (np.abs(np.asarray(obs)[landed, 0]) <= 0.05).all()


def test_a_lander_asleep_off_the_flag_ends_the_episode_or_sleeps_on_until_an_engine_wakes_it():
    (_, _, _, ending), _, (_, states) = flat_batch()
    i = int(np.argmax(ending["landed"]))
    assert ending["landed"][i]
    asleep = jax.tree.map(lambda x: x[i], states)
    assert not bool(asleep.physics.awake)
    # The same resting lander with the flag 3 m away: asleep outside the landing zone and the
    # 1 m ring, so paid -0.1 per step.
    off = asleep.replace(flag=asleep.flag + jnp.array([3.0, 0.0]),
                         prev_shaping=jnp.float32(0.0))
    ends = PARAMS.replace(roughness=0.0)
    stays = ends.replace(sleep_ends_episode=False)
    _, _, _, term, info = STEP(KEYS[0], off, jnp.int32(0), ends)
    assert bool(term) and bool(info["asleep_elsewhere"]) and not bool(info["landed"])
    _, s1, _, term, info = STEP(KEYS[0], off, jnp.int32(0), stays)
    assert not bool(term) and bool(info["asleep_elsewhere"])
    _, s2, r, term, _ = STEP(KEYS[1], s1, jnp.int32(0), stays)  # shaping unchanged asleep
    assert not bool(term) and float(r) == pytest.approx(-0.1, abs=1e-6)
    jax.tree.map(np.testing.assert_array_equal, s2.physics, off.physics)
    # The main engine's impulse wakes it (Box2D's wake=True) and lifts the hull.
    _, s3, r, term, _ = STEP(KEYS[2], s2, jnp.int32(2), stays)
    assert bool(s3.physics.awake) and float(s3.physics.bodies.v[0, 1]) > 0.0 and not bool(term)


def test_the_terminal_rewards_are_params_and_the_endings_are_read_under_them():
    """A landed lander (the flat batch's) and the same state with hull contact: under
    `landing_bonus=321.5, crash_penalty=-654.25` the env pays those, and the ending rules read
    the final rewards under those params; under the spec's params a final 321.5 is no landing
    and a final 150 is one."""
    (_, _, _, ending), _, (_, states) = flat_batch()
    i = int(np.argmax(ending["landed"]))
    landed = jax.tree.map(lambda x: x[i], states)
    env = mars.MarsLander()
    spec = PARAMS.replace(roughness=0.0)
    other = spec.replace(landing_bonus=321.5, crash_penalty=-654.25)
    obs = env.get_obs(landed, other)
    r, done, _, info = env.outcome(obs, landed, 0.0, 0.0, other)
    assert bool(info["landed"]) and bool(done) and float(r) == 321.5
    r, done, _, info = env.outcome(obs, landed.replace(game_over=True), 0.0, 0.0, other)
    assert bool(info["crashed"]) and not bool(info["landed"]) and float(r) == -654.25
    assert float(env.outcome(obs, landed, 0.0, 0.0, spec)[0]) == 150.0
    last = jnp.array([321.5, -654.25, 150.0, -200.0], jnp.float32)
    args = (jnp.zeros(4), jnp.full(4, 300), jnp.ones(4, bool), last)
    got = {k: np.asarray(f(*args)) for k, f in endings_fn("MarsLander-v0", other).items()}
    np.testing.assert_array_equal(got["landed"], [True, False, False, False])
    np.testing.assert_array_equal(got["crashed"], [False, True, False, False])
    np.testing.assert_array_equal(got["asleep_off_flag"], [False, False, True, True])
    np.testing.assert_array_equal(np.asarray(success_fn("MarsLander-v0", other)(*args)),
                                  got["landed"])
    np.testing.assert_array_equal(np.asarray(success_fn("MarsLander-v0", spec)(*args)),
                                  [False, False, True, False])
    # A bonus float32 cannot hold, its final reward read back as a Python float (one recorded
    # episode, as a GIF's): still a landing.
    odd = endings_fn("MarsLander-v0", spec.replace(landing_bonus=150.1))["landed"]
    assert bool(odd(0.0, 300, np.asarray(True), float(np.float32(150.1))))


def test_continuous_heuristic_lands_on_rough_ground_sometimes():
    (ret, length, last, ending), _, _ = batch_runs(True, 100, 0, roughness=1.0)
    # A heuristic blind to the terrain still lands often; hills between it and the flag crash it.
    assert 0.1 < ending["landed"].mean() < 0.95 and ending["crashed"].mean() < 0.3


def test_a_moving_flag_travels_at_its_speed_and_turns_back_at_the_ends_of_its_track():
    track = jnp.array([2.0, 4.0, 0.5], jnp.float32)  # lo, hi (m), velocity (m/s)
    x, xs, vs = jnp.float32(3.9), [], []
    for _ in range(500):
        x, track = mars.move_flag(x, track, 0.02)
        xs.append(float(x))
        vs.append(float(track[2]))
    xs, vs = np.array(xs), np.array(vs)
    assert 2.0 <= xs.min() and xs.max() <= 4.0
    turns = np.flatnonzero(np.diff(np.sign(vs)) != 0) + 1
    # 0.01 m a step: 3.9 -> 4.0 (turn), -> 2.0 (turn), -> 4.0 (turn) within 500 steps.
    assert len(turns) == 3, turns
    np.testing.assert_allclose(xs[turns - 1], [4.0, 2.0, 4.0], atol=0.011)
    steady = np.ones(len(xs) - 1, bool)
    steady[turns - 1] = False  # the steps that reflected
    np.testing.assert_allclose(np.abs(np.diff(xs))[steady], 0.01, atol=2e-5)


def test_a_moving_flag_keeps_two_and_a_half_leg_spans_of_flat_pad_centred_on_it():
    _, fx, _ = terrains()  # the pad's centre
    params = PARAMS.replace(flag_speed=0.25)
    x, track = jax.vmap(mars.flag_track, in_axes=(0, 0, None))(KEYS, jnp.asarray(fx), params)
    x, track = np.asarray(x), np.asarray(track)
    seg = params.width / (params.chunks - 1)
    leg_span = 2 * params.leg_away / params.scale
    pad_half = params.pad_chunks * seg / 2
    np.testing.assert_allclose(track[:, 0], fx - (pad_half - 1.25 * leg_span), atol=1e-4)
    np.testing.assert_allclose(track[:, 1], fx + (pad_half - 1.25 * leg_span), atol=1e-4)
    assert (track[:, 0] <= x).all() and (x <= track[:, 1]).all()
    assert np.ptp(x - fx) > 2.5  # the start anywhere on the 2.67 m track
    np.testing.assert_allclose(np.abs(track[:, 2]), 0.25)
    assert 0.4 < (track[:, 2] > 0).mean() < 0.6
    # A pad no wider than 2.5 leg spans leaves a moving flag no room: refused in one line.
    with pytest.raises(ValueError, match="pad_chunks=2 leaves it no room"):
        envs.make("MarsLander-v0", flag_speed=0.25, pad_chunks=2)
    envs.make("MarsLander-v0", pad_chunks=2)  # a still flag on it is fine
    with pytest.raises(ValueError, match="'flag_speed' of MarsLanderContinuous-v0 must be >= 0"):
        envs.make("MarsLanderContinuous-v0", flag_speed=-0.25)


def test_a_heuristic_leading_a_moving_flag_lands_and_the_env_sees_the_flag_where_it_is():
    speed = 0.25
    (ret, length, last, ending), n, (obs, state) = batch_runs(False, 100, 0, roughness=0.0,
                                                              flag_speed=speed)
    params = PARAMS.replace(roughness=0.0, flag_speed=speed)
    assert mars.MarsLander().observation_space(params).shape == (9,)
    obs, flag, track = np.asarray(obs), np.asarray(state.flag), np.asarray(state.flag_track)
    # Steering by the velocity relative to the flag, and touching down 0.45 m ahead of it so that
    # it crosses the zone while the lander settles: 60 of these 100 (62.5% of 200; 40% steering
    # by the relative velocity alone, 80% with the flag still).
    assert ending["landed"].mean() > 0.45, ending["landed"].mean()
    # Each episode's last state: the flag on its track, moving at its speed, observed where it is.
    assert (track[:, 0] - 1e-5 <= flag[:, 0]).all() and (flag[:, 0] <= track[:, 1] + 1e-5).all()
    np.testing.assert_allclose(np.abs(track[:, 2]), speed)
    half_w = params.width / 2
    np.testing.assert_allclose(obs[:, -1], track[:, 2] * half_w / params.fps, rtol=1e-6)
    px, _ = jax.vmap(ph.hull_origin, in_axes=(None, 0, 0))(
        scene_of(params), state.physics.bodies.c[:, 0], state.physics.bodies.a[:, 0])
    np.testing.assert_allclose(obs[:, 0], (np.asarray(px) - flag[:, 0]) / half_w, atol=1e-5)
    # The flag has moved from where the reset put it exactly as move_flag says, once per step
    # (the reset's own step, then the episode's), and a landing is judged where it is now.
    k_reset, _ = jax.random.split(jax.random.split(jax.random.key(7), 1)[0])  # batch_runs' keys
    keys = jax.random.split(k_reset, n)
    pad_x = jax.vmap(lambda k: mars.mars_terrain(jax.random.split(k)[0], params)[1][0])(keys)
    x0, track0 = jax.vmap(mars.flag_track, in_axes=(0, 0, None))(
        jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys), pad_x, params)

    def moved(x, track, steps):
        def body(i, xt):
            x1, t1 = mars.move_flag(*xt, 1.0 / params.fps)
            return jnp.where(i < steps, x1, xt[0]), jnp.where(i < steps, t1, xt[1])
        return jax.lax.fori_loop(0, 1001, body, (x, track))[0]

    expected = jax.jit(jax.vmap(moved))(x0, track0, jnp.asarray(length) + 1)
    np.testing.assert_allclose(flag[:, 0], np.asarray(expected), atol=1e-4)
    assert np.median(np.abs(flag[:, 0] - np.asarray(x0))) > 0.2
    landed = ending["landed"]
    assert (np.abs(np.asarray(px)[landed] - flag[landed, 0]) <= mars.LANDING_ZONE * half_w).all()


@pytest.mark.parametrize("lookahead", [3])
def test_lookahead_sees_the_terrain_ahead(lookahead):
    params = PARAMS.replace(lookahead=lookahead)
    env = mars.MarsLander()
    obs, state = env.reset(KEYS[3], params)
    assert obs.shape == (8 + lookahead,)
    px, py = ph.hull_origin(scene_of(params), state.physics.bodies.c[0], state.physics.bodies.a[0])
    direction = 1.0 if float(state.physics.bodies.v[0, 0]) >= 0 else -1.0
    x_ahead = float(px) + direction * params.lookahead_spacing
    h = np.interp(x_ahead, np.asarray(terrain_x(params)), np.asarray(state.terrain_y))
    np.testing.assert_allclose(float(obs[8]), (h - float(py)) / (params.height / 2), atol=1e-5)
    assert (np.asarray(obs[8:]) < 0).all()  # the ground is below the spawn


def test_observe_rest_appends_the_sleep_timer_as_a_fraction_of_box2ds_half_second():
    params = PARAMS.replace(observe_rest=True, lookahead=2)
    env = mars.MarsLander()
    obs, state = env.reset(KEYS[4], params)
    assert env.observation_space(params).shape == obs.shape == (11,) and float(obs[-1]) == 0.0
    plain = env.get_obs(state, PARAMS)
    np.testing.assert_array_equal(np.asarray(obs[:8]), np.asarray(plain))
    # The island's timer is its least quiet body's; it counts to Box2D's 0.5 s, then stays 1.
    for timers, seen in (((0.3, 0.1, 0.4), 0.2), ((0.6, 0.5, 0.7), 1.0), ((0.9, 2.0, 0.9), 1.0)):
        rest = state.replace(physics=state.physics.replace(sleep_time=jnp.array(timers)))
        np.testing.assert_allclose(float(env.get_obs(rest, params)[-1]), seen, rtol=1e-6)


def test_observe_zone_appends_whether_the_lander_is_inside_the_landing_zone():
    params = PARAMS.replace(observe_rest=True, observe_zone=True)
    env = mars.MarsLander()
    obs, state = env.reset(KEYS[4], params)
    assert env.observation_space(params).shape == obs.shape == (10,)
    np.testing.assert_array_equal(np.asarray(obs[:9]),
                                  np.asarray(env.get_obs(state, PARAMS.replace(observe_rest=True))))
    half_w = params.width / 2
    # Move the hull to 0.049 and 0.051 (normalised) either side of the flag: 0.49 m and 0.51 m.
    for dx, inside in ((0.049, 1.0), (-0.049, 1.0), (0.051, 0.0), (-0.051, 0.0), (0.3, 0.0)):
        x0 = float(env.get_obs(state, params)[0])
        c = state.physics.bodies.c.at[0, 0].add((dx - x0) * half_w)
        moved = state.replace(physics=state.physics.replace(
            bodies=state.physics.bodies.replace(c=c)))
        o = env.get_obs(moved, params)
        np.testing.assert_allclose(float(o[0]), dx, atol=1e-5)
        assert float(o[-1]) == inside


def test_zone_bonus_scale_scales_the_per_step_bonuses_near_the_flag_only():
    """The same observation and state at scale 1 (the spec) and 0.4: the rewards differ by
    0.6 x 0.5 within 0.05 of the flag, 0.6 x 0.3 within 0.1, and not at all farther off (the
    -0.1 there, the shaping and the costs stay)."""
    env = mars.MarsLander()
    obs, state = env.reset(KEYS[6], PARAMS)
    for dist, bonus in ((0.03, 0.5), (0.07, 0.3), (0.4, 0.0)):
        o = obs.at[0].set(dist).at[1].set(0.0)
        rewards = [float(env.outcome(o, state, 0.7, 0.6, PARAMS.replace(zone_bonus_scale=k))[0])
                   for k in (1.0, 0.4)]
        np.testing.assert_allclose(rewards[0] - rewards[1], 0.6 * bonus, atol=1e-5)


def test_engine_costs_are_per_unit_of_power():
    """The spec's costs (0.05 main, 0.001 side, per unit of power) against LunarLander's (0.3,
    0.03): at main power 0.7 and side power 0.6, the reward drops by 0.25 x 0.7 + 0.029 x 0.6."""
    env = mars.MarsLander()
    obs, state = env.reset(KEYS[6], PARAMS)
    spec = float(env.outcome(obs, state, 0.7, 0.6, PARAMS)[0])
    free = float(env.outcome(obs, state, 0.7, 0.6, PARAMS.replace(main_engine_cost=0.0,
                                                                 side_engine_cost=0.0))[0])
    lunar = float(env.outcome(obs, state, 0.7, 0.6, PARAMS.replace(main_engine_cost=0.3,
                                                                  side_engine_cost=0.03))[0])
    np.testing.assert_allclose(free - spec, 0.05 * 0.7 + 0.001 * 0.6, atol=1e-5)
    np.testing.assert_allclose(spec - lunar, 0.25 * 0.7 + 0.029 * 0.6, atol=1e-5)


def test_render_shows_one_flag_on_rough_ground():
    from envs.lander import render

    env = mars.MarsLander()
    _, state = env.reset(KEYS[5], PARAMS)
    frame = np.asarray(jax.jit(lambda s: render.render(s, PARAMS))(state))
    yellow = (frame == np.array([204, 204, 0], np.uint8)).all(-1)
    ys, xs = np.nonzero(yellow)
    ppm = 600 / PARAMS.width
    fx = float(state.flag[0]) * ppm
    assert yellow.sum() > 20 and xs.min() >= fx - 2 and xs.max() <= fx + 30  # one pennant
    # The ground line is not flat: the white boundary's row varies across columns.
    ground_row = (frame[..., 0] == 255).argmax(0)
    assert np.ptp(ground_row) > 40
    # The GIF path (envs.render.Renderer, used by jaxrl.evaluate and benchmarks/landers.py) draws
    # the Mars landers with the same function.
    from envs.render import Renderer, can_render

    assert can_render("MarsLander-v0") and can_render("MarsLanderContinuous-v0")
    assert (Renderer("MarsLander-v0", PARAMS)(state) == frame).all()
    # A moving flag's track is drawn as a yellow rail on the pad, from end to end.
    moving = PARAMS.replace(flag_speed=0.25)
    f = float(state.flag[0])
    rail = state.replace(flag_track=jnp.array([f - 1.3, f + 1.3, 0.25], jnp.float32))
    frame = np.asarray(jax.jit(lambda s: render.render(s, moving))(rail))
    _, xs = np.nonzero((frame == np.array([204, 204, 0], np.uint8)).all(-1))
    np.testing.assert_allclose([xs.min(), xs.max()], [(f - 1.3) * ppm, (f + 1.3) * ppm], atol=1.5)


def test_the_dqn_preset_observes_the_sleep_timer_unless_a_flag_says_otherwise(tmp_path):
    """Presets may set env params; the config file and the flags sit above them."""
    import json

    from jaxrl.flags import parse_args
    from jaxrl.run import resolved_config

    run, cfg, _ = parse_args(["--algo", "dqn", "--env", "MarsLander-v0"])
    assert run.env_params == {"observe_rest": True} and cfg.layer_norm
    run, _, _ = parse_args(["--algo", "dqn", "--env", "MarsLander-v0",
                            "--env-param", "observe_rest=false", "--env-param", "roughness=0.5"])
    assert run.env_params == {"observe_rest": False, "roughness": 0.5}
    config = tmp_path / "config.json"
    config.write_text(json.dumps(resolved_config(run, cfg)))
    again, _, _ = parse_args(["--config", str(config)])
    assert again.env_params == {"observe_rest": False, "roughness": 0.5}
    # Other agents and other landers keep the spec's observation.
    assert parse_args(["--algo", "a2c", "--env", "MarsLander-v0"])[0].env_params == {}
    assert parse_args(["--algo", "dqn", "--env", "LunarLander-v3"])[0].env_params == {}
