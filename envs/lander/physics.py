"""A specialised port of Box2D 2.3's island solver for the lunar-lander scene, in float32 JAX.

The scene is fixed: a hull and two legs (dynamic), two revolute joints with motor and limits, and a
static terrain polyline. Everything Box2D does for this scene is mirrored in its order
(``b2World::Step``):

1. **Collide** on the poses at the end of the previous step: leg-box vs terrain-edge manifolds
   (Box2D's edge-reference clipping, ``b2EPCollider`` with no ghost vertices), touching flags and
   their Begin/End events. The hull is detected, not solved: its contact ends the episode.
2. **Island solve** (``b2Island::Solve``): integrate velocities, warm-start contacts then joints,
   ``velocity_iterations`` x [joints, then contacts (tangent before normal)], integrate positions
   (clamped), up to ``position_iterations`` x [contacts, then joints] with Box2D's early exit, and
   the sleep timers (0.5 s below 0.01 m/s and 2 deg/s, and the position solve converged).
3. **TOI-lite** (``b2World::SolveTOI``): a body whose core distance to the terrain would reach
   ``linearSlop`` during the step is moved back to the time of impact, its contacts Begin *now*,
   and it gets a contact-only solve (joints excluded, as in Box2D) for the rest of the step.

Documented deltas from Box2D: sequential per-point normal impulses instead of the 2-point block
solver; warm-start impulses matched per (segment, feature) instead of Box2D's contact-id keys;
linear interpolation of vertex distances instead of conservative advancement, and one TOI event
per body per step; the bottom edge at y = 0 is not modelled; hull contacts are detected only.

Body index 0 is the hull, 1 is ``legs[0]`` (i = -1, on the +x side), 2 is ``legs[1]`` (i = +1).
All functions here act on one environment; vmap them for many.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

# Box2D 2.3 settings (b2Settings.h).
LINEAR_SLOP = 0.005
ANGULAR_SLOP = 2.0 / 180.0 * math.pi
POLYGON_RADIUS = 2.0 * LINEAR_SLOP
BAUMGARTE = 0.2
TOI_BAUMGARTE = 0.75
MAX_LINEAR_CORRECTION = 0.2
MAX_ANGULAR_CORRECTION = 8.0 / 180.0 * math.pi
MAX_TRANSLATION = 2.0
MAX_ROTATION = 0.5 * math.pi
TIME_TO_SLEEP = 0.5
LINEAR_SLEEP_TOLERANCE = 0.01
ANGULAR_SLEEP_TOLERANCE = 2.0 / 180.0 * math.pi
TOTAL_RADIUS = 2.0 * POLYGON_RADIUS  # polygon skin + edge skin
TOI_TARGET = max(LINEAR_SLOP, TOTAL_RADIUS - 3.0 * LINEAR_SLOP)
TOI_TOLERANCE = 0.25 * LINEAR_SLOP
TOI_POSITION_ITERATIONS = 20

F32 = jnp.float32


# --------------------------------------------------------------------------------------------
# Scene constants (static: they shape the computation, so they live outside the traced params)
# --------------------------------------------------------------------------------------------
class Scene(NamedTuple):
    """Mass properties and geometry of the lander, derived once in float64 (numpy)."""

    hull_poly: np.ndarray  # (n, 2) hull vertices about the body origin, metres, CCW
    hull_mass: float
    hull_center: tuple[float, float]  # local centre of mass
    hull_inertia: float  # about the centre of mass
    leg_half: tuple[float, float]  # box half-extents
    leg_mass: float
    leg_inertia: float
    leg_sign: tuple[float, float]  # i of legs[0], legs[1]
    anchor_b: tuple[tuple[float, float], tuple[float, float]]  # leg-local joint anchors
    reference_angle: tuple[float, float]
    lower: tuple[float, float]
    upper: tuple[float, float]
    motor_speed: tuple[float, float]
    max_motor_torque: float
    leg_friction: float  # mixed leg-terrain friction


def polygon_mass(vertices: np.ndarray, density: float) -> tuple[float, np.ndarray, float]:
    """Box2D 2.3 ``b2PolygonShape::ComputeMass``: mass, centroid, inertia about the origin."""
    v = np.asarray(vertices, np.float64)
    s = v.mean(axis=0)
    area, center, inertia = 0.0, np.zeros(2), 0.0
    for k in range(len(v)):
        e1, e2 = v[k] - s, v[(k + 1) % len(v)] - s
        d = e1[0] * e2[1] - e1[1] * e2[0]
        tri = 0.5 * d
        area += tri
        center += tri * (e1 + e2) / 3.0
        intx2 = e1[0] * e1[0] + e2[0] * e1[0] + e2[0] * e2[0]
        inty2 = e1[1] * e1[1] + e2[1] * e1[1] + e2[1] * e2[1]
        inertia += (0.25 / 3.0 * d) * (intx2 + inty2)
    mass = density * area
    center = center / area
    # Box2D: I about s, shifted to the centroid and back to the body origin.
    inertia_origin = density * inertia + mass * ((center + s) @ (center + s) - center @ center)
    return mass, center + s, inertia_origin


def convex_hull_ccw(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Box2D re-orders polygon vertices the same way)."""
    pts = sorted(map(tuple, np.asarray(points, np.float64)))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def make_scene(geometry) -> Scene:
    """Derive the scene from a params object's static geometry fields (pixels, as gymnasium)."""
    g = geometry
    scale = g.scale
    hull = convex_hull_ccw(np.asarray(g.lander_poly, np.float64) / scale)
    hull_mass, hull_center, inertia_origin = polygon_mass(hull, g.hull_density)
    hull_inertia = inertia_origin - hull_mass * (hull_center @ hull_center)
    hw, hh = g.leg_w / scale, g.leg_h / scale
    leg_mass = g.leg_density * (2 * hw) * (2 * hh)
    leg_inertia = leg_mass * ((2 * hw) ** 2 + (2 * hh) ** 2) / 12.0
    signs = (-1.0, 1.0)
    lo, hi = g.leg_limits  # for i = -1; mirrored for i = +1
    return Scene(
        hull_poly=hull,
        hull_mass=float(hull_mass),
        hull_center=(float(hull_center[0]), float(hull_center[1])),
        hull_inertia=float(hull_inertia),
        leg_half=(hw, hh),
        leg_mass=float(leg_mass),
        leg_inertia=float(leg_inertia),
        leg_sign=signs,
        anchor_b=tuple((i * g.leg_away / scale, g.leg_down / scale) for i in signs),
        reference_angle=tuple(i * g.leg_angle for i in signs),
        lower=(lo, -hi),
        upper=(hi, -lo),
        motor_speed=tuple(i * g.leg_motor_speed for i in signs),
        max_motor_torque=float(g.leg_spring_torque),
        leg_friction=float(math.sqrt(g.leg_friction * g.ground_friction)),
    )


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------
@struct.dataclass
class Bodies:
    """Per-body state, index 0 hull, 1-2 legs: centre of mass, angle, velocities."""

    c: jax.Array  # (3, 2)
    a: jax.Array  # (3,)
    v: jax.Array  # (3, 2)
    w: jax.Array  # (3,)


@struct.dataclass
class Physics:
    bodies: Bodies
    joint_impulse: jax.Array  # (2, 3) accumulated point (x, y) and limit (z) impulses
    motor_impulse: jax.Array  # (2,)
    limit_state: jax.Array  # (2,) int32: 0 inactive, 1 at lower, 2 at upper
    contact_seg: jax.Array  # (2 legs, 2 slots) int32 segment of each manifold, -1 none
    contact_id: jax.Array  # (2, 2, 2) int32 feature id of each manifold point, -1 none
    normal_impulse: jax.Array  # (2, 2, 2) stored for warm starting
    tangent_impulse: jax.Array  # (2, 2, 2)
    leg_touching: jax.Array  # (2, segments) bool: Box2D's contact->IsTouching per fixture pair
    hull_touching: jax.Array  # (segments,) bool
    sleep_time: jax.Array  # (3,)
    awake: jax.Array  # bool: the island is awake


class StepEvents(NamedTuple):
    """What the contact listener saw during one world step."""

    leg_contact: jax.Array  # (2,) bool: ground_contact after this step's Begin/End events
    hull_begin: jax.Array  # bool: the hull began touching the terrain (game over)


def rot(a):
    return jnp.cos(a), jnp.sin(a)


def initial_bodies(scene: Scene, origin_x: float, origin_y: float, leg_away: float) -> Bodies:
    """Box2D's creation poses: hull at the origin, legs beside it, angled +-leg_angle."""
    cxh, cyh = scene.hull_center
    c = [(origin_x + cxh, origin_y + cyh)]
    a = [0.0]
    for k, i in enumerate(scene.leg_sign):
        c.append((origin_x - i * leg_away, origin_y))
        a.append(scene.reference_angle[k])
    return Bodies(
        c=jnp.asarray(c, F32), a=jnp.asarray(a, F32), v=jnp.zeros((3, 2), F32),
        w=jnp.zeros((3,), F32),
    )


def initial_physics(scene: Scene, bodies: Bodies, segments: int) -> Physics:
    return Physics(
        bodies=bodies,
        joint_impulse=jnp.zeros((2, 3), F32),
        motor_impulse=jnp.zeros((2,), F32),
        limit_state=jnp.zeros((2,), jnp.int32),
        contact_seg=jnp.full((2, 2), -1, jnp.int32),
        contact_id=jnp.full((2, 2, 2), -1, jnp.int32),
        normal_impulse=jnp.zeros((2, 2, 2), F32),
        tangent_impulse=jnp.zeros((2, 2, 2), F32),
        leg_touching=jnp.zeros((2, segments), jnp.bool_),
        hull_touching=jnp.zeros((segments,), jnp.bool_),
        sleep_time=jnp.zeros((3,), F32),
        awake=jnp.bool_(True),
    )


def hull_origin(scene: Scene, c, a):
    """Body origin from the centre of mass: p = c - R(a) * local_center."""
    cs, sn = rot(a)
    lx, ly = scene.hull_center
    return c[0] - (cs * lx - sn * ly), c[1] - (sn * lx + cs * ly)


# --------------------------------------------------------------------------------------------
# Terrain and contact generation
# --------------------------------------------------------------------------------------------
class Terrain(NamedTuple):
    x: jax.Array  # (n+1,) vertex x, increasing
    y: jax.Array  # (n+1,) vertex y


def segment_frame(terrain: Terrain, k):
    """Start point, unit tangent, upward unit normal and length of segment k."""
    x1, y1 = terrain.x[k], terrain.y[k]
    ex, ey = terrain.x[k + 1] - x1, terrain.y[k + 1] - y1
    length = jnp.sqrt(ex * ex + ey * ey)
    tx, ty = ex / length, ey / length
    return x1, y1, tx, ty, -ty, tx, length


def segment_slots(terrain: Terrain, x):
    """The (at most) two segments a small body centred at x can touch: the one under it and the
    neighbour on its nearer side (-1 where there is none)."""
    n = terrain.x.shape[0] - 1
    dx = (terrain.x[-1] - terrain.x[0]) / n
    f = (x - terrain.x[0]) / dx
    k0 = jnp.clip(jnp.floor(f).astype(jnp.int32), 0, n - 1)
    k1 = jnp.where(f - k0 > 0.5, k0 + 1, k0 - 1)
    k1 = jnp.where((k1 < 0) | (k1 > n - 1), -1, k1)
    return jnp.stack([k0, k1])


_BOX_VERTS = ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))  # b2PolygonShape::SetAsBox
_BOX_NORMALS = ((0.0, -1.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0))


class Manifold(NamedTuple):
    """Leg-vs-segment manifold: up to two points fixed in the leg frame (Box2D faceA type)."""

    active: jax.Array  # (2,) bool
    local: jax.Array  # (2, 2) point in the leg's local frame
    feature: jax.Array  # (2,) int32 id for warm-start matching
    normal: jax.Array  # (2,) world normal (segment's, upward)
    plane: jax.Array  # (2,) a point of the segment line


def leg_manifold(scene: Scene, c, a, terrain: Terrain, k) -> Manifold:
    """Box2D's edge-reference manifold of a leg box against segment k (k may be -1: none)."""
    kk = jnp.maximum(k, 0)
    x1, y1, tx, ty, nx, ny, length = segment_frame(terrain, kk)
    cs, sn = rot(a)
    hw, hh = scene.leg_half
    # Incident face: the box face most anti-parallel to the segment normal.
    dots = jnp.stack([nx * (cs * ux - sn * uy) + ny * (sn * ux + cs * uy)
                      for ux, uy in _BOX_NORMALS])
    face = jnp.argmin(dots).astype(jnp.int32)
    verts = jnp.asarray([(hw * vx, hh * vy) for vx, vy in _BOX_VERTS], F32)
    l1 = verts[face]
    l2 = verts[(face + 1) % 4]

    def world(p):
        return c[0] + cs * p[0] - sn * p[1], c[1] + sn * p[0] + cs * p[1]

    w1, w2 = world(l1), world(l2)
    u1 = tx * (w1[0] - x1) + ty * (w1[1] - y1)
    u2 = tx * (w2[0] - x1) + ty * (w2[1] - y1)
    # Clip the incident edge to the segment's side planes: u in [0, length].
    du = u2 - u1
    safe = jnp.where(jnp.abs(du) > 1e-12, du, 1e-12)
    s_a = (0.0 - u1) / safe
    s_b = (length - u1) / safe
    s_lo = jnp.clip(jnp.where(du >= 0, s_a, s_b), 0.0, 1.0)
    s_hi = jnp.clip(jnp.where(du >= 0, s_b, s_a), 0.0, 1.0)
    lo_in = jnp.where(jnp.abs(du) > 1e-12, True, (u1 >= 0) & (u1 <= length))
    overlap = (s_lo < s_hi) & lo_in
    s_lo = jnp.where(jnp.abs(du) > 1e-12, s_lo, 0.0)
    s_hi = jnp.where(jnp.abs(du) > 1e-12, s_hi, 1.0)
    svals = jnp.stack([s_lo, s_hi])
    local = l1[None, :] + svals[:, None] * (l2 - l1)[None, :]
    wx = c[0] + cs * local[:, 0] - sn * local[:, 1]
    wy = c[1] + sn * local[:, 0] + cs * local[:, 1]
    sep = nx * (wx - x1) + ny * (wy - y1)
    active = overlap & (sep <= TOTAL_RADIUS) & (k >= 0)
    clipped = jnp.stack([s_lo > 0.0, s_hi < 1.0])
    feature = face * 4 + jnp.array([0, 1], jnp.int32) + 2 * clipped.astype(jnp.int32)
    return Manifold(active, local, feature, jnp.stack([nx, ny]), jnp.stack([x1, y1]))


def polygon_segment_distance(poly_world, terrain: Terrain, k):
    """Signed distance of a convex polygon's core to segment k: hull vertices against the segment,
    and the segment's endpoints against the polygon's faces (negative when overlapping)."""
    kk = jnp.maximum(k, 0)
    x1, y1, tx, ty, nx, ny, length = segment_frame(terrain, kk)
    px, py = poly_world[:, 0], poly_world[:, 1]
    u = tx * (px - x1) + ty * (py - y1)
    d_line = nx * (px - x1) + ny * (py - y1)
    uc = jnp.clip(u, 0.0, length)
    ex, ey = px - (x1 + uc * tx), py - (y1 + uc * ty)
    d_end = jnp.sqrt(ex * ex + ey * ey)
    d_vert = jnp.where((u >= 0) & (u <= length), d_line, jnp.maximum(d_end, jnp.abs(d_line)))
    # Segment endpoints vs polygon faces (max over face planes = SAT separation).
    q = jnp.stack([jnp.stack([x1, y1]), jnp.stack([terrain.x[kk + 1], terrain.y[kk + 1]])])
    nxt = jnp.roll(poly_world, -1, axis=0)
    fx, fy = nxt[:, 0] - px, nxt[:, 1] - py
    fl = jnp.sqrt(fx * fx + fy * fy)
    fnx, fny = fy / fl, -fx / fl  # outward normal of a CCW polygon
    plane = fnx[None, :] * (q[:, 0:1] - px[None, :]) + fny[None, :] * (q[:, 1:2] - py[None, :])
    d_q = jnp.max(plane, axis=1)
    d = jnp.minimum(jnp.min(d_vert), jnp.min(d_q))
    return jnp.where(k >= 0, d, jnp.inf)


def hull_world(scene: Scene, c, a):
    ox, oy = hull_origin(scene, c, a)
    cs, sn = rot(a)
    p = jnp.asarray(scene.hull_poly, F32)
    return jnp.stack([ox + cs * p[:, 0] - sn * p[:, 1], oy + sn * p[:, 0] + cs * p[:, 1]], axis=1)


def hull_distance(scene: Scene, c, a, terrain: Terrain):
    slots = segment_slots(terrain, c[0])
    poly = hull_world(scene, c, a)
    d = jax.vmap(lambda k: polygon_segment_distance(poly, terrain, k))(slots)
    return slots, d


def scatter_touching(slots, touching, segments):
    """(2,) slot flags -> (segments,) per-segment flags."""
    idx = jnp.arange(segments)
    return jnp.any((slots[:, None] == idx[None, :]) & touching[:, None], axis=0)


def flag_events(old_touch, new_touch, flag):
    """gymnasium's listener: any BeginContact sets the flag, any EndContact clears it. Within one
    update the newest contact is processed first, so an ending contact wins over a beginning one
    (the flag drop when a leg crosses a terrain vertex)."""
    begin = jnp.any(new_touch & ~old_touch)
    end = jnp.any(old_touch & ~new_touch)
    return jnp.where(end, False, jnp.where(begin, True, flag)), begin


# --------------------------------------------------------------------------------------------
# Constraint solvers
# --------------------------------------------------------------------------------------------
def _mass(scene: Scene):
    inv_m = (1.0 / scene.hull_mass, 1.0 / scene.leg_mass, 1.0 / scene.leg_mass)
    inv_i = (1.0 / scene.hull_inertia, 1.0 / scene.leg_inertia, 1.0 / scene.leg_inertia)
    return inv_m, inv_i


class ContactPoints(NamedTuple):
    """Velocity constraints of the leg contact points, flattened to (legs, slots, points)."""

    active: jax.Array  # (2, 2, 2)
    nx: jax.Array
    ny: jax.Array
    rx: jax.Array  # from the leg's centre of mass to the world contact point
    ry: jax.Array
    normal_mass: jax.Array
    tangent_mass: jax.Array


def contact_velocity_setup(scene: Scene, bodies: Bodies, manifolds: Manifold, legs=(0, 1)):
    """b2ContactSolver::InitializeVelocityConstraints for the legs' manifolds."""
    inv_m, inv_i = _mass(scene)
    cols = {k: [] for k in ContactPoints._fields}
    for leg in (0, 1):
        b = leg + 1
        if leg not in legs:  # a TOI solve's other leg: no points
            for k in cols:
                cols[k] += [jnp.zeros((2,), jnp.bool_ if k == "active" else F32)] * 2
            continue
        cs, sn = rot(bodies.a[b])
        cx, cy = bodies.c[b, 0], bodies.c[b, 1]
        for slot in (0, 1):
            m = jax.tree.map(lambda x: x[leg, slot], manifolds)
            nx, ny = m.normal[0], m.normal[1]
            px = cx + cs * m.local[:, 0] - sn * m.local[:, 1]
            py = cy + sn * m.local[:, 0] + cs * m.local[:, 1]
            sep = nx * (px - m.plane[0]) + ny * (py - m.plane[1])
            # World point: midway between the two skins (b2WorldManifold::Initialize, faceA).
            wx, wy = px - 0.5 * sep * nx, py - 0.5 * sep * ny
            rx, ry = wx - cx, wy - cy
            rn = rx * ny - ry * nx
            tx, ty = ny, -nx  # tangent = cross(n, 1)
            rt = rx * ty - ry * tx
            cols["active"].append(m.active)
            cols["nx"].append(jnp.broadcast_to(nx, (2,)))
            cols["ny"].append(jnp.broadcast_to(ny, (2,)))
            cols["rx"].append(rx)
            cols["ry"].append(ry)
            cols["normal_mass"].append(1.0 / (inv_m[b] + inv_i[b] * rn * rn))
            cols["tangent_mass"].append(1.0 / (inv_m[b] + inv_i[b] * rt * rt))
    return ContactPoints(**{k: jnp.stack(v).reshape(2, 2, 2) for k, v in cols.items()})


def _no_fence(x):
    return x


def loop_fence(i, params):
    """A fusion boundary for the CPU: an identity on `x`, written as a conditional on the loop
    counter `i` (never negative) that the compiler cannot fold away.

    Each Gauss-Seidel update reads the one before it. XLA's CPU fusion copies an update into
    every later one that reads it, so one velocity iteration of the vmapped solver compiled to
    ~10,300 fused instructions for ~550 of arithmetic, and the step was bound by the copies.
    `lax.optimization_barrier` is removed before fusion on the CPU, so it does not help. With
    this fence after each constraint, the step at 64 envs is 2.2x faster on a 2-core CPU (and
    1.4x at 8 envs). `params.solver_fences` None picks per backend: on the CPU only, since on a
    GPU a conditional costs a launch and a host round trip (not yet measured there)."""
    on = params.solver_fences
    if not (jax.default_backend() == "cpu" if on is None else on):
        return _no_fence

    def fence(x):
        return jax.lax.cond(i >= 0, lambda y: y, lambda y: jax.tree.map(jnp.zeros_like, y), x)

    return fence


def _apply(V, b, inv_m, inv_i, px, py, rx, ry):
    """Apply impulse (px, py) at offset r to body b of the velocity list V (in place)."""
    vx, vy, w = V[b]
    V[b] = (vx + inv_m * px, vy + inv_m * py, w + inv_i * (rx * py - ry * px))


def to_list(v, w):
    return [(v[b, 0], v[b, 1], w[b]) for b in range(3)]


def from_list(V):
    return (jnp.stack([jnp.stack([V[b][0], V[b][1]]) for b in range(3)]),
            jnp.stack([V[b][2] for b in range(3)]))


def contact_warm_start(scene, v, w, cp: ContactPoints, normal_imp, tangent_imp):
    inv_m, inv_i = _mass(scene)
    V = to_list(v, w)
    for leg in (1, 0):
        b = leg + 1
        for slot in (0, 1):
            for k in (0, 1):
                i = (leg, slot, k)
                nx, ny = cp.nx[i], cp.ny[i]
                tx, ty = ny, -nx
                pn = jnp.where(cp.active[i], normal_imp[i], 0.0)
                pt = jnp.where(cp.active[i], tangent_imp[i], 0.0)
                _apply(V, b, inv_m[b], inv_i[b], pn * nx + pt * tx, pn * ny + pt * ty,
                       cp.rx[i], cp.ry[i])
    return from_list(V)


def contact_solve_velocity(scene, V, cp, ni, ti, friction, legs=(1, 0), fence=_no_fence):
    """One pass of b2ContactSolver::SolveVelocityConstraints (tangent before normal).

    Works on plain scalars: V is a list of (vx, vy, w) per body, `cp` a dict of per-point
    scalars keyed (leg, slot, k), `ni`/`ti` dicts of accumulated impulses (updated in place).
    `fence` (`loop_fence`) is applied after each point's update."""
    inv_m, inv_i = _mass(scene)
    for leg in legs:
        b = leg + 1
        for slot in (0, 1):
            # Tangent constraints first: non-penetration matters more than friction.
            for k in (0, 1):
                i = (leg, slot, k)
                act, nx, ny, rx, ry, n_mass, t_mass = cp[i]
                tx, ty = ny, -nx
                vx, vy, w = V[b]
                vt = (vx - w * ry) * tx + (vy + w * rx) * ty
                max_f = friction * ni[i]
                new = jnp.clip(ti[i] + t_mass * (-vt), -max_f, max_f)
                lam = jnp.where(act, new - ti[i], 0.0)
                ti[i] = ti[i] + lam
                _apply(V, b, inv_m[b], inv_i[b], lam * tx, lam * ty, rx, ry)
                V[b], ti[i] = fence((V[b], ti[i]))
            for k in (0, 1):
                i = (leg, slot, k)
                act, nx, ny, rx, ry, n_mass, t_mass = cp[i]
                vx, vy, w = V[b]
                vn = (vx - w * ry) * nx + (vy + w * rx) * ny
                new = jnp.maximum(ni[i] - n_mass * vn, 0.0)  # restitution 0: no velocity bias
                lam = jnp.where(act, new - ni[i], 0.0)
                ni[i] = ni[i] + lam
                _apply(V, b, inv_m[b], inv_i[b], lam * nx, lam * ny, rx, ry)
                V[b], ni[i] = fence((V[b], ni[i]))


# Bodies reordered per leg so that the leg's own body is at index 1 (hull, leg 0's, leg 1's ->
# hull, this leg's, the other's): each leg's solve then runs as leg 0's code (`_per_leg`).
_LEG_BODY_ORDER = ((0, 1, 2), (0, 2, 1))


def _per_leg(x):
    """(2, ...) views of an array or pytree whose leading axis is the bodies: leg l's view has
    its own body at index 1."""
    order = jnp.array(_LEG_BODY_ORDER)
    return jax.vmap(lambda o: jax.tree.map(lambda y: y[o], x))(order)


def _stack_legs(per_leg):
    """[leg 0's pytree, leg 1's] -> one pytree with a leading leg axis."""
    return jax.tree.map(lambda *x: jnp.stack(x), *per_leg)


def contact_solve_velocity_both(scene, V, cp, ni, ti, friction, fence=_no_fence):
    """`contact_solve_velocity` over both legs' points as one program vmapped over the legs.

    The same arithmetic as the two legs one after the other: leg 1's points act on body 2 only
    and leg 0's on body 1 only, so the legs' Gauss-Seidel sweeps are independent and their
    order does not matter; the scene has one leg mass and inertia, so each leg runs as leg 0's
    code on its own body. (The compiled program is half the size; XLA may round an operation
    of it differently in the last bit, which the Box2D reference tests absorb.) Same arguments
    as `contact_solve_velocity` (updated in place)."""
    keys = [(s, k) for s in (0, 1) for k in (0, 1)]

    def one(Vb, cpl, nil, til):
        Vl = [None, Vb, None]
        cp0 = {(0, s, k): cpl[s, k] for s, k in keys}
        ni0 = {(0, s, k): nil[s, k] for s, k in keys}
        ti0 = {(0, s, k): til[s, k] for s, k in keys}
        contact_solve_velocity(scene, Vl, cp0, ni0, ti0, friction, legs=(0,), fence=fence)
        return Vl[1], {sk: ni0[(0, *sk)] for sk in keys}, {sk: ti0[(0, *sk)] for sk in keys}

    leg_view = lambda d, leg: {sk: d[(leg, *sk)] for sk in keys}  # noqa: E731
    Vs, nis, tis = jax.vmap(one)(_stack_legs([V[1], V[2]]),
                                 _stack_legs([leg_view(cp, 0), leg_view(cp, 1)]),
                                 _stack_legs([leg_view(ni, 0), leg_view(ni, 1)]),
                                 _stack_legs([leg_view(ti, 0), leg_view(ti, 1)]))
    for leg in (0, 1):
        V[leg + 1] = jax.tree.map(lambda x: x[leg], Vs)
        for sk in keys:
            ni[(leg, *sk)] = nis[sk][leg]
            ti[(leg, *sk)] = tis[sk][leg]


def contact_solve_position_both(scene, c, a, manifolds: Manifold, baumgarte):
    """`contact_solve_position` over both legs as one program vmapped over the legs (the same
    arithmetic, for the reasons `contact_solve_velocity_both` gives; the min separation is the
    min over both)."""

    def one(c_l, a_l, m):  # leg 0's code: reads leg slot 0 of m and moves body 1 only
        c2, a2, sep = contact_solve_position(scene, c_l, a_l, m, baumgarte, legs=(0,))
        return c2[1], a2[1], sep

    legs_first = jnp.array([[0, 1], [1, 0]])  # each leg's manifolds moved to leg slot 0
    cl, al, seps = jax.vmap(one)(_per_leg(c), _per_leg(a), jax.vmap(
        lambda lo: jax.tree.map(lambda x: x[lo], manifolds))(legs_first))
    return c.at[1:].set(cl), a.at[1:].set(al), jnp.min(seps)


def contact_scalars(cp: ContactPoints):
    return {(l, s, k): (cp.active[l, s, k], cp.nx[l, s, k], cp.ny[l, s, k], cp.rx[l, s, k],
                        cp.ry[l, s, k], cp.normal_mass[l, s, k], cp.tangent_mass[l, s, k])
            for l in (0, 1) for s in (0, 1) for k in (0, 1)}


IDX = [(l, s, k) for l in (0, 1) for s in (0, 1) for k in (0, 1)]


def to_dict(x):
    return {i: x[i] for i in IDX}


def from_dict(d):
    return jnp.stack([d[i] for i in IDX]).reshape(2, 2, 2)


def contact_solve_position(scene, c, a, manifolds: Manifold, baumgarte, legs=(1, 0)):
    """One pass of b2ContactSolver::SolvePositionConstraints; returns the min separation."""
    inv_m, inv_i = _mass(scene)
    min_sep = jnp.float32(0.0)
    for leg in legs:
        b = leg + 1
        for slot in (0, 1):
            for k in (0, 1):
                act = manifolds.active[leg, slot, k]
                nx, ny = manifolds.normal[leg, slot, 0], manifolds.normal[leg, slot, 1]
                qx, qy = manifolds.plane[leg, slot, 0], manifolds.plane[leg, slot, 1]
                lx, ly = manifolds.local[leg, slot, k, 0], manifolds.local[leg, slot, k, 1]
                cs, sn = rot(a[b])
                px = c[b, 0] + cs * lx - sn * ly
                py = c[b, 1] + sn * lx + cs * ly
                sep = nx * (px - qx) + ny * (py - qy) - TOTAL_RADIUS
                rx, ry = px - c[b, 0], py - c[b, 1]
                min_sep = jnp.where(act, jnp.minimum(min_sep, sep), min_sep)
                C = jnp.clip(baumgarte * (sep + LINEAR_SLOP), -MAX_LINEAR_CORRECTION, 0.0)
                rn = rx * ny - ry * nx
                K = inv_m[b] + inv_i[b] * rn * rn
                imp = jnp.where(act, -C / K, 0.0)
                Px, Py = imp * nx, imp * ny
                c = c.at[b].add(jnp.stack([inv_m[b] * Px, inv_m[b] * Py]))
                a = a.at[b].add(inv_i[b] * (rx * Py - ry * Px))
    return c, a, min_sep


class JointSetup(NamedTuple):
    rA: jax.Array  # (2 joints, 2)
    rB: jax.Array
    K: jax.Array  # (2, 3, 3) effective mass, columns ex, ey, ez
    motor_mass: jax.Array  # (2,)


def _joint_r(scene, a, j):
    b = j + 1
    csA, snA = rot(a[0])
    lx, ly = -scene.hull_center[0], -scene.hull_center[1]  # localAnchorA (0,0) - localCenterA
    rA = (csA * lx - snA * ly, snA * lx + csA * ly)
    csB, snB = rot(a[b])
    bx, by = scene.anchor_b[j]
    rB = (csB * bx - snB * by, snB * bx + csB * by)
    return rA, rB


def joint_setup(scene, bodies: Bodies, joint_impulse, motor_impulse, limit_state, v, w):
    """b2RevoluteJoint::InitVelocityConstraints for both joints, with warm starting."""
    inv_m, inv_i = _mass(scene)
    rAs, rBs, Ks, mms, states = [], [], [], [], []
    for j in (1, 0):
        b = j + 1
        mA, mB, iA, iB = inv_m[0], inv_m[b], inv_i[0], inv_i[b]
        (rAx, rAy), (rBx, rBy) = _joint_r(scene, bodies.a, j)
        exx = mA + mB + rAy * rAy * iA + rBy * rBy * iB
        eyx = -rAy * rAx * iA - rBy * rBx * iB
        ezx = -rAy * iA - rBy * iB
        eyy = mA + mB + rAx * rAx * iA + rBx * rBx * iB
        ezy = rAx * iA + rBx * iB
        ezz = iA + iB
        K = jnp.stack([jnp.stack([exx, eyx, ezx]), jnp.stack([eyx, eyy, ezy]),
                       jnp.stack([ezx, ezy, jnp.float32(ezz)])])
        angle = bodies.a[b] - bodies.a[0] - scene.reference_angle[j]
        old = limit_state[j]
        new_state = jnp.where(angle <= scene.lower[j], 1, jnp.where(angle >= scene.upper[j], 2, 0))
        z = joint_impulse[j, 2]
        z = jnp.where((new_state == 0) | (new_state != old), 0.0, z)
        joint_impulse = joint_impulse.at[j, 2].set(z)
        Px, Py = joint_impulse[j, 0], joint_impulse[j, 1]
        m_imp = motor_impulse[j]
        v = v.at[0].add(-mA * jnp.stack([Px, Py]))
        w = w.at[0].add(-iA * (rAx * Py - rAy * Px + m_imp + z))
        v = v.at[b].add(mB * jnp.stack([Px, Py]))
        w = w.at[b].add(iB * (rBx * Py - rBy * Px + m_imp + z))
        rAs.append((j, jnp.stack([rAx, rAy])))
        rBs.append((j, jnp.stack([rBx, rBy])))
        Ks.append((j, K))
        mms.append((j, jnp.float32(1.0 / (iA + iB))))
        states.append((j, new_state))
    order = lambda xs: jnp.stack([x for _, x in sorted(xs, key=lambda t: t[0])])
    setup = JointSetup(order(rAs), order(rBs), order(Ks), order(mms))
    return setup, joint_impulse, order(states).astype(jnp.int32), v, w


def _cross3(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _solve33(K, b):
    """b2Mat33::Solve33 by Cramer's rule; K is ((ex), (ey), (ez)) of scalars."""
    ex, ey, ez = K
    cyz = _cross3(ey, ez)
    det = _dot3(ex, cyz)
    det = jnp.where(det != 0.0, 1.0 / det, 0.0)
    return (det * _dot3(b, cyz), det * _dot3(ex, _cross3(b, ez)), det * _dot3(ex, _cross3(ey, b)))


def _solve22(a11, a12, a21, a22, bx, by):
    det = a11 * a22 - a12 * a21
    det = jnp.where(det != 0.0, 1.0 / det, 0.0)
    return det * (a22 * bx - a12 * by), det * (a11 * by - a21 * bx)


def joint_scalars(js: JointSetup):
    return [(js.rA[j, 0], js.rA[j, 1], js.rB[j, 0], js.rB[j, 1],
             tuple(tuple(js.K[j, r, q] for q in range(3)) for r in range(3)), js.motor_mass[j])
            for j in (0, 1)]


def joint_solve_velocity(scene, V, jsc, ji, mi, limit_state, dt, fence=_no_fence):
    """One pass of b2RevoluteJoint::SolveVelocityConstraints over both joints, on scalars:
    V per-body (vx, vy, w), `ji` per joint [x, y, z] impulses and `mi` motor impulses (lists,
    updated in place); `fence` after each joint."""
    inv_m, inv_i = _mass(scene)
    for j in (1, 0):
        b = j + 1
        mA, mB, iA, iB = inv_m[0], inv_m[b], inv_i[0], inv_i[b]
        rAx, rAy, rBx, rBy, K, motor_mass = jsc[j]
        # Motor.
        vxA, vyA, wA = V[0]
        vxB, vyB, wB = V[b]
        cdot = wB - wA - scene.motor_speed[j]
        old = mi[j]
        max_imp = dt * scene.max_motor_torque
        new = jnp.clip(old - motor_mass * cdot, -max_imp, max_imp)
        imp = new - old
        mi[j] = new
        wA = wA - iA * imp
        wB = wB + iB * imp
        # Limit (3x3 with the reduced 2x2 fallback) or the point constraint alone.
        c1x = vxB - wB * rBy - vxA + wA * rAy
        c1y = vyB + wB * rBx - vyA - wA * rAx
        c2 = wB - wA
        ix, iy, iz = _solve33(K, (c1x, c1y, c2))
        ix, iy, iz = -ix, -iy, -iz
        ax, ay, az = ji[j]
        state = limit_state[j]
        new_z = az + iz
        clamp = ((state == 1) & (new_z < 0.0)) | ((state == 2) & (new_z > 0.0))
        rx_, ry_ = _solve22(K[0][0], K[1][0], K[0][1], K[1][1],
                            -c1x + az * K[2][0], -c1y + az * K[2][1])
        px_, py_ = _solve22(K[0][0], K[1][0], K[0][1], K[1][1], -c1x, -c1y)
        active = state != 0
        Px = jnp.where(active, jnp.where(clamp, rx_, ix), px_)
        Py = jnp.where(active, jnp.where(clamp, ry_, iy), py_)
        Pz = jnp.where(active, jnp.where(clamp, -az, iz), 0.0)
        ji[j] = (ax + Px, ay + Py, az + Pz)
        V[0] = (vxA - mA * Px, vyA - mA * Py, wA - iA * (rAx * Py - rAy * Px + Pz))
        V[b] = (vxB + mB * Px, vyB + mB * Py, wB + iB * (rBx * Py - rBy * Px + Pz))
        V[0], V[b], ji[j], mi[j] = fence((V[0], V[b], ji[j], mi[j]))


def joint_solve_position(scene, c, a, limit_state, motor_mass):
    """One pass of b2RevoluteJoint::SolvePositionConstraints; returns whether both are solved."""
    inv_m, inv_i = _mass(scene)
    ok = jnp.bool_(True)
    for j in (1, 0):
        b = j + 1
        mA, mB, iA, iB = inv_m[0], inv_m[b], inv_i[0], inv_i[b]
        state = limit_state[j]
        angle = a[b] - a[0] - scene.reference_angle[j]
        c_lo = angle - scene.lower[j]
        c_hi = angle - scene.upper[j]
        ang_err = jnp.where(state == 1, -c_lo, jnp.where(state == 2, c_hi, 0.0))
        C = jnp.where(state == 1, jnp.clip(c_lo + ANGULAR_SLOP, -MAX_ANGULAR_CORRECTION, 0.0),
                      jnp.where(state == 2, jnp.clip(c_hi - ANGULAR_SLOP, 0.0,
                                                     MAX_ANGULAR_CORRECTION), 0.0))
        limit_imp = -motor_mass[j] * C
        a = a.at[0].add(-iA * limit_imp).at[b].add(iB * limit_imp)
        (rAx, rAy), (rBx, rBy) = _joint_r(scene, a, j)
        Cx = c[b, 0] + rBx - c[0, 0] - rAx
        Cy = c[b, 1] + rBy - c[0, 1] - rAy
        pos_err = jnp.sqrt(Cx * Cx + Cy * Cy)
        k11 = mA + mB + iA * rAy * rAy + iB * rBy * rBy
        k12 = -iA * rAx * rAy - iB * rBx * rBy
        k22 = mA + mB + iA * rAx * rAx + iB * rBx * rBx
        ix, iy = _solve22(k11, k12, k12, k22, Cx, Cy)
        ix, iy = -ix, -iy
        c = c.at[0].add(-mA * jnp.stack([ix, iy])).at[b].add(mB * jnp.stack([ix, iy]))
        a = a.at[0].add(-iA * (rAx * iy - rAy * ix)).at[b].add(iB * (rBx * iy - rBy * ix))
        ok = ok & (pos_err <= LINEAR_SLOP) & (ang_err <= ANGULAR_SLOP)
    return c, a, ok


def integrate_positions(c, a, v, w, h):
    """Box2D's clamped position integration."""
    tr2 = h * h * jnp.sum(v * v, axis=1)
    scale_v = jnp.where(tr2 > MAX_TRANSLATION**2,
                        MAX_TRANSLATION / jnp.sqrt(jnp.maximum(tr2, 1e-30)), 1.0)
    v = v * scale_v[:, None]
    rot2 = (h * w) ** 2
    scale_w = jnp.where(rot2 > MAX_ROTATION**2,
                        MAX_ROTATION / jnp.maximum(jnp.abs(h * w), 1e-30), 1.0)
    w = w * scale_w
    return c + h * v, a + h * w, v, w


# --------------------------------------------------------------------------------------------
# One world step
# --------------------------------------------------------------------------------------------
def one_leg_manifolds(scene, c, a, terrain: Terrain):
    """A leg's (pose c, a) candidate segments and its manifolds against them: (2, ...)."""
    slots = segment_slots(terrain, c[0])
    return slots, jax.vmap(lambda k: leg_manifold(scene, c, a, terrain, k))(slots)


def leg_manifolds(scene, bodies: Bodies, terrain: Terrain):
    """Manifolds of both legs against their two candidate segments: fields shaped (2, 2, ...)."""
    return jax.vmap(lambda c, a: one_leg_manifolds(scene, c, a, terrain))(bodies.c[1:],
                                                                          bodies.a[1:])


def _match_impulses(old_seg, old_id, old_imp, new_seg, new_id, new_active):
    """Carry stored impulses to the new manifold points with the same (segment, feature)."""
    same = ((new_seg[:, :, None, None, None] == old_seg[:, None, None, :, None])
            & (new_id[:, :, :, None, None] == old_id[:, None, None, :, :])
            & (new_seg[:, :, None, None, None] >= 0))
    carried = jnp.sum(jnp.where(same, old_imp[:, None, None, :, :], 0.0), axis=(3, 4))
    return jnp.where(new_active, carried, 0.0)


def world_step(scene: Scene, ph: Physics, terrain: Terrain, force, torque, params, flags,
               contacts: bool = True):
    """``world.Step(1/FPS, vel_iters, pos_iters)`` followed by TOI-lite.

    `contacts=False` (static) leaves out every contact computation; it is exact when no body can
    reach the terrain within the step, as in the reset step high above it.

    `force`/`torque` act on the hull for this step only (ApplyForceToCenter / ApplyTorque);
    `flags` are the legs' ground_contact values before the step. Returns the new physics state and
    the contact-listener events of this step.
    """
    h = jnp.float32(1.0 / params.fps)
    segments = terrain.x.shape[0] - 1
    b0 = ph.bodies
    inv_m, inv_i = _mass(scene)
    asleep = ~ph.awake

    # 1. Collide on the current poses.
    slots, manifolds = leg_manifolds(scene, b0, terrain)
    slot_touch = jnp.any(manifolds.active, axis=-1)  # (2 legs, 2 slots)
    leg_touch = jax.vmap(scatter_touching, in_axes=(0, 0, None))(slots, slot_touch, segments)
    new_flags = []
    for leg in (0, 1):
        f, _ = flag_events(ph.leg_touching[leg], leg_touch[leg], flags[leg])
        new_flags.append(f)
    flags = jnp.stack(new_flags)
    hull_slots, hull_d = hull_distance(scene, b0.c[0], b0.a[0], terrain)
    hull_touch = scatter_touching(hull_slots, hull_d <= TOTAL_RADIUS, segments)
    hull_begin = jnp.any(hull_touch & ~ph.hull_touching)
    # Warm-start impulses carried by feature.
    contact_id = jnp.where(manifolds.active, manifolds.feature, -1)
    contact_seg = jnp.where(slot_touch, slots, -1)
    normal_imp = _match_impulses(ph.contact_seg, ph.contact_id, ph.normal_impulse,
                                 contact_seg, contact_id, manifolds.active)
    tangent_imp = _match_impulses(ph.contact_seg, ph.contact_id, ph.tangent_impulse,
                                  contact_seg, contact_id, manifolds.active)

    # 2. Island solve.
    grav = jnp.stack([jnp.float32(0.0), jnp.asarray(params.gravity, F32)])
    inv_m_arr = jnp.asarray(inv_m, F32)
    inv_i_arr = jnp.asarray(inv_i, F32)
    ext_f = jnp.zeros((3, 2), F32).at[0].set(force)
    ext_t = jnp.zeros((3,), F32).at[0].set(torque)
    v = b0.v + h * (grav[None, :] + inv_m_arr[:, None] * ext_f)
    w = b0.w + h * inv_i_arr * ext_t
    cp = contact_velocity_setup(scene, b0, manifolds)
    if contacts:
        v, w = contact_warm_start(scene, v, w, cp, normal_imp, tangent_imp)
    js, joint_impulse, limit_state, v, w = joint_setup(
        scene, b0, ph.joint_impulse, ph.motor_impulse, ph.limit_state, v, w)
    motor_impulse = ph.motor_impulse

    jsc = joint_scalars(js)
    cps = contact_scalars(cp)

    def vel_iter(i, carry):
        V, ji, mi, ni, ti = carry
        V, ji, mi, ni, ti = list(V), list(ji), list(mi), dict(ni), dict(ti)
        fence = loop_fence(i, params)
        joint_solve_velocity(scene, V, jsc, ji, mi, limit_state, h, fence)
        if contacts:
            contact_solve_velocity_both(scene, V, cps, ni, ti, scene.leg_friction, fence=fence)
        return tuple(V), tuple(ji), tuple(mi), ni, ti

    carry = (tuple(to_list(v, w)),
             tuple(tuple(joint_impulse[j, q] for q in range(3)) for j in (0, 1)),
             (motor_impulse[0], motor_impulse[1]), to_dict(normal_imp), to_dict(tangent_imp))
    unroll = params.velocity_unroll or (1 if jax.default_backend() == "cpu" else 4)
    V, ji, mi, ni, ti = jax.lax.fori_loop(0, params.velocity_iterations, vel_iter, carry,
                                          unroll=unroll)
    v, w = from_list(V)
    joint_impulse = jnp.stack([jnp.stack(ji[j]) for j in (0, 1)])
    motor_impulse = jnp.stack(mi)
    normal_imp, tangent_imp = from_dict(ni), from_dict(ti)
    c, a, v, w = integrate_positions(b0.c, b0.a, v, w, h)

    def pos_cond(carry):
        i, _, _, solved = carry
        return (i < params.position_iterations) & ~solved

    def pos_body(carry):
        i, c, a, _ = carry
        if contacts:
            c, a, min_sep = contact_solve_position_both(scene, c, a, manifolds, BAUMGARTE)
        else:
            min_sep = jnp.float32(0.0)
        c, a, joints_ok = joint_solve_position(scene, c, a, limit_state, js.motor_mass)
        return i + 1, c, a, (min_sep >= -3.0 * LINEAR_SLOP) & joints_ok

    _, c, a, position_solved = jax.lax.while_loop(
        pos_cond, pos_body, (jnp.int32(0), c, a, jnp.bool_(False)))

    # Sleep (b2Island::Solve).
    quiet = ((jnp.sum(v * v, axis=1) <= LINEAR_SLEEP_TOLERANCE**2)
             & (w * w <= ANGULAR_SLEEP_TOLERANCE**2))
    sleep_time = jnp.where(quiet, ph.sleep_time + h, 0.0)
    awake = ~((jnp.min(sleep_time) >= TIME_TO_SLEEP) & position_solved)

    bodies = Bodies(c=c, a=a, v=v, w=w)
    leg_touching = leg_touch
    hull_touching = hull_touch

    # 3. TOI-lite.
    if params.toi and contacts:
        bodies, leg_touching, flags, hull_touching, hull_toi = solve_toi(
            scene, b0, bodies, terrain, leg_touching, flags, hull_touching, params, h, awake,
            hull_d)
        hull_begin = hull_begin | hull_toi

    new = Physics(
        bodies=bodies,
        joint_impulse=joint_impulse,
        motor_impulse=motor_impulse,
        limit_state=limit_state,
        contact_seg=contact_seg,
        contact_id=contact_id,
        normal_impulse=normal_imp,
        tangent_impulse=tangent_imp,
        leg_touching=leg_touching,
        hull_touching=hull_touching,
        sleep_time=sleep_time,
        awake=awake,
    )
    # A sleeping island does not move (Box2D skips it entirely).
    new = jax.tree.map(lambda old, nw: jnp.where(asleep, old, nw), ph, new)
    events = StepEvents(leg_contact=flags, hull_begin=hull_begin & ~asleep)
    return new, events


# --------------------------------------------------------------------------------------------
# TOI-lite
# --------------------------------------------------------------------------------------------
def _leg_vertex_distance(scene, c, a, terrain: Terrain, seg_of_vertex):
    """Core (skin-free) distance of each leg vertex to the line of its segment: (4,)."""
    cs, sn = rot(a)
    hw, hh = scene.leg_half
    lv = jnp.asarray([(hw * vx, hh * vy) for vx, vy in _BOX_VERTS], F32)
    px = c[0] + cs * lv[:, 0] - sn * lv[:, 1]
    py = c[1] + sn * lv[:, 0] + cs * lv[:, 1]
    x1, y1, _, _, nx, ny, _ = jax.vmap(lambda k: segment_frame(terrain, k))(seg_of_vertex)
    return nx * (px - x1) + ny * (py - y1), px


def _time_of_impact(d0, d1):
    """Fraction of the step at which a linearly moving distance reaches the TOI target; 1 if it
    does not. Box2D gives up (no event) when the cores already overlap at the start."""
    start_min = jnp.min(d0)
    hit = d1 < TOI_TARGET
    alpha_v = jnp.where(hit, (d0 - TOI_TARGET) / jnp.maximum(d0 - d1, 1e-12), 1.0)
    alpha = jnp.clip(jnp.min(alpha_v), 0.0, 1.0)
    alpha = jnp.where(start_min < TOI_TARGET + TOI_TOLERANCE, 0.0, alpha)
    event = (start_min > 0.0) & (jnp.any(hit) | (start_min < TOI_TARGET + TOI_TOLERANCE))
    return jnp.where(event, alpha, 1.0), event


def solve_toi(scene, b0: Bodies, b1: Bodies, terrain, leg_touching, flags, hull_touching, params,
              h, awake, d0h):
    """`d0h`: the hull's distances to its segments at the start of the step (the collide's)."""
    segments = terrain.x.shape[0] - 1

    # Hull: detection only (its contact ends the episode).
    slots_h, d1h = hull_distance(scene, b1.c[0], b1.a[0], terrain)
    hull_event = (jnp.min(d0h) > 0.0) & (jnp.min(d1h) < TOI_TARGET + TOI_TOLERANCE) & awake
    hull_touching = hull_touching | (scatter_touching(slots_h, d1h < TOI_TARGET + TOI_TOLERANCE,
                                                      segments) & hull_event)
    hull_begin = hull_event

    # Each leg's TOI reads and writes its own body only (its contact solves never touch the
    # hull or the other leg), so the two are independent: one program for a leg, vmapped over
    # both (half the code of writing them out; the same arithmetic element by element, up to
    # XLA's last-bit rounding of the new program).
    # `_toi_leg` is written for leg 0 on bodies reordered so that the leg's body is at index 1;
    # both legs have the same mass, inertia and shape, so for leg 1 this is its own solve.
    c_end, a_end, v_end, w_end, event, f, touch = jax.vmap(
        lambda p0, p1, lt, fl: _toi_leg(scene, p0, p1, terrain, lt, fl, params, h, awake)
    )(_per_leg(b0), _per_leg(b1), leg_touching, flags)
    c, a, v, w = b1.c, b1.a, b1.v, b1.w
    for leg in (0, 1):
        b = leg + 1
        c = jnp.where(event[leg], c.at[b].set(c_end[leg]), c)
        a = jnp.where(event[leg], a.at[b].set(a_end[leg]), a)
        v = jnp.where(event[leg], v.at[b].set(v_end[leg]), v)
        w = jnp.where(event[leg], w.at[b].set(w_end[leg]), w)
    new_flags = jnp.where(event, f, flags)
    new_touch = jnp.where(event[:, None], touch, leg_touching)
    return Bodies(c=c, a=a, v=v, w=w), new_touch, new_flags, hull_touching, hull_begin


def _toi_leg(scene, b0: Bodies, b1: Bodies, terrain, leg_touching, flag, params, h, awake):
    """One leg's TOI sub-step, for the leg whose body is at index 1 of `b0`/`b1` (the start and
    end of the step): (its body's c, a, v, w after the sub-step, whether it had a TOI event,
    its ground_contact flag and touched segments after it)."""
    segments = terrain.x.shape[0] - 1
    n = segments
    dx = (terrain.x[-1] - terrain.x[0]) / n
    leg, b = 0, 1
    c, a, v, w = b1.c, b1.a, b1.v, b1.w
    # Distances of the four vertices at the start and end of the step, each against the
    # segment under it at the end of the step.
    _, px1 = _leg_vertex_distance(scene, b1.c[b], b1.a[b], terrain, jnp.zeros(4, jnp.int32))
    seg = jnp.clip(jnp.floor((px1 - terrain.x[0]) / dx).astype(jnp.int32), 0, n - 1)
    d0, _ = _leg_vertex_distance(scene, b0.c[b], b0.a[b], terrain, seg)
    d1, _ = _leg_vertex_distance(scene, b1.c[b], b1.a[b], terrain, seg)
    alpha, event = _time_of_impact(d0, d1)
    event = event & awake
    # Advance the sweep to alpha.
    ct = b0.c[b] + alpha * (b1.c[b] - b0.c[b])
    at = b0.a[b] + alpha * (b1.a[b] - b0.a[b])
    one = Bodies(c=c.at[b].set(ct), a=a.at[b].set(at), v=v, w=w)
    # This leg's manifolds only; the other leg's slots stay empty (inactive).
    slots, mine = one_leg_manifolds(scene, ct, at, terrain)
    manifolds = jax.tree.map(lambda x: jnp.zeros((2,) + x.shape, x.dtype).at[leg].set(x), mine)
    slot_touch = jnp.any(mine.active, axis=-1)
    touch = scatter_touching(slots, slot_touch, segments)
    f, _ = flag_events(leg_touching, touch, flag)
    # Is the TOI contact solid? (Box2D restores the sweep when it is not.)
    event = event & jnp.any(slot_touch)

    def toi_pos(i, carry):
        cc, aa, done = carry
        c2, a2, min_sep = contact_solve_position(scene, cc, aa, manifolds, TOI_BAUMGARTE,
                                                 legs=(leg,))
        cc = jnp.where(done, cc, c2)
        aa = jnp.where(done, aa, a2)
        return cc, aa, done | (min_sep >= -1.5 * LINEAR_SLOP)

    cs_, as_, _ = jax.lax.fori_loop(0, TOI_POSITION_ITERATIONS, toi_pos,
                                    (one.c, one.a, jnp.bool_(False)))
    solved = Bodies(c=cs_, a=as_, v=v, w=w)
    cp = contact_velocity_setup(scene, solved, manifolds, legs=(leg,))

    cps = contact_scalars(cp)
    zero = {i: jnp.float32(0.0) for i in IDX}

    def toi_vel(i, carry):
        V, ni, ti = list(carry[0]), dict(carry[1]), dict(carry[2])
        contact_solve_velocity(scene, V, cps, ni, ti, scene.leg_friction, legs=(leg,),
                               fence=loop_fence(i, params))
        return tuple(V), ni, ti

    V, _, _ = jax.lax.fori_loop(0, params.toi_velocity_iterations, toi_vel,
                                (tuple(to_list(v, w)), zero, zero))
    v2, w2 = from_list(V)
    c_end, a_end, v_end, w_end = integrate_positions(cs_[b:b + 1], as_[b:b + 1], v2[b:b + 1],
                                                     w2[b:b + 1], (1.0 - alpha) * h)
    return c_end[0], a_end[0], v_end[0], w_end[0], event, f, touch
