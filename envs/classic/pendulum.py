"""Pendulum-v1, exactly gymnasium's dynamics: swing up and balance an inverted pendulum."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Env, EnvParams, EnvState


@struct.dataclass
class PendulumParams(EnvParams):
    max_speed: float = 8.0
    max_torque: float = 2.0
    dt: float = 0.05
    g: float = 10.0
    m: float = 1.0
    l: float = 1.0  # noqa: E741 (gymnasium's name)
    max_steps_in_episode: int = 200


@struct.dataclass
class PendulumState(EnvState):
    theta: jax.Array
    theta_dot: jax.Array


def angle_normalize(x):
    return ((x + jnp.pi) % (2 * jnp.pi)) - jnp.pi


class Pendulum(Env):
    """Torque in [-2, 2]; reward -(theta^2 + 0.1 theta_dot^2 + 0.001 u^2), never terminates."""

    id = "Pendulum-v1"

    @property
    def default_params(self) -> PendulumParams:
        return PendulumParams()

    def reset_env(self, key, params):
        high = jnp.array([jnp.pi, 1.0])
        theta, theta_dot = jax.random.uniform(key, (2,), minval=-high, maxval=high)
        state = PendulumState(time=jnp.int32(0), theta=theta, theta_dot=theta_dot)
        return self.get_obs(state), state

    def step_uses_key(self, params):
        return False

    def step_env(self, key, state, action, params):
        u = jnp.clip(jnp.reshape(action, (-1,))[0], -params.max_torque, params.max_torque)
        th, thdot = state.theta, state.theta_dot
        costs = angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * u**2
        newthdot = thdot + (
            3 * params.g / (2 * params.l) * jnp.sin(th) + 3.0 / (params.m * params.l**2) * u
        ) * params.dt
        newthdot = jnp.clip(newthdot, -params.max_speed, params.max_speed)
        # The angle is kept in [-pi, pi): the observation and cost only see it through sin, cos
        # and angle_normalize, and float32 loses precision on gymnasium's unbounded angle.
        newth = angle_normalize(th + newthdot * params.dt)
        state = state.replace(time=state.time + 1, theta=newth, theta_dot=newthdot)
        return self.get_obs(state), state, -costs, jnp.bool_(False), {}

    def get_obs(self, state):
        return jnp.stack(
            [jnp.cos(state.theta), jnp.sin(state.theta), state.theta_dot]
        ).astype(jnp.float32)

    def check_params(self, params):
        # The dynamics divide by the mass and the length; a torque bound below 0 is no range.
        self.check_ranges(params, positive=("m", "l"),
                          non_negative=("max_speed", "max_torque", "dt"))

    def observation_space(self, params):
        high = jnp.array([1.0, 1.0, params.max_speed], jnp.float32)
        return Box(-high, high, (3,))

    def action_space(self, params):
        return Box(-params.max_torque, params.max_torque, (1,), bounded=True)

    def success_rule(self, params):
        """Episode return >= -200."""
        return lambda ret, length, term, last: ret >= -200.0

    def make_renderer(self, params):
        from envs.render import GymRenderer

        def show_torque(unwrapped, action):
            # The torque the env applies (it clips, as gymnasium stores `last_u` clipped).
            torque = float(params.max_torque)
            unwrapped.last_u = float(np.clip(np.asarray(action).reshape(-1)[0], -torque, torque))

        return GymRenderer(self.id, lambda s: np.array([s.theta, s.theta_dot], np.float64),
                           show_torque)
