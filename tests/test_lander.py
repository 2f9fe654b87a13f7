"""The JAX LunarLander against gymnasium's Box2D LunarLander-v3 (box2d 2.3.10).

Bitwise identity is not expected (float32 rounding differs and contact dynamics are chaotic after
touchdown), so flight is compared step by step on replayed RNG draws and everything after
touchdown statistically, over 500 seeds per action space and policy.
"""

import math

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lander_reference import (
    ENDINGS,
    batched_draws,
    endings_of,
    jax_runner,
    random_actions,
    reference_episode,
    run_in_groups,
)
from scipy import stats

import envs
from envs import lander
from envs.lander import physics
from envs.lander.scene import scene_of

SEEDS = 500
PARAMS = lander.LunarLanderParams()
SPACES = pytest.mark.parametrize("continuous", [False, True], ids=["discrete", "continuous"])


def test_mass_properties_friction_and_joints_equal_box2ds():
    env = gym.make("LunarLander-v3")
    env.reset(seed=0)
    u = env.unwrapped
    scene = lander.lunar_lander.scene_of(PARAMS)
    hull, leg = u.lander, u.legs[0]
    assert scene.hull_mass == pytest.approx(hull.mass, rel=1e-6)
    assert scene.hull_center == pytest.approx(tuple(hull.localCenter), abs=1e-6)
    # pybox2d's `inertia` is about the body origin.
    origin_inertia = scene.hull_inertia + scene.hull_mass * (scene.hull_center[1] ** 2)
    assert origin_inertia == pytest.approx(hull.inertia, rel=1e-6)
    assert scene.hull_inertia == pytest.approx(0.783881, abs=1e-6)
    assert scene.leg_mass == pytest.approx(leg.mass, rel=1e-6)
    assert scene.leg_inertia == pytest.approx(leg.inertia, rel=1e-6)
    # Box2D mixes friction as sqrt(fA fB): the legs' default 0.2 against the terrain's 0.1.
    f_leg, f_ground = leg.fixtures[0].friction, u.moon.fixtures[1].friction
    assert scene.leg_friction == pytest.approx(math.sqrt(f_leg * f_ground), rel=1e-6)
    for k, leg_body in enumerate(u.legs):
        joint = leg_body.joint
        assert (scene.lower[k], scene.upper[k]) == pytest.approx(
            (joint.lowerLimit, joint.upperLimit), abs=1e-6)
        # pybox2d sets referenceAngle = bodyB.angle - bodyA.angle (= i * 0.05) at creation, when
        # the bodies are keywords; joint.angle = (angle_B - angle_A) - referenceAngle.
        reference = leg_body.angle - hull.angle - joint.angle
        assert scene.reference_angle[k] == pytest.approx(reference, abs=1e-5)
    env.close()


def test_reset_distribution_over_1000_seeds_matches_the_reference():
    env, params = envs.make("LunarLander-v3")
    keys = jax.random.split(jax.random.key(0), 1000)
    obs = np.asarray(jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)[0])
    ref = np.array([gym.make("LunarLander-v3").reset(seed=s)[0] for s in range(1000)])
    # The spec's table (1000 reference seeds): mean and std of s0..s5.
    mean = [0.0, 1.410, 0.0, -0.038, 0.0, 0.0]
    std = [0.0046, 0.0070, 0.4675, 0.309, 0.0053, 0.106]
    for d in range(6):
        se = std[d] / math.sqrt(1000)
        assert abs(obs[:, d].mean() - mean[d]) < 4 * se + 1e-3, d
        assert obs[:, d].std() == pytest.approx(std[d], rel=0.1), d
    for d in (2, 3, 5):  # the force-driven dimensions, as distributions
        assert stats.ks_2samp(obs[:, d], ref[:, d]).pvalue > 0.01, d
    assert np.all(obs[:, 6:] == 0.0)


def _patterns(continuous, n_seeds=10, steps=1000):
    """no-op, main engine, alternating side engines (10 steps each), uniform random."""
    t = np.arange(steps)
    alt = np.where((t // 10) % 2 == 0, 1, 3)
    if continuous:
        z = np.zeros((steps, 2), np.float32)
        pats = {"noop": z, "main": z + [1.0, 0.0],
                "alternate": np.stack([np.zeros(steps), np.where(alt == 1, 1.0, -1.0)], 1),
                "random": None}
    else:
        pats = {"noop": np.zeros(steps), "main": np.full(steps, 2), "alternate": alt,
                "random": None}
    rows = []
    for name, actions in pats.items():
        for seed in range(n_seeds):
            a = random_actions(continuous, 1, steps, seed=100 + seed)[0] if actions is None else actions
            rows.append((name, seed, np.asarray(a, np.float32 if continuous else np.int32)))
    return rows


_RUNS = {}


def runs(continuous):
    """One compiled, batched JAX run per action space, replaying the reference's draws: 500
    heuristic episodes, 500 random-policy episodes and the 40 open-loop patterns, plus the
    matching reference episodes."""
    if continuous in _RUNS:
        return _RUNS[continuous]
    patterns = _patterns(continuous)
    seeds = list(range(SEEDS)) * 2 + [s for _, s, _ in patterns]
    rand = random_actions(continuous, SEEDS)
    actions = np.concatenate([rand, rand, np.stack([a for _, _, a in patterns])])
    heur = np.arange(len(seeds)) < SEEDS
    ref = [reference_episode(seeds[b], continuous, None if heur[b] else actions[b])
           for b in range(len(seeds))]
    # The reference's lengths sort the rows into 4 batches of like length (one compile).
    obs, rewards, length, ending = run_in_groups(
        jax_runner(continuous, PARAMS),
        (*batched_draws(seeds), jnp.asarray(actions), jnp.asarray(heur)),
        [len(r[1]) for r in ref], groups=4)
    ending = endings_of(ending)

    def group(lo, hi):
        return dict(jax_ret=rewards[lo:hi].sum(1), jax_len=length[lo:hi], jax_end=ending[lo:hi],
                    rewards=rewards[lo:hi], obs=obs[lo:hi], ref=ref[lo:hi],
                    ref_ret=np.array([r[1].sum() for r in ref[lo:hi]]),
                    ref_len=np.array([len(r[1]) for r in ref[lo:hi]]),
                    ref_end=np.array([r[2] for r in ref[lo:hi]]))

    _RUNS[continuous] = dict(heuristic=group(0, SEEDS), random=group(SEEDS, 2 * SEEDS),
                             patterns=(patterns, group(2 * SEEDS, len(seeds))))
    return _RUNS[continuous]


@SPACES
def test_open_loop_replay_matches_box2d_before_the_first_leg_contact(continuous):
    patterns, r = runs(continuous)["patterns"]
    worst, compared = 0.0, 0
    for b, (name, seed, _) in enumerate(patterns):
        ref_obs = r["ref"][b][0]
        n = min(len(ref_obs), int(r["jax_len"][b]) + 1)
        jx = r["obs"][b, :n]
        contact = np.any(ref_obs[:n, 6:] > 0, axis=1) | np.any(jx[:, 6:] > 0, axis=1)
        first = int(np.argmax(contact)) if contact.any() else n
        # The step that ends an episode shows the hull's contact solve, which is not modelled.
        first = min(first, n - 1)
        diff = np.abs(jx[:first] - ref_obs[:first]).max()
        worst, compared = max(worst, diff), compared + first
        assert diff < 1e-3, (name, seed, diff)
    assert compared > 3000  # the comparison covered real flight
    print(f"open loop, {len(patterns)} episodes, {compared} steps: max |obs diff| {worst:.2e}")


@SPACES
def test_every_replayed_step_is_finite(continuous):
    # The lander's long-run NaN check (tests/test_envs.py runs Mars's): every step of the 1040
    # replayed episodes (heuristic, random and open-loop) at the full solver.
    groups = runs(continuous)
    steps = 0
    for r in (groups["heuristic"], groups["random"], groups["patterns"][1]):
        live = np.arange(r["obs"].shape[1] - 1)[None] < r["jax_len"][:, None]
        assert np.isfinite(r["rewards"][live]).all()
        assert np.isfinite(r["obs"][:, 1:][live]).all() and np.isfinite(r["obs"][:, 0]).all()
        steps += int(r["jax_len"].sum())
    print(f"{steps} finite steps")
    assert steps > 150_000


def _assert_statistics_match(r):
    se = r["ref_ret"].std() / math.sqrt(SEEDS)
    assert abs(r["jax_ret"].mean() - r["ref_ret"].mean()) < 3 * se
    assert stats.ks_2samp(r["jax_ret"], r["ref_ret"]).pvalue > 0.01
    assert stats.ks_2samp(r["jax_len"], r["ref_len"]).pvalue > 0.01
    for e in ENDINGS:
        assert abs(np.mean(r["jax_end"] == e) - np.mean(r["ref_end"] == e)) <= 0.03, e
    # +100 / -100 replace the shaped reward on the terminal step, in both simulators.
    for b in range(SEEDS):
        if r["jax_end"][b] != "timeout":
            assert r["rewards"][b, r["jax_len"][b] - 1] in (100.0, -100.0)
        if r["ref_end"][b] != "timeout":
            assert r["ref"][b][1][-1] in (100.0, -100.0)


def _summary(r):
    shares = {e: float(np.mean(r["jax_end"] == e)) for e in ENDINGS}
    ref_shares = {e: float(np.mean(r["ref_end"] == e)) for e in ENDINGS}
    return (f"jax {r['jax_ret'].mean():.1f}+-{r['jax_ret'].std():.1f} len {r['jax_len'].mean():.1f}"
            f" {shares} | box2d {r['ref_ret'].mean():.1f}+-{r['ref_ret'].std():.1f}"
            f" len {r['ref_len'].mean():.1f} {ref_shares} | KS p ret"
            f" {stats.ks_2samp(r['jax_ret'], r['ref_ret']).pvalue:.3f} len"
            f" {stats.ks_2samp(r['jax_len'], r['ref_len']).pvalue:.3f}"
            f" | same ending {np.mean(r['jax_end'] == r['ref_end']):.3f}")


@SPACES
def test_heuristic_controller_statistics_match_box2d(continuous):
    r = runs(continuous)["heuristic"]
    print("heuristic", _summary(r))
    _assert_statistics_match(r)
    assert np.mean(r["jax_ret"] >= 200) > (0.85 if not continuous else 0.98)


@SPACES
def test_random_policy_statistics_and_endings_match_box2d(continuous):
    r = runs(continuous)["random"]
    print("random", _summary(r))
    _assert_statistics_match(r)
    # The random policy's actions do not depend on the state, so episodes are replayed exactly:
    # each must end the way Box2D's does.
    assert np.mean(r["jax_end"] == r["ref_end"]) >= 0.95
    # Contact flags: one step late, except that hard impacts (Box2D's TOI) register at once.
    # Without the TOI sub-step the first flag would lag on most random-policy touchdowns.
    first_jax = [int(np.argmax(o[:, 6:].any(1))) for o in r["obs"]]
    first_ref = [int(np.argmax(o[0][:, 6:].any(1))) for o in r["ref"]]
    touched = [b for b in range(SEEDS) if r["ref"][b][0][:, 6:].any()]
    same = np.mean([first_jax[b] == first_ref[b] for b in touched])
    print(f"first leg flag on the same step as Box2D: {same:.3f} of {len(touched)} touchdowns")
    assert len(touched) > 100 and same >= 0.9, same


def _flag_drops(obs, length):
    """Steps where one leg's flag drops 1 -> 0 while the other leg stays down."""
    drops = 0
    for leg, other in ((6, 7), (7, 6)):
        f, g = obs[:length, leg], obs[:length, other]
        drops += int(np.sum((f[:-1] == 1) & (f[1:] == 0) & (g[1:] == 1)))
    return drops


def test_a_leg_flag_drops_when_the_leg_crosses_a_terrain_vertex():
    """gymnasium's listener clears ground_contact on *any* EndContact: a leg sliding from one
    terrain edge onto the next loses its flag although it stays on the ground (the heuristic then
    pays -10). Both simulators show these drops, at similar rates."""
    r = runs(False)["heuristic"]
    ref = sum(_flag_drops(o, len(o)) for o, _, _ in r["ref"])
    jx = sum(_flag_drops(r["obs"][b], int(r["jax_len"][b]) + 1) for b in range(SEEDS))
    print(f"flag drops with the other leg down: jax {jx}, box2d {ref}")
    assert ref > 0 and jx > 0
    assert 0.5 * ref <= jx <= 2 * ref, (ref, jx)
    # The rule itself: a Begin and an End in the same update leave the flag cleared.
    flag, begin = physics.flag_events(jnp.array([True, False]), jnp.array([False, True]),
                                      jnp.bool_(True))
    assert not bool(flag) and bool(begin)


def test_no_ceiling_the_lander_can_fly_off_the_top():
    patterns, r = runs(False)["patterns"]
    b = next(i for i, (name, seed, _) in enumerate(patterns) if name == "main" and seed == 2)
    top = (PARAMS.height - (PARAMS.helipad_y + PARAMS.leg_down / PARAMS.scale)) / (PARAMS.height / 2)
    above = np.nonzero(r["obs"][b, :, 1] > top)[0]
    assert len(above) > 0 and int(r["jax_len"][b]) > above[0] + 10  # above the frame, flying
    assert int(r["ref_len"][b]) > above[0] + 10  # and so does Box2D's


def test_leg_snap_at_reset_without_initial_force():
    """Box2D creates the legs violating their joints; the reset's world step snaps them to about
    +-0.542, and the motors pull them to the limit (0.4 minus slop) within ~25 steps."""
    params = PARAMS.replace(initial_random=0.0)
    env = lander.LunarLander()
    obs, state = jax.jit(env.reset)(jax.random.key(0), params)
    b = state.physics.bodies

    def joint_angles(b):
        return [float(b.a[k + 1] - b.a[0] - lander.lunar_lander.scene_of(params).reference_angle[k])
                for k in (0, 1)]

    a0 = joint_angles(b)
    assert a0 == pytest.approx([0.542, -0.542], abs=0.01)
    step = jax.jit(lambda s, k: env.step_env(k, s, jnp.int32(0), params))
    for t in range(25):
        obs, state, *_ = step(state, jax.random.key(t))
    assert joint_angles(state.physics.bodies) == pytest.approx([0.398, -0.398], abs=0.01)
    # and free fall: obs[3] drops by 0.2 m/s * (H/2)/FPS = 0.02667 per step
    o1, s1, *_ = step(state, jax.random.key(99))
    o2, s2, *_ = step(s1, jax.random.key(98))
    assert float(o2[3] - o1[3]) == pytest.approx(-0.02667, abs=2e-4)


def test_iteration_counts_and_toi_are_params():
    fast = PARAMS.replace(velocity_iterations=30, position_iterations=10, toi=False)
    env = lander.LunarLander()
    obs, state = jax.jit(env.reset)(jax.random.key(0), fast)
    obs2, *_ = jax.jit(env.reset)(jax.random.key(0), PARAMS)
    diff = np.abs(np.asarray(obs) - np.asarray(obs2))
    # Positions agree; the leg snap inside the reset step converges less with 30 iterations,
    # which shows in the angular velocity it couples into the hull.
    assert diff[:2].max() < 1e-3 and diff[5] > 1e-4
    assert physics.TOI_TARGET == pytest.approx(0.005)


def test_the_contact_free_reset_step_is_exact():
    """The reset's world step leaves the contact solver out (the lander spawns far above the
    terrain); with it in, every reset is bitwise the same."""
    keys = jax.random.split(jax.random.key(5), 256)

    class WithContacts(lander.LunarLander):
        reset_contacts = True

    a = jax.jit(jax.vmap(lander.LunarLander().reset, in_axes=(0, None)))(keys, PARAMS)
    b = jax.jit(jax.vmap(WithContacts().reset, in_axes=(0, None)))(keys, PARAMS)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_without_toi_the_first_contact_flag_is_one_step_late():
    """Contact flags come from the collide phase at the start of the next step, except when the
    TOI sub-step makes the contact begin during this one (hard impacts: most random touchdowns)."""
    n = 100
    actions = random_actions(False, n)
    obs, _, _, _ = jax_runner(False, PARAMS.replace(toi=False))(
        *batched_draws(range(n)), jnp.asarray(actions), jnp.zeros(n, bool))
    obs = np.asarray(obs)
    ref = runs(False)["random"]["ref"][:n]
    touched = [b for b in range(n) if ref[b][0][:, 6:].any()]
    first_ref = np.array([np.argmax(ref[b][0][:, 6:].any(1)) for b in touched])
    first_jax = np.array([np.argmax(obs[b][:, 6:].any(1)) for b in touched])
    late = np.mean(first_jax == first_ref + 1)
    print(f"without TOI: first flag one step late in {late:.3f} of {len(touched)} touchdowns")
    assert late > 0.7


def test_render_draws_gymnasiums_picture_and_writes_a_gif(tmp_path):
    from envs.lander import render

    env = lander.LunarLander()
    obs, state = jax.jit(env.reset)(jax.random.key(0), PARAMS)
    frame = np.asarray(jax.jit(lambda s: render.render(s, PARAMS, jnp.int32(2)))(state))
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert (frame[0, 0] == 0).all() and (frame[-1, 300] == 255).all()  # black sky, white ground
    hull = (frame == np.array([128, 102, 230], np.uint8)).all(-1)
    ys, xs = np.nonzero(hull)
    assert hull.sum() > 300 and abs(xs.mean() - 300) < 20 and ys.mean() < 60  # top centre
    assert (frame == np.array([204, 204, 0], np.uint8)).all(-1).sum() > 50  # two flags
    assert (frame == np.array([255, 140, 40], np.uint8)).all(-1).sum() > 20  # main flame
    small = np.asarray(render.render(state, PARAMS, width=150))
    assert small.shape == (100, 150, 3)
    path = render.episode_gif(np.stack([frame, frame]), str(tmp_path / "ep.gif"), fps=25)
    assert open(path, "rb").read(6) == b"GIF89a"
    with pytest.raises(ValueError, match="frames"):
        render.episode_gif(frame, str(tmp_path / "bad.gif"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.gif"]  # no half-written file


def _random_steps(params, steps=400):
    """(obs, reward, terminated) of `steps` auto-resetting steps of one discrete lander under
    random actions: several episodes, each ending in contact with the ground."""
    env = lander.LunarLander()

    def body(state, k):
        ka, ks = jax.random.split(k)
        obs, state, r, term, _, _ = env.step(ks, state, jax.random.randint(ka, (), 0, 4), params)
        return state, (obs, r, term)

    _, state = env.reset(jax.random.key(3), params)
    return jax.lax.scan(body, state, jax.random.split(jax.random.key(4), steps))[1]


def test_the_cpu_solver_fences_change_no_trajectory():
    """`solver_fences` (on by default on the CPU) only cuts XLA's fusions: 400 auto-resetting
    steps of one env under random actions (several episodes, each ending in contact with the
    ground) come out the same with and without them. One env, not a batch: the two compiles
    (the unfenced one is the dear one) are the test's cost. The params are closed over, so the
    fenced program is the one the next test compiles too (the session's compilation cache
    builds it once)."""
    assert PARAMS.solver_fences is None and jax.default_backend() == "cpu"  # None: on, here
    fenced, plain = (jax.jit(lambda: _random_steps(p))()
                     for p in (PARAMS, PARAMS.replace(solver_fences=False)))
    assert int(jnp.sum(fenced[2])) >= 2, "fewer than two episodes ended: too few contacts"
    np.testing.assert_array_equal(np.asarray(fenced[2]), np.asarray(plain[2]))
    np.testing.assert_allclose(np.asarray(fenced[0]), np.asarray(plain[0]), atol=1e-4)
    np.testing.assert_allclose(np.asarray(fenced[1]), np.asarray(plain[1]), atol=1e-3)


def test_the_world_step_jitted_once_steps_exactly_as_the_inlined_one(monkeypatch):
    """With concrete params the lander's world step is a jitted call (traced once, reused by
    every program that steps a lander); XLA inlines it, so 400 auto-resetting steps of one env
    under random actions, episodes ending in ground contact, are the same to the bit as with
    `physics.world_step` traced inline (one env, as in the fences test: two compiles)."""
    from envs.lander import lunar_lander

    # The params closed over, not a jit argument (traced params step unjitted); a new lambda
    # each time: a new trace, not jit's cached one.
    jitted = jax.jit(lambda: _random_steps(PARAMS))()
    monkeypatch.setattr(lunar_lander, "_jitted_world_step", lunar_lander._step_world)
    inline = jax.jit(lambda: _random_steps(PARAMS))()
    assert int(jnp.sum(jitted[2])) >= 2, "fewer than two episodes ended: too few contacts"
    for a, b in zip(jitted, inline):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_both_legs_contact_solves_vmapped_equal_the_legs_one_after_the_other():
    """The world step solves the two legs' contacts as one program vmapped over the legs
    (`contact_solve_velocity_both`, `contact_solve_position_both`): op by op (eager, so no
    compiler rounding between them) it must give exactly what the sequential solves give, on
    random points with some inactive, and with a fence (the CPU's) applied."""
    scene = scene_of(PARAMS)
    rng = np.random.default_rng(0)
    f32 = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)  # noqa: E731
    idx = physics.IDX
    V = [(f32(), f32(), f32()) for _ in range(3)]
    cp = {i: (jnp.bool_(rng.random() < 0.7), f32(), f32(), f32(), f32(),
              jnp.abs(f32()) + 0.1, jnp.abs(f32()) + 0.1) for i in idx}
    ni = {i: jnp.abs(f32()) for i in idx}
    ti = {i: f32() for i in idx}
    fence = physics.loop_fence(jnp.int32(0), PARAMS.replace(solver_fences=True))
    got = (list(V), dict(ni), dict(ti))
    want = (list(V), dict(ni), dict(ti))
    physics.contact_solve_velocity_both(scene, got[0], cp, got[1], got[2], scene.leg_friction,
                                        fence=fence)
    physics.contact_solve_velocity(scene, want[0], cp, want[1], want[2], scene.leg_friction,
                                   fence=fence)
    got_leaves, want_leaves = jax.tree.leaves(got), jax.tree.leaves(want)
    assert len(got_leaves) == len(want_leaves) == 9 + 16
    for g, w in zip(got_leaves, want_leaves):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    moved = [not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(got[0]),
                                                       jax.tree.leaves(V))]
    assert sum(moved) >= 6  # both legs' bodies moved (the hull, body 0, does not)

    m = physics.Manifold(active=jnp.asarray(rng.random((2, 2, 2)) < 0.7),
                         local=f32(2, 2, 2, 2) * 0.1, feature=jnp.zeros((2, 2, 2), jnp.int32),
                         normal=jnp.asarray([[[0.0, 1.0], [0.6, 0.8]], [[-0.6, 0.8], [0.0, 1.0]]],
                                            jnp.float32),
                         plane=jnp.full((2, 2, 2), 0.05, jnp.float32))  # penetrating
    c, a = f32(3, 2) * 0.1, f32(3) * 0.1
    got = physics.contact_solve_position_both(scene, c, a, m, physics.BAUMGARTE)
    want = physics.contact_solve_position(scene, c, a, m, physics.BAUMGARTE)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    assert not np.array_equal(np.asarray(got[0]), np.asarray(c))
