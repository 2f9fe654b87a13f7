"""A lander's Box2D scene and terrain grid from its params (cached per distinct scene): what the
env steps and what the renderer draws, apart from both."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from envs.lander import physics as ph

_SCENE_FIELDS = ("scale", "lander_poly", "leg_away", "leg_down", "leg_w", "leg_h", "leg_angle",
                 "leg_limits", "leg_motor_speed", "leg_spring_torque", "hull_density",
                 "leg_density", "leg_friction", "ground_friction")


@functools.lru_cache(maxsize=32)
def _scene(key: tuple) -> ph.Scene:
    return ph.make_scene(type("G", (), dict(zip(_SCENE_FIELDS, key)))())


def scene_of(params) -> ph.Scene:
    """The Box2D scene (bodies, shapes, joints) of a lander's params (`LunarLanderParams`)."""
    return _scene(tuple(getattr(params, f) for f in _SCENE_FIELDS))


def terrain_x(params) -> jax.Array:
    return jnp.linspace(0.0, params.width, params.chunks, dtype=jnp.float32)
