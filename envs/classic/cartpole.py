"""CartPole-v1, exactly gymnasium's dynamics (Barto, Sutton & Anderson 1983; euler integrator)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Discrete, Env, EnvParams, EnvState


@struct.dataclass
class CartPoleParams(EnvParams):
    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5  # half the pole's length
    force_mag: float = 10.0
    tau: float = 0.02  # seconds between state updates
    theta_threshold_radians: float = 12 * 2 * 3.141592653589793 / 360
    x_threshold: float = 2.4
    reset_bound: float = 0.05
    max_steps_in_episode: int = 500


@struct.dataclass
class CartPoleState(EnvState):
    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array


class CartPole(Env):
    """Push the cart left (0) or right (1) to keep the pole upright; +1 per step."""

    id = "CartPole-v1"

    @property
    def default_params(self) -> CartPoleParams:
        return CartPoleParams()

    def reset_env(self, key, params):
        x, x_dot, theta, theta_dot = jax.random.uniform(
            key, (4,), minval=-params.reset_bound, maxval=params.reset_bound
        )
        state = CartPoleState(time=jnp.int32(0), x=x, x_dot=x_dot, theta=theta, theta_dot=theta_dot)
        return self.get_obs(state), state

    def step_uses_key(self, params):
        return False

    def step_env(self, key, state, action, params):
        total_mass = params.masscart + params.masspole
        polemass_length = params.masspole * params.length
        force = jnp.where(action == 1, params.force_mag, -params.force_mag)
        costheta, sintheta = jnp.cos(state.theta), jnp.sin(state.theta)
        temp = (force + polemass_length * state.theta_dot**2 * sintheta) / total_mass
        thetaacc = (params.gravity * sintheta - costheta * temp) / (
            params.length * (4.0 / 3.0 - params.masspole * costheta**2 / total_mass)
        )
        xacc = temp - polemass_length * thetaacc * costheta / total_mass
        state = state.replace(
            time=state.time + 1,
            x=state.x + params.tau * state.x_dot,
            x_dot=state.x_dot + params.tau * xacc,
            theta=state.theta + params.tau * state.theta_dot,
            theta_dot=state.theta_dot + params.tau * thetaacc,
        )
        terminated = (
            (state.x < -params.x_threshold)
            | (state.x > params.x_threshold)
            | (state.theta < -params.theta_threshold_radians)
            | (state.theta > params.theta_threshold_radians)
        )
        # gymnasium pays 1.0 on every step, the terminating one included.
        return self.get_obs(state), state, jnp.float32(1.0), terminated, {}

    def get_obs(self, state):
        return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot]).astype(jnp.float32)

    def observation_space(self, params):
        inf = jnp.finfo(jnp.float32).max
        high = jnp.array(
            [params.x_threshold * 2, inf, params.theta_threshold_radians * 2, inf], jnp.float32
        )
        return Box(-high, high, (4,))

    def action_space(self, params):
        return Discrete(2)

    def success_rule(self, params):
        """The episode reaches the step limit (return 500 at the default limit)."""
        return lambda ret, length, term, last: length >= params.max_steps_in_episode

    def make_renderer(self, params):
        from envs.render import GymRenderer

        return GymRenderer(self.id, lambda s: np.array(
            [s.x, s.x_dot, s.theta, s.theta_dot], np.float64))
