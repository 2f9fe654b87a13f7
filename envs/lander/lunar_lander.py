"""LunarLander-v3 and LunarLanderContinuous-v3: gymnasium's lander on a JAX port of Box2D 2.3.

Observation, actions, reward, termination and the 1000-step truncation are gymnasium 1.4.0's
(``gymnasium/envs/box2d/lunar_lander.py``); the physics is ``envs.lander.physics``. Every random
draw of gymnasium's reset and step is an explicit input of `reset_from` / `step_from`, so tests can
replay the reference's RNG exactly; `reset_env` / `step_env` draw them from JAX keys.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Discrete, Env, EnvParams, EnvState
from envs.lander import physics as ph
from envs.lander.scene import scene_of, terrain_x

static = functools.partial(struct.field, pytree_node=False)


@struct.dataclass
class LunarLanderParams(EnvParams):
    """Defaults equal gymnasium's. Geometry and solver counts are static (they shape the program)."""

    gravity: float = -10.0
    enable_wind: bool = False
    wind_power: float = 15.0
    turbulence_power: float = 1.5
    main_engine_power: float = 13.0
    side_engine_power: float = 0.6
    initial_random: float = 1000.0
    max_steps_in_episode: int = 1000
    # Solver: Box2D's world.Step(1/50, 6*30, 2*30). 30/10 is a faster mode (measured on the CPU).
    velocity_iterations: int = static(default=180)
    position_iterations: int = static(default=60)
    toi: bool = static(default=True)
    # Box2D runs the TOI sub-step's contact solve with the full 180 iterations; one body against
    # the ground converges in far fewer (the heuristic and random-policy statistics are unchanged).
    toi_velocity_iterations: int = static(default=10)
    # lax.fori_loop unroll of the velocity iterations; 0 picks per backend: 4 on GPU (2.3x the
    # steps/s on an H200), 1 on CPU (where unrolling is slower and compiles twice as long).
    velocity_unroll: int = static(default=0)
    # Fusion boundaries after each constraint of the velocity solve (`physics.loop_fence`);
    # None: on the CPU only (2.2-3.6x the steps/s at 64-256 envs there).
    solver_fences: bool | None = static(default=None)
    fps: int = static(default=50)
    # Geometry, in gymnasium's pixels.
    scale: float = static(default=30.0)
    viewport_w: int = static(default=600)
    viewport_h: int = static(default=400)
    chunks: int = static(default=11)
    lander_poly: tuple = static(default=((-14, 17), (-17, 0), (-17, -10), (17, -10), (17, 0), (14, 17)))
    leg_away: float = static(default=20.0)
    leg_down: float = static(default=18.0)
    leg_w: float = static(default=2.0)
    leg_h: float = static(default=8.0)
    leg_angle: float = static(default=0.05)
    leg_limits: tuple = static(default=(0.4, 0.9))
    leg_motor_speed: float = static(default=0.3)
    leg_spring_torque: float = static(default=40.0)
    hull_density: float = static(default=5.0)
    leg_density: float = static(default=1.0)
    leg_friction: float = static(default=0.2)
    ground_friction: float = static(default=0.1)
    main_engine_y: float = static(default=4.0)
    side_engine_height: float = static(default=14.0)
    side_engine_away: float = static(default=12.0)
    two_flags: bool = static(default=True)  # render: the helipad's two flags, not one at the target

    @property
    def width(self) -> float:
        return self.viewport_w / self.scale

    @property
    def height(self) -> float:
        return self.viewport_h / self.scale

    @property
    def helipad_y(self) -> float:
        return self.height / 4


# The terminal rewards, paid instead of the step's shaping (`lander_endings` reads an
# episode's ending from them).
LANDING_BONUS, CRASH_PENALTY = 100.0, -100.0



def lander_endings(bonus, penalty, asleep_ending: bool) -> dict:
    """How a lander's episode ended, `{name: rule}` (`envs.core.EpisodeRule`), from the fixed
    reward every lander pays on its terminal step, so the final reward names the ending:

      landed          terminated with the landing bonus (`bonus`)
      crashed         terminated with the crash penalty (`penalty`): hull contact, out of frame
      asleep_off_flag (`asleep_ending`, Mars) came to rest, legs down or not, away from the flag
      time_limit      still flying at the episode limit (a lander that hovers)
    """
    rules = {
        "landed": lambda ret, length, term, last: term & (last == bonus),
        "crashed": lambda ret, length, term, last: term & (last == penalty),
        "asleep_off_flag": lambda ret, length, term, last:
            term & (last != bonus) & (last != penalty),
        "time_limit": lambda ret, length, term, last: ~term,
    }
    if not asleep_ending:
        del rules["asleep_off_flag"]
    return rules


def _step_world(physics, terrain, force, torque, flags, params, contacts):
    return ph.world_step(scene_of(params), physics, terrain, force, torque, params, flags,
                         contacts=contacts)


_jitted_world_step = jax.jit(_step_world, static_argnames=("params", "contacts"))


def _world_step(physics, terrain, force, torque, flags, params, contacts):
    """`ph.world_step`, as one jitted function where the params are concrete values.

    Inside the caller's trace the jit is a call whose program is traced once per params and
    input shapes and reused by every later program that steps a lander (XLA inlines it: the
    compiled code is the same). A Python float param stays a Python constant, computed as
    before. Params that are traced (vmapped over a batch of params) step unjitted."""
    concrete = all(isinstance(x, (bool, int, float, np.generic)) for x in jax.tree.leaves(params))
    step = _jitted_world_step if concrete else _step_world
    return step(physics, terrain, force, torque, flags, params=params, contacts=contacts)


@struct.dataclass
class LunarLanderState(EnvState):
    physics: ph.Physics
    terrain_y: jax.Array  # (chunks,) vertex heights of the terrain polyline
    legs_contact: jax.Array  # (2,) bool: legs[i].ground_contact
    game_over: jax.Array  # bool
    prev_shaping: jax.Array
    wind_idx: jax.Array
    torque_idx: jax.Array
    flag: jax.Array  # (2,) the landing target: the pad's centre (the Mars lander's flag)


def smooth_terrain(heights, params):
    """gymnasium's terrain: a flat helipad at chunks 3..7 and 0.33 * (3-point sum) smoothing
    (height[-1] wraps to the last of the chunks + 1 draws)."""
    c = params.chunks
    heights = jnp.asarray(heights, jnp.float32)
    heights = heights.at[c // 2 - 2: c // 2 + 3].set(params.helipad_y)
    idx = jnp.arange(c)
    return 0.33 * (heights[idx - 1] + heights[idx] + heights[idx + 1])


def wave(idx):
    """tanh(sin(0.02 k) + sin(pi 0.01 k)): gymnasium's non-periodic wind and turbulence."""
    k = idx.astype(jnp.float32)
    return jnp.tanh(jnp.sin(0.02 * k) + jnp.sin(math.pi * 0.01 * k))


def throttle(action, continuous: bool):
    """(main power, side power, side direction) of one action, gymnasium's rule: discrete 2 fires
    the main engine and 1 / 3 the left / right one at full power; continuous, the main engine
    runs at 50-100% for a0 in (0, 1] and a side engine at 50-100% for |a1| in (0.5, 1]."""
    if continuous:
        action = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
        m_power = jnp.where(action[0] > 0.0, (jnp.clip(action[0], 0.0, 1.0) + 1.0) * 0.5, 0.0)
        side_on = jnp.abs(action[1]) > 0.5
        s_power = jnp.where(side_on, jnp.clip(jnp.abs(action[1]), 0.5, 1.0), 0.0)
        return m_power, s_power, jnp.sign(action[1])
    m_power = jnp.where(action == 2, 1.0, 0.0)
    s_power = jnp.where((action == 1) | (action == 3), 1.0, 0.0)
    return m_power, s_power, (jnp.asarray(action) - 2).astype(jnp.float32)


class LunarLander(Env):
    """Land on the pad between the flags. Discrete: 0 noop, 1 left engine, 2 main, 3 right."""

    id = "LunarLander-v3"
    continuous = False

    @property
    def default_params(self) -> LunarLanderParams:
        return LunarLanderParams()

    def check_params(self, params):
        # Box2D's own asserts: shapes of positive size and density, frictions >= 0 (their
        # product's square root mixes a leg's with the ground's), a positive step rate and scale.
        self.check_ranges(params, positive=("fps", "scale", "chunks", "leg_w", "leg_h",
                                            "hull_density", "leg_density", "viewport_w",
                                            "viewport_h"),
                          non_negative=("leg_friction", "ground_friction"))

    # -- spaces --------------------------------------------------------------------------------
    def observation_space(self, params):
        high = jnp.array([2.5, 2.5, 10.0, 10.0, 2 * math.pi, 10.0, 1.0, 1.0], jnp.float32)
        low = jnp.array([-2.5, -2.5, -10.0, -10.0, -2 * math.pi, -10.0, 0.0, 0.0], jnp.float32)
        return Box(low, high, (8,))

    def action_space(self, params):
        if self.continuous:
            return Box(-1.0, 1.0, (2,), bounded=True)
        return Discrete(4)

    # -- its rules and frames ------------------------------------------------------------------
    def success_rule(self, params):
        """Episode return >= 200 (gymnasium's reward_threshold)."""
        return lambda ret, length, term, last: ret >= 200.0

    def endings(self, params):
        # LunarLander's rest is its landing (+100 wherever it rests): no third terminal ending.
        return lander_endings(LANDING_BONUS, CRASH_PENALTY, asleep_ending=False)

    def make_renderer(self, params):
        from envs.lander import render
        from envs.render import JaxRenderer

        return JaxRenderer(lambda s, a: render.render(s, params, a))

    # -- random draws --------------------------------------------------------------------------
    def draw_reset(self, key, params):
        """gymnasium's reset draws: terrain heights, initial force, wind indices, dispersion."""
        k1, k2, k3, k4 = jax.random.split(key, 4)
        heights = jax.random.uniform(k1, (params.chunks + 1,), jnp.float32, 0.0, params.height / 2)
        force = jax.random.uniform(k2, (2,), jnp.float32, -1.0, 1.0) * params.initial_random
        wind = jax.random.randint(k3, (2,), -9999, 9999, jnp.int32)
        return heights, force, wind, self.draw_dispersion(k4, params)

    def draw_dispersion(self, key, params):
        return jax.random.uniform(key, (2,), jnp.float32, -1.0, 1.0) / params.scale

    # -- contract ------------------------------------------------------------------------------
    def reset_env(self, key, params):
        return self.reset_from(*self.draw_reset(key, params), params)

    def step_env(self, key, state, action, params):
        return self.step_from(state, action, self.draw_dispersion(key, params), params)

    # -- replayable reset / step ---------------------------------------------------------------
    def reset_from(self, heights, force, wind_idx, dispersion, params):
        """A fresh world from explicit draws, then gymnasium's first step (a no-op action)."""
        pad = (jnp.float32(params.width / 2), jnp.float32(params.helipad_y))
        return self.start(smooth_terrain(heights, params), pad, force, wind_idx, dispersion, params)

    State = LunarLanderState  # a subclass's state may carry more (the Mars flag's track)

    def start(self, terrain_y, flag, force, wind_idx, dispersion, params, **extra):
        """A fresh world on a given terrain polyline, with the target (flag) at `flag`; `extra`
        fills the fields a subclass's `State` adds."""
        scene = scene_of(params)
        bodies = ph.initial_bodies(scene, params.width / 2, params.height,
                                   params.leg_away / params.scale)
        state = self.State(
            time=jnp.int32(0),
            physics=ph.initial_physics(scene, bodies, params.chunks - 1),
            terrain_y=terrain_y,
            legs_contact=jnp.zeros((2,), jnp.bool_),
            game_over=jnp.bool_(False),
            prev_shaping=jnp.float32(0.0),
            wind_idx=jnp.asarray(wind_idx[0], jnp.int32),
            torque_idx=jnp.asarray(wind_idx[1], jnp.int32),
            flag=jnp.stack([jnp.asarray(flag[0], jnp.float32), jnp.asarray(flag[1], jnp.float32)]),
            **extra,
        )
        noop = jnp.zeros((2,), jnp.float32) if self.continuous else jnp.int32(0)
        # The lander spawns high above the terrain (below half the viewport): the reset's step
        # cannot touch it, so its contact solver is left out exactly (a test checks it).
        obs, state, _, _, _ = self._advance(state, noop, dispersion, params,
                                            extra_force=jnp.asarray(force, jnp.float32),
                                            contacts=self.reset_contacts)
        return obs, state.replace(time=jnp.int32(0))

    def step_from(self, state, action, dispersion, params):
        return self._advance(state, action, dispersion, params)

    reset_contacts = False  # tests set True to check that leaving contacts out is exact

    def _advance(self, state, action, dispersion, params, extra_force=None, contacts=True):
        scene = scene_of(params)
        terrain = ph.Terrain(terrain_x(params), state.terrain_y)
        bodies = state.physics.bodies
        # 1. Wind and turbulence, only while no leg touches.
        blow = jnp.asarray(params.enable_wind) & ~jnp.any(state.legs_contact)
        wind = jnp.where(blow, wave(state.wind_idx) * params.wind_power, 0.0)
        turbulence = jnp.where(blow, wave(state.torque_idx) * params.turbulence_power, 0.0)
        force = jnp.stack([wind, jnp.float32(0.0)])
        if extra_force is not None:
            force = force + extra_force
        # 2-5. Engines: impulses change the hull's velocity before the world step.
        m_power, s_power, v0, w0 = self._engines(scene, bodies, action, dispersion, params)
        bodies = bodies.replace(v=bodies.v.at[0].set(v0), w=bodies.w.at[0].set(w0))
        # ApplyLinearImpulse(..., wake=True): a fired engine wakes a sleeping island, and
        # b2Body::SetAwake zeroes its sleep timers. LunarLander ends on sleep, so only a lander
        # that sleeps on (MarsLander with sleep_ends_episode=False) ever wakes.
        fired = (m_power > 0.0) | (s_power > 0.0)
        wake = fired & ~state.physics.awake
        physics = state.physics.replace(
            bodies=bodies, awake=state.physics.awake | fired,
            sleep_time=jnp.where(wake, 0.0, state.physics.sleep_time))
        # 6. world.Step.
        physics, events = _world_step(physics, terrain, force, turbulence, state.legs_contact,
                                      params, contacts)
        game_over = state.game_over | events.hull_begin
        state = state.replace(
            time=state.time + 1,
            physics=physics,
            legs_contact=events.leg_contact,
            game_over=game_over,
            wind_idx=state.wind_idx + blow.astype(jnp.int32),
            torque_idx=state.torque_idx + blow.astype(jnp.int32),
        )
        state = self.move_target(state, params)
        obs = self.get_obs(state, params)
        reward, terminated, shaping, info = self.outcome(obs, state, m_power, s_power, params)
        state = state.replace(prev_shaping=shaping)
        return obs, state, reward.astype(jnp.float32), terminated, info

    def move_target(self, state, params):
        """The target after the world step (LunarLander's pad stays put)."""
        return state

    def outcome(self, obs, state, m_power, s_power, params):
        """gymnasium's reward and termination: (reward, terminated, shaping, info)."""
        shaping = (
            -100.0 * jnp.sqrt(obs[0] ** 2 + obs[1] ** 2)
            - 100.0 * jnp.sqrt(obs[2] ** 2 + obs[3] ** 2)
            - 100.0 * jnp.abs(obs[4])
            + 10.0 * obs[6]
            + 10.0 * obs[7]
        )
        reward = shaping - state.prev_shaping - 0.30 * m_power - 0.03 * s_power
        out = jnp.abs(obs[0]) >= 1.0
        crashed = state.game_over | out
        landed = ~state.physics.awake
        reward = jnp.where(crashed, CRASH_PENALTY, reward)
        reward = jnp.where(landed, LANDING_BONUS, reward)
        info = {"landed": landed, "crashed": state.game_over, "out_of_bounds": out}
        return reward, crashed | landed, shaping, info

    def _engines(self, scene, bodies, action, dispersion, params):
        a = bodies.a[0]
        ox0, oy0 = ph.hull_origin(scene, bodies.c[0], a)
        tip = (jnp.sin(a), jnp.cos(a))
        side = (-tip[1], tip[0])
        d0, d1 = dispersion[0], dispersion[1]
        m_power, s_power, direction = throttle(action, self.continuous)
        inv_m, inv_i = 1.0 / scene.hull_mass, 1.0 / scene.hull_inertia
        v, w = bodies.v[0], bodies.w[0]
        c = bodies.c[0]
        # Main engine.
        my = params.main_engine_y / params.scale
        ox = tip[0] * (my + 2 * d0) + side[0] * d1
        oy = -tip[1] * (my + 2 * d0) - side[1] * d1
        jx, jy = -ox * params.main_engine_power * m_power, -oy * params.main_engine_power * m_power
        px, py = ox0 + ox, oy0 + oy
        v = v + jnp.stack([jx, jy]) * inv_m
        w = w + inv_i * ((px - c[0]) * jy - (py - c[1]) * jx)
        # Side engines, with gymnasium's 17-vs-14 application point.
        away = params.side_engine_away / params.scale
        ox = tip[0] * d0 + side[0] * (3 * d1 + direction * away)
        oy = -tip[1] * d0 - side[1] * (3 * d1 + direction * away)
        jx, jy = -ox * params.side_engine_power * s_power, -oy * params.side_engine_power * s_power
        px = ox0 + ox - tip[0] * 17 / params.scale
        py = oy0 + oy + tip[1] * params.side_engine_height / params.scale
        v = v + jnp.stack([jx, jy]) * inv_m
        w = w + inv_i * ((px - c[0]) * jy - (py - c[1]) * jx)
        return m_power, s_power, v, w

    def get_obs(self, state, params):
        half_w = params.width / 2
        target_y = params.helipad_y + params.leg_down / params.scale
        return jnp.stack(self.spec_obs(state, params, half_w, target_y)).astype(jnp.float32)

    def spec_obs(self, state, params, target_x, target_y) -> list:
        """The spec's 8 observation numbers relative to the target point (x, y) in world units,
        as a list (Mars appends its own): position, velocity, angle, angular velocity, legs."""
        scene = scene_of(params)
        b = state.physics.bodies
        px, py = ph.hull_origin(scene, b.c[0], b.a[0])
        half_w, half_h = params.width / 2, params.height / 2
        return [
            (px - target_x) / half_w,
            (py - target_y) / half_h,
            b.v[0, 0] * half_w / params.fps,
            b.v[0, 1] * half_h / params.fps,
            b.a[0],
            20.0 * b.w[0] / params.fps,
            state.legs_contact[0].astype(jnp.float32),
            state.legs_contact[1].astype(jnp.float32),
        ]


class LunarLanderContinuous(LunarLander):
    """Main throttle in [-1, 1] (off below 0, 50-100% above) and side engines for |a1| > 0.5."""

    id = "LunarLanderContinuous-v3"
    continuous = True


def heuristic(obs, continuous: bool, x_gain: float = 0.5, vx_gain: float = 1.0,
              hover_gain: float = 0.55):
    """gymnasium's `heuristic()` controller, in JAX (its gains are the defaults)."""
    s = obs
    angle_targ = jnp.clip(s[0] * x_gain + s[2] * vx_gain, -0.4, 0.4)
    hover_targ = hover_gain * jnp.abs(s[0])
    angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0
    hover_todo = (hover_targ - s[1]) * 0.5 - s[3] * 0.5
    legs = (s[6] > 0) | (s[7] > 0)
    angle_todo = jnp.where(legs, 0.0, angle_todo)
    hover_todo = jnp.where(legs, -s[3] * 0.5, hover_todo)
    if continuous:
        return jnp.clip(jnp.stack([hover_todo * 20 - 1, -angle_todo * 20]), -1.0, 1.0)
    a = jnp.where(angle_todo > 0.05, 1, 0)
    a = jnp.where(angle_todo < -0.05, 3, a)
    a = jnp.where((hover_todo > jnp.abs(angle_todo)) & (hover_todo > 0.05), 2, a)
    return a.astype(jnp.int32)
