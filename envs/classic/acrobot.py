"""Acrobot-v1, exactly gymnasium's dynamics ("book" equations, RK4 over one 0.2 s step)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Discrete, Env, EnvParams, EnvState


@struct.dataclass
class AcrobotParams(EnvParams):
    dt: float = 0.2
    link_length_1: float = 1.0
    link_length_2: float = 1.0
    link_mass_1: float = 1.0
    link_mass_2: float = 1.0
    link_com_pos_1: float = 0.5
    link_com_pos_2: float = 0.5
    link_moi: float = 1.0
    max_vel_1: float = 4 * math.pi
    max_vel_2: float = 9 * math.pi
    # Static (not vmappable): with no noise, no random draw is made at all.
    torque_noise_max: float = struct.field(pytree_node=False, default=0.0)
    max_steps_in_episode: int = 500


@struct.dataclass
class AcrobotState(EnvState):
    theta1: jax.Array
    theta2: jax.Array
    dtheta1: jax.Array
    dtheta2: jax.Array


def wrap(x, m, big_m):
    """gymnasium's `wrap`: add or subtract the period until x lies in [m, M]."""
    diff = big_m - m
    x = jnp.where(x > big_m, x - diff * jnp.ceil((x - big_m) / diff), x)
    return jnp.where(x < m, x + diff * jnp.ceil((m - x) / diff), x)


def dsdt(s, torque, params):
    """Time derivative of (theta1, theta2, dtheta1, dtheta2) under `torque` (the book version)."""
    m1, m2 = params.link_mass_1, params.link_mass_2
    l1 = params.link_length_1
    lc1, lc2 = params.link_com_pos_1, params.link_com_pos_2
    i1 = i2 = params.link_moi
    g = 9.8
    theta1, theta2, dtheta1, dtheta2 = s
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * jnp.cos(theta2)) + i1 + i2
    d2 = m2 * (lc2**2 + l1 * lc2 * jnp.cos(theta2)) + i2
    phi2 = m2 * lc2 * g * jnp.cos(theta1 + theta2 - jnp.pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * jnp.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * jnp.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * jnp.cos(theta1 - jnp.pi / 2)
        + phi2
    )
    ddtheta2 = (
        torque + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * jnp.sin(theta2) - phi2
    ) / (m2 * lc2**2 + i2 - d2**2 / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return jnp.stack([dtheta1, dtheta2, ddtheta1, ddtheta2])


def rk4_step(s, torque, dt, params):
    """One classic Runge-Kutta step of length dt (gymnasium's `rk4` over [0, dt])."""
    k1 = dsdt(s, torque, params)
    k2 = dsdt(s + dt / 2 * k1, torque, params)
    k3 = dsdt(s + dt / 2 * k2, torque, params)
    k4 = dsdt(s + dt * k3, torque, params)
    return s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


class Acrobot(Env):
    """Swing the tip of a two-link chain above the bar: torque -1 (0), 0 (1), +1 (2); -1 per step."""

    id = "Acrobot-v1"

    @property
    def default_params(self) -> AcrobotParams:
        return AcrobotParams()

    def reset_env(self, key, params):
        s = jax.random.uniform(key, (4,), minval=-0.1, maxval=0.1)
        state = AcrobotState(
            time=jnp.int32(0), theta1=s[0], theta2=s[1], dtheta1=s[2], dtheta2=s[3]
        )
        return self.get_obs(state), state

    def step_uses_key(self, params):
        return params.torque_noise_max > 0

    def step_env(self, key, state, action, params):
        torque = (action - 1).astype(jnp.float32)  # AVAIL_TORQUE = [-1, 0, +1]
        if params.torque_noise_max > 0:
            torque = torque + jax.random.uniform(
                key, (), minval=-params.torque_noise_max, maxval=params.torque_noise_max
            )
        s = jnp.stack([state.theta1, state.theta2, state.dtheta1, state.dtheta2])
        ns = rk4_step(s, torque, params.dt, params)
        state = state.replace(
            time=state.time + 1,
            theta1=wrap(ns[0], -jnp.pi, jnp.pi),
            theta2=wrap(ns[1], -jnp.pi, jnp.pi),
            dtheta1=jnp.clip(ns[2], -params.max_vel_1, params.max_vel_1),
            dtheta2=jnp.clip(ns[3], -params.max_vel_2, params.max_vel_2),
        )
        terminated = -jnp.cos(state.theta1) - jnp.cos(state.theta2 + state.theta1) > 1.0
        reward = jnp.where(terminated, 0.0, -1.0)
        return self.get_obs(state), state, reward, terminated, {}

    def get_obs(self, state):
        return jnp.stack(
            [
                jnp.cos(state.theta1),
                jnp.sin(state.theta1),
                jnp.cos(state.theta2),
                jnp.sin(state.theta2),
                state.dtheta1,
                state.dtheta2,
            ]
        ).astype(jnp.float32)

    def observation_space(self, params):
        high = jnp.array([1.0, 1.0, 1.0, 1.0, params.max_vel_1, params.max_vel_2], jnp.float32)
        return Box(-high, high, (6,))

    def action_space(self, params):
        return Discrete(3)

    def success_rule(self, params):
        """The goal is reached (terminated) before the step limit."""
        return lambda ret, length, term, last: term

    def make_renderer(self, params):
        from envs.render import GymRenderer

        return GymRenderer(self.id, lambda s: np.array(
            [s.theta1, s.theta2, s.dtheta1, s.dtheta2], np.float64))
