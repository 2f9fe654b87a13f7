"""MarsLander-v0 and MarsLanderContinuous-v0: a harder LunarLander on the same Box2D port.

What changes (../shared/specs/mars_lander.md), all of it params, one solver for both landers:
- **A random flag each episode**, with a flat pad under it at least 2.5x the leg span wide;
- **rough terrain**: 21 chunks of multi-octave random sines plus noise (`roughness` scales it),
  always below half the viewport, so below the spawn height;
- **a less stable lander**: a taller hull (centre of mass 0.31 m above the origin instead of
  0.10), legs closer together and closer to vertical;
- **stronger engines** (main 20 instead of 13, side 1.0 instead of 0.6; thrust/weight 2.1);
- **the observation** is LunarLander's with x and y measured from the flag (y from the height at
  which this lander rests on the pad, so it reads ~0 there as LunarLander's does); `lookahead` > 0
  appends the terrain height at that many points ahead of the lander (relative to its height);
  `observe_rest` appends the fraction of Box2D's 0.5 s sleep time the lander has been at rest;
  `observe_zone` appends 1 inside the 0.5 m landing zone, 0 outside;
- **a moving flag** (`flag_speed` > 0, the spec's "future work"): the flag travels back and forth
  along its flat pad, the platform it stands on, and its velocity is appended to the observation.

Reward, the spec's list read as a potential-based shaping plus per-step and terminal terms (the
observation's normalised units; d = the distance to the flag, sqrt(s0^2 + s1^2)):
    phi    = -150 d - 100 |v| - 80 |angle| + 10 (leg 1) + 10 (leg 2)   (legs: a reward for contact)
    reward = phi - phi_prev + (0.5 if d <= 0.05 else 0.3 if d <= 0.1 else -0.1)
             - 0.05 main power - 0.001 side power    (`main_engine_cost`, `side_engine_cost`)
    crash (hull contact), out of frame (|s0'| >= 1 in world x, or above 1.3 x the viewport): -200
    landed: +150, terminal.     (`crash_penalty`, `landing_bonus`)
`zone_bonus_scale` (1: the spec) scales the +0.5 / +0.3; at 1, a lander hovering on the flag for
a whole episode is paid more (up to +500) than one that lands (+150).
**Landed** means: both legs touching the ground (Box2D's IsTouching, not the contact flags), no hull contact, the island asleep by Box2D's rule (all
bodies below 0.01 m/s and 2 deg/s for 0.5 s) and |x - flag_x| <= 0.05 (normalised: 0.5 m). Falling
asleep anywhere else ends the episode with no bonus (`sleep_ends_episode`, the default), or, with
`sleep_ends_episode=False`, leaves the lander asleep where it is, paid the per-step zone reward,
until an engine wakes it (Box2D's impulses wake a sleeping body).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Box
from envs.lander import physics as ph
from envs.lander.lunar_lander import (
    LunarLander,
    LunarLanderParams,
    LunarLanderState,
    lander_endings,
    scene_of,
    terrain_x,
)
from envs.lander.lunar_lander import heuristic as lunar_heuristic

static = functools.partial(struct.field, pytree_node=False)
# The spec's terminal rewards, paid instead of the step's reward (the params' defaults;
# `MarsLander.endings` reads an episode's ending from the params' values).
LANDING_BONUS, CRASH_PENALTY = 150.0, -200.0
# |x - flag_x| in observation units (0.5 m): the landing rule's zone and the +0.5 zone.
LANDING_ZONE = 0.05


@struct.dataclass
class MarsLanderParams(LunarLanderParams):
    main_engine_power: float = 20.0
    side_engine_power: float = 1.0
    roughness: float = 1.0  # 0 = flat ground (the easiest setting)
    chunks: int = static(default=21)
    pad_chunks: int = static(default=5)  # flat segments under the flag: 5 m
    lander_poly: tuple = static(default=((-12, 30), (-15, 10), (-15, -10), (15, -10), (15, 10),
                                         (12, 30)))
    leg_away: float = static(default=14.0)
    leg_limits: tuple = static(default=(0.15, 0.5))
    lookahead: int = static(default=0)  # terrain heights appended to the observation
    lookahead_spacing: float = static(default=1.0)  # metres between look-ahead samples
    two_flags: bool = static(default=False)  # one flag, at the target
    # True: append how long the lander has been at rest, as a fraction of Box2D's 0.5 s sleep
    # time (0 in flight, 1 when it falls asleep). The landing rule counts on that hidden timer:
    # without it, a lander standing on the flag cannot see how near it is to landing.
    observe_rest: bool = static(default=False)
    # True: append 1.0 while |x - flag_x| <= 0.05 (the landing rule's zone), else 0.0. A function
    # of the first number, told apart for the Q-network: a lander resting 0.51 m from the flag
    # earns nothing, one at 0.49 m the landing bonus, and x reads 0.051 against 0.049.
    observe_zone: bool = static(default=False)
    # The hull origin's height above the pad when the lander rests on it (measured on flat ground;
    # LunarLander's leg_down / scale, 0.60 m, is its own). The observation's y is measured from
    # there, so it reads ~0 on the pad as LunarLander's does, and the +0.5 zone (d <= 0.05) is the
    # 0.5 m landing zone. From leg_down / scale it read 0.036 at rest: a 0.3 m zone.
    rest_height: float = static(default=0.84)
    # True: falling asleep outside the landing zone ends the episode with no bonus. False: the
    # lander sleeps there (earning the zone's per-step reward) until an engine wakes it.
    sleep_ends_episode: bool = True  # a leaf: both settings share one compiled step
    # Scale of the per-step bonuses near the flag (+0.5 within 0.05, +0.3 within 0.1; the -0.1
    # elsewhere stays): 1 is the spec's reward. Over a 1000-step episode, hovering on the flag
    # pays up to +500 against the landing's +150, so an agent may learn to stay up; 0 leaves
    # only the shaping, the landing bonus and the costs. A leaf: one compiled step for any value.
    zone_bonus_scale: float = 1.0
    # The per-step engine costs, per unit of power (the spec's 0.05 and 0.001; LunarLander's are
    # 0.3 and 0.03). At 0.001, a side-engine pulse costs next to nothing, so an agent standing on
    # the flag loses almost nothing by the pulses that keep it awake. Leaves: one compiled step.
    main_engine_cost: float = 0.05
    side_engine_cost: float = 0.001
    # The terminal rewards (the spec's +150 and -200). Other values change what an agent is
    # trained on, not what counts as landed; `MarsLander.endings` reads them. With
    # gamma 0.99 a landing 250 steps away is worth (150 + 200) x 0.99^250 = 28 over a crash:
    # a larger gap asks for a more careful approach. Leaves: one compiled step for any value.
    landing_bonus: float = LANDING_BONUS
    crash_penalty: float = CRASH_PENALTY
    # > 0: the flag moves at this speed (m/s) along its pad from a random point, in a random
    # direction, turning back where the flat ground left on its far side would be narrower than
    # 1.25 leg spans (so 2.5 leg spans of flat pad are always centred on it; on the default
    # 5 m pad it travels 2.67 m). Its velocity is appended to the observation, last, in the
    # units of the lander's (obs[2]). Landed is judged at the flag's position then. The pad is
    # static ground: the flag moves over it, the lander lands on the ground, not on a moving body.
    # 0 (the spec): the flag stands still, and the resets and steps are those without the param.
    flag_speed: float = static(default=0.0)


@struct.dataclass
class MarsLanderState(LunarLanderState):
    # (3,) a moving flag's path along x: lowest, highest (m), velocity (m/s). None for a still
    # flag: no leaf, so the state (and a checkpoint of it) is what it was before the param.
    flag_track: jax.Array | None


def flag_half_travel(params) -> float:
    """How far (m) a moving flag may go either side of its pad's centre: to where 1.25 leg spans
    of flat pad are left beyond it (<= 0: the pad is too narrow for the flag to move)."""
    seg = params.width / (params.chunks - 1)
    leg_span = 2 * params.leg_away / params.scale
    return params.pad_chunks * seg / 2 - 1.25 * leg_span


def flag_track(key, flag_x, params):
    """(start x, track (lo, hi, velocity)) of the flag on its pad, centred at flag_x."""
    half = flag_half_travel(params)
    k_x, k_dir = jax.random.split(key)
    x = flag_x + jax.random.uniform(k_x, (), minval=-half, maxval=half)
    direction = jnp.where(jax.random.bernoulli(k_dir), 1.0, -1.0)
    track = [flag_x - half, flag_x + half, direction * params.flag_speed]
    return x, jnp.stack(track).astype(jnp.float32)


def move_flag(x, track, dt):
    """(x, track) one step of dt later: constant speed, reflected at the track's ends."""
    lo, hi, v = track[0], track[1], track[2]
    x1 = x + v * dt
    turn = (x1 > hi) | (x1 < lo)
    x1 = jnp.clip(jnp.where(x1 > hi, 2 * hi - x1, jnp.where(x1 < lo, 2 * lo - x1, x1)), lo, hi)
    return x1, track.at[2].set(jnp.where(turn, -v, v))


def mars_terrain(key, params):
    """Rough terrain with a flat pad: (vertex heights (chunks,), flag (x, y))."""
    n = params.chunks
    x = terrain_x(params)
    k_amp, k_phase, k_noise, k_pad, k_base = jax.random.split(key, 5)
    octaves = jnp.array([1.0, 2.0, 4.0, 8.0])
    amps = jax.random.uniform(k_amp, (4,), minval=0.5, maxval=1.0) * jnp.array([1.6, 0.9, 0.5, 0.3])
    phases = jax.random.uniform(k_phase, (4,), maxval=2 * math.pi)
    waves = amps[:, None] * jnp.sin(2 * math.pi * octaves[:, None] * x[None, :] / params.width
                                    + phases[:, None])
    noise = jax.random.uniform(k_noise, (n,), minval=-0.4, maxval=0.4)
    base = jax.random.uniform(k_base, (), minval=2.0, maxval=3.5)
    y = base + params.roughness * (waves.sum(0) + noise)
    # The pad: pad_chunks flat segments at a random place away from the edges.
    first = jax.random.randint(k_pad, (), 2, n - 2 - params.pad_chunks)
    idx = jnp.arange(n)
    on_pad = (idx >= first) & (idx <= first + params.pad_chunks)
    pad_y = jnp.clip(jnp.sum(jnp.where(on_pad, y, 0.0)) / (params.pad_chunks + 1), 0.5,
                     params.height / 2 - 1.0)
    y = jnp.where(on_pad, pad_y, y)
    y = jnp.clip(y, 0.2, params.height / 2)  # below the spawn height, always
    flag_x = x[first] + 0.5 * params.pad_chunks * (x[1] - x[0])
    return y.astype(jnp.float32), (flag_x, pad_y)


class MarsLander(LunarLander):
    """Land next to a random flag on rough ground. Discrete: 0 noop, 1 left, 2 main, 3 right."""

    id = "MarsLander-v0"
    continuous = False
    State = MarsLanderState

    @property
    def default_params(self) -> MarsLanderParams:
        return MarsLanderParams()

    def observation_space(self, params):
        n = (8 + params.lookahead + int(params.observe_rest) + int(params.observe_zone)
             + int(params.flag_speed > 0))
        return Box(-jnp.inf, jnp.inf, (n,))

    def check_params(self, params):
        super().check_params(params)
        self.check_ranges(params, positive=("lookahead_spacing",), non_negative=("roughness",))
        if not params.flag_speed >= 0:
            raise ValueError(f"param 'flag_speed' of {self.id} must be >= 0 (m/s; 0: a still "
                             f"flag), got {params.flag_speed}")
        if params.flag_speed > 0 and flag_half_travel(params) <= 0:
            raise ValueError(f"a moving flag needs a pad wider than 2.5 leg spans to move on; "
                             f"pad_chunks={params.pad_chunks} leaves it no room (the default: 5)")

    def reset_env(self, key, params):
        k_terrain, k_rest = jax.random.split(key)
        terrain_y, (flag_x, flag_y) = mars_terrain(k_terrain, params)
        _, force, wind, dispersion = self.draw_reset(k_rest, params)
        self.check_params(params)
        if params.flag_speed > 0:  # a key of its own: the other draws stay those of a still flag
            flag_x, track = flag_track(jax.random.fold_in(key, 1), flag_x, params)
        else:
            track = None
        return self.start(terrain_y, (flag_x, flag_y), force, wind, dispersion, params,
                          flag_track=track)

    def move_target(self, state, params):
        if not params.flag_speed > 0:
            return state
        x, track = move_flag(state.flag[0], state.flag_track, 1.0 / params.fps)
        return state.replace(flag=state.flag.at[0].set(x), flag_track=track)

    def success_rule(self, params):
        """Landed: the episode terminates with the landing bonus, which the env pays exactly
        when its "landed" rule holds."""
        return self.endings(params)["landed"]

    def endings(self, params):
        # As float32, the env's reward dtype: a final reward read back as a Python float (one
        # recorded episode) then still equals a bonus like 150.1.
        bonus, penalty = (jnp.asarray(x, jnp.float32)
                          for x in (params.landing_bonus, params.crash_penalty))
        return lander_endings(bonus, penalty, asleep_ending=True)

    def get_obs(self, state, params):
        scene = scene_of(params)
        b = state.physics.bodies
        px, py = ph.hull_origin(scene, b.c[0], b.a[0])
        half_w, half_h = params.width / 2, params.height / 2
        obs = self.spec_obs(state, params, state.flag[0], state.flag[1] + params.rest_height)
        if params.lookahead:
            # Heights ahead in the direction of travel (toward the flag when hovering).
            direction = jnp.where(b.v[0, 0] >= 0, 1.0, -1.0)
            xs = px + direction * params.lookahead_spacing * (1 + jnp.arange(params.lookahead))
            hs = jnp.interp(xs, terrain_x(params), state.terrain_y)
            obs.extend(list((hs - py) / half_h))
        if params.observe_rest:
            obs.append(jnp.minimum(jnp.min(state.physics.sleep_time) / ph.TIME_TO_SLEEP, 1.0))
        if params.observe_zone:
            obs.append((jnp.abs(obs[0]) <= LANDING_ZONE).astype(jnp.float32))
        if params.flag_speed > 0:
            obs.append(state.flag_track[2] * half_w / params.fps)
        return jnp.stack(obs).astype(jnp.float32)

    def outcome(self, obs, state, m_power, s_power, params):
        dist = jnp.sqrt(obs[0] ** 2 + obs[1] ** 2)
        shaping = (
            -150.0 * dist
            - 100.0 * jnp.sqrt(obs[2] ** 2 + obs[3] ** 2)
            - 80.0 * jnp.abs(obs[4])
            + 10.0 * obs[6]
            + 10.0 * obs[7]
        )
        bonus = params.zone_bonus_scale
        near = jnp.where(dist <= LANDING_ZONE, 0.5 * bonus,
                         jnp.where(dist <= 0.1, 0.3 * bonus, -0.1))
        reward = (shaping - state.prev_shaping + near - params.main_engine_cost * m_power
                  - params.side_engine_cost * s_power)
        scene = scene_of(params)
        b = state.physics.bodies
        px, py = ph.hull_origin(scene, b.c[0], b.a[0])
        out = (jnp.abs(px - params.width / 2) >= params.width / 2) | (py > 1.3 * params.height)
        crashed = state.game_over | out
        asleep = ~state.physics.awake
        # Physical contact, not gymnasium's flags: a leg resting across a pad vertex drops its
        # flag (the flag-drop quirk) while it stands on the ground.
        legs_down = state.physics.leg_touching.any(axis=1).all()
        landed = asleep & legs_down & ~state.game_over & \
            (jnp.abs(px - state.flag[0]) <= LANDING_ZONE * params.width / 2)
        reward = jnp.where(crashed, params.crash_penalty, reward)
        reward = jnp.where(landed, params.landing_bonus, reward)
        info = {"landed": landed, "crashed": state.game_over, "out_of_bounds": out,
                "asleep_elsewhere": asleep & ~landed}
        stop = jnp.where(params.sleep_ends_episode, asleep, landed)
        return reward, crashed | stop, shaping, info


class MarsLanderContinuous(MarsLander):
    id = "MarsLanderContinuous-v0"
    continuous = True



# How far ahead of a moving flag the heuristic sets down (m): just inside the 0.5 m zone, so the
# flag crosses the whole zone while the lander settles and its 0.5 s sleep timer runs. On flat
# ground at 0.25 m/s: 62.5% of 200 landed, 55% at 0.25 m, 40% with none.
LEAD = 0.45


def heuristic(obs, continuous: bool, params=None):
    """gymnasium's heuristic retargeted to the flag (the observation is already relative to it),
    with gains for the 0.5 m landing zone: stronger x correction and a hover target that keeps
    altitude until the lander is over the pad. Given params with a moving flag, it steers by the
    velocity relative to the flag (the observation's last number) to a point `LEAD` m ahead."""
    if params is not None and params.flag_speed > 0:
        lead = LEAD * jnp.sign(obs[-1]) / (params.width / 2)
        obs = obs.at[0].add(-lead).at[2].add(-obs[-1])
    return lunar_heuristic(obs, continuous, x_gain=1.0, vx_gain=2.0, hover_gain=2.0)
