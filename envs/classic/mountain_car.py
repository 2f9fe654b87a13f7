"""MountainCar-v0 and MountainCarContinuous-v0, exactly gymnasium's dynamics (Moore 1990)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Discrete, Env, EnvParams, EnvState


@struct.dataclass
class MountainCarParams(EnvParams):
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.5
    goal_velocity: float = 0.0
    force: float = 0.001
    gravity: float = 0.0025
    max_steps_in_episode: int = 200


@struct.dataclass
class MountainCarContinuousParams(EnvParams):
    min_action: float = -1.0
    max_action: float = 1.0
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.45
    goal_velocity: float = 0.0
    power: float = 0.0015
    gravity: float = 0.0025
    max_steps_in_episode: int = 999


@struct.dataclass
class MountainCarState(EnvState):
    position: jax.Array
    velocity: jax.Array


def _reset(key):
    position = jax.random.uniform(key, (), minval=-0.6, maxval=-0.4)
    return MountainCarState(time=jnp.int32(0), position=position, velocity=jnp.float32(0.0))


def _move(state, velocity, params):
    """Shared kinematics: clip speed, move, clip position, stop at the left wall."""
    velocity = jnp.clip(velocity, -params.max_speed, params.max_speed)
    position = jnp.clip(state.position + velocity, params.min_position, params.max_position)
    velocity = jnp.where((position == params.min_position) & (velocity < 0), 0.0, velocity)
    terminated = (position >= params.goal_position) & (velocity >= params.goal_velocity)
    return state.replace(time=state.time + 1, position=position, velocity=velocity), terminated


def _obs(state):
    return jnp.stack([state.position, state.velocity]).astype(jnp.float32)


class MountainCar(Env):
    """Drive an under-powered car up the right hill: push left (0), nothing (1), right (2); -1 per step."""

    id = "MountainCar-v0"

    @property
    def default_params(self) -> MountainCarParams:
        return MountainCarParams()

    def reset_env(self, key, params):
        state = _reset(key)
        return _obs(state), state

    def step_uses_key(self, params):
        return False

    def step_env(self, key, state, action, params):
        velocity = (
            state.velocity
            + (action - 1) * params.force
            + jnp.cos(3 * state.position) * (-params.gravity)
        )
        state, terminated = _move(state, velocity, params)
        return _obs(state), state, jnp.float32(-1.0), terminated, {}

    def observation_space(self, params):
        low = jnp.array([params.min_position, -params.max_speed], jnp.float32)
        high = jnp.array([params.max_position, params.max_speed], jnp.float32)
        return Box(low, high, (2,))

    def action_space(self, params):
        return Discrete(3)

    def success_rule(self, params):
        """The flag is reached (terminated) before the step limit."""
        return lambda ret, length, term, last: term

    def make_renderer(self, params):
        from envs.render import GymRenderer

        return GymRenderer(self.id, lambda s: np.array([s.position, s.velocity], np.float64))

class MountainCarContinuous(Env):
    """The continuous car: force in [-1, 1]; +100 at the goal, -0.1 * action^2 per step."""

    id = "MountainCarContinuous-v0"

    @property
    def default_params(self) -> MountainCarContinuousParams:
        return MountainCarContinuousParams()

    def reset_env(self, key, params):
        state = _reset(key)
        return _obs(state), state

    def step_uses_key(self, params):
        return False

    def step_env(self, key, state, action, params):
        action = jnp.reshape(action, (-1,))[0]
        force = jnp.clip(action, params.min_action, params.max_action)
        velocity = (
            state.velocity + force * params.power - params.gravity * jnp.cos(3 * state.position)
        )
        state, terminated = _move(state, velocity, params)
        # gymnasium charges the *unclipped* action.
        reward = jnp.where(terminated, 100.0, 0.0) - action**2 * 0.1
        return _obs(state), state, reward, terminated, {}

    def observation_space(self, params):
        low = jnp.array([params.min_position, -params.max_speed], jnp.float32)
        high = jnp.array([params.max_position, params.max_speed], jnp.float32)
        return Box(low, high, (2,))

    def action_space(self, params):
        return Box(params.min_action, params.max_action, (1,), bounded=True)

    def success_rule(self, params):
        """The flag is reached (terminated) before the step limit."""
        return lambda ret, length, term, last: term

    def make_renderer(self, params):
        from envs.render import GymRenderer

        return GymRenderer(self.id, lambda s: np.array([s.position, s.velocity], np.float32))
