"""RGB frames of lander states, drawn like gymnasium's picture, in pure JAX (jit/vmap-able).

Black sky above the terrain polyline, white ground below it, the helipad's two yellow flags, the
hull and legs in gymnasium's purple with darker outlines, and engine flames for the action taken.
`episode_gif` writes a list of frames to a GIF atomically.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from envs.lander import physics as ph
from envs.lander.scene import scene_of, terrain_x

# numpy constants: importing this module starts no JAX backend (jax.distributed needs that)
FILL = np.array([128, 102, 230], np.uint8)
OUTLINE = np.array([77, 77, 128], np.uint8)
FLAG = np.array([204, 204, 0], np.uint8)
FLAME = np.array([255, 140, 40], np.uint8)


def _inside_convex(px, py, poly):
    """Pixels inside a CCW convex polygon (n, 2), and within `edge` of its boundary."""
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = jnp.roll(x1, -1), jnp.roll(y1, -1)
    ex, ey = x2 - x1, y2 - y1
    length = jnp.sqrt(ex * ex + ey * ey)
    # signed distance of each pixel to each edge line (positive inside for CCW)
    d = (ex[None, None, :] * (py[..., None] - y1) - ey[None, None, :] * (px[..., None] - x1)) / length
    return jnp.min(d, axis=-1)


def _leg_polys(scene, bodies):
    hw, hh = scene.leg_half
    box = jnp.array([(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)], jnp.float32)
    polys = []
    for b in (1, 2):
        cs, sn = jnp.cos(bodies.a[b]), jnp.sin(bodies.a[b])
        polys.append(jnp.stack([bodies.c[b, 0] + cs * box[:, 0] - sn * box[:, 1],
                                bodies.c[b, 1] + sn * box[:, 0] + cs * box[:, 1]], axis=1))
    return polys


def render(state, params, action=None, width: int | None = None):
    """An (H, W, 3) uint8 frame of `state`; `width` scales the 600-pixel-wide picture. The
    landing target is drawn as the helipad's two flags (LunarLander) or one flag (Mars)."""
    scene = scene_of(params)
    w_px = params.viewport_w if width is None else width
    h_px = int(round(w_px * params.viewport_h / params.viewport_w))
    ppm = w_px / params.width  # pixels per metre
    xs = (jnp.arange(w_px, dtype=jnp.float32) + 0.5) / ppm
    ys = params.height - (jnp.arange(h_px, dtype=jnp.float32) + 0.5) / ppm
    px, py = jnp.meshgrid(xs, ys)
    ground = py < jnp.interp(px, terrain_x(params), state.terrain_y)
    img = jnp.where(ground[..., None], jnp.uint8(255), jnp.uint8(0))
    img = jnp.broadcast_to(img, (h_px, w_px, 3))
    edge = 1.0 / ppm

    def paint(img, mask, color):
        return jnp.where(mask[..., None], color, img)

    # Flags: a white pole 50 px tall and a yellow pennant.
    fx0, fy0 = state.flag[0], state.flag[1]
    if getattr(params, "flag_speed", 0.0) > 0:  # a moving flag's track: a yellow rail on the pad
        lo, hi = state.flag_track[0], state.flag_track[1]
        rail = (px >= lo) & (px <= hi) & (py >= fy0) & (py <= fy0 + 3 * edge)
        img = paint(img, rail, FLAG)
    half_pad = params.width / (params.chunks - 1)  # gymnasium's pad spans chunk_x[4..6]
    poles = [(fx0 - half_pad, fy0), (fx0 + half_pad, fy0)] if params.two_flags else [(fx0, fy0)]
    for fx, fy in poles:
        top = fy + 50 / params.scale
        pole = (jnp.abs(px - fx) < 0.6 * edge) & (py >= fy) & (py <= top)
        img = paint(img, pole, jnp.uint8(255))
        tri = jnp.array([(fx, top), (fx, top - 10 / params.scale),  # counter-clockwise
                         (fx + 25 / params.scale, top - 5 / params.scale)])
        img = paint(img, _inside_convex(px, py, jnp.asarray(tri, jnp.float32)) >= 0, FLAG)

    bodies = state.physics.bodies
    hull = ph.hull_world(scene, bodies.c[0], bodies.a[0])
    for poly in [hull, *_leg_polys(scene, bodies)]:
        d = _inside_convex(px, py, poly)
        img = paint(img, d >= edge, FILL)
        img = paint(img, (d >= 0) & (d < edge), OUTLINE)

    if action is not None:
        img = _flames(img, px, py, scene, bodies, action, params, paint)
    return img


def _flames(img, px, py, scene, bodies, action, params, paint):
    a = bodies.a[0]
    ox, oy = ph.hull_origin(scene, bodies.c[0], a)
    tip = (jnp.sin(a), jnp.cos(a))
    side = (-tip[1], tip[0])
    action = jnp.asarray(action)
    if action.ndim:  # continuous
        main = action[0] > 0.0
        side_dir = jnp.where(jnp.abs(action[1]) > 0.5, jnp.sign(action[1]), 0.0)
    else:
        main = action == 2
        side_dir = jnp.where(action == 1, -1.0, jnp.where(action == 3, 1.0, 0.0))
    r = 6 / params.scale
    # Main flame below the hull, side puffs beside it.
    mx = ox - tip[0] * (params.main_engine_y / params.scale + 0.45)
    my = oy - tip[1] * (params.main_engine_y / params.scale + 0.45)
    img = paint(img, main & ((px - mx) ** 2 + (py - my) ** 2 < r * r), FLAME)
    away = params.side_engine_away / params.scale + 0.35
    sx = ox - side[0] * side_dir * away
    sy = oy + tip[1] * params.side_engine_height / params.scale - side[1] * side_dir * away
    return paint(img, (side_dir != 0) & ((px - sx) ** 2 + (py - sy) ** 2 < (0.6 * r) ** 2), FLAME)


def episode_gif(frames, path: str, fps: int = 50) -> str:
    """Write frames ((T, H, W, 3) uint8) to a GIF, atomically (see `envs.render.save_gif`)."""
    from envs.render import save_gif

    return save_gif(frames, path, fps)


render_batch = jax.vmap(render, in_axes=(0, None))
