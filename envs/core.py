"""The environment contract: spaces, parameters, and auto-resetting `step`.

Every environment is a stateless object whose methods are pure functions of explicit keys,
states and params (gymnax's shape), with termination and truncation kept apart::

    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

`step` auto-resets: when the episode ends (terminated or truncated) the returned `obs` and
`state` already belong to the next episode, and `info["final_obs"]` holds the last observation
of the finished one, so that value targets can bootstrap on truncation but not on termination.
The time limit lives here, in the base class: every env state carries `time`, and
`truncated = time >= params.max_steps_in_episode`, exactly like gymnasium's `TimeLimit`
(which also reports truncated=True when the limit coincides with termination).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.resets import reset_where_done

Array = jax.Array
PRNGKey = jax.Array

# An episode rule: f(episode_return, episode_length, terminated, last_reward) -> bool array,
# elementwise and jit-able; `last_reward` is the reward of the episode's final step. An env
# declares its success rule and (the landers) its endings as such rules.
EpisodeRule = Callable[[Array, Array, Array, Array], Array]


# --------------------------------------------------------------------------------------------
# Spaces
# --------------------------------------------------------------------------------------------
class Space:
    """Base class of the action and observation spaces."""

    shape: tuple[int, ...]
    dtype: Any

    def sample(self, key: PRNGKey) -> Array:
        raise NotImplementedError

    def contains(self, x: Array) -> Array:
        raise NotImplementedError


class Discrete(Space):
    """Integers 0 .. n-1."""

    def __init__(self, n: int):
        self.n = int(n)
        self.shape = ()
        self.dtype = jnp.int32

    def sample(self, key: PRNGKey) -> Array:
        return jax.random.randint(key, (), 0, self.n, dtype=self.dtype)

    def contains(self, x: Array) -> Array:
        x = jnp.asarray(x)
        return jnp.logical_and(x >= 0, x < self.n) & (jnp.floor(x) == x)

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class Box(Space):
    """A box in R^shape with (possibly infinite) bounds."""

    def __init__(self, low, high, shape: tuple[int, ...] | None = None, dtype=jnp.float32,
                 bounded: bool | None = None):
        """`bounded=True` promises finite bounds (so `sample` draws one uniform even when the
        bounds are traced); None infers it from concrete bounds."""
        self.bounded = bounded
        low = jnp.asarray(low, dtype=dtype)
        high = jnp.asarray(high, dtype=dtype)
        if shape is None:
            shape = jnp.broadcast_shapes(low.shape, high.shape)
        self.shape = tuple(shape)
        self.low = jnp.broadcast_to(low, self.shape)
        self.high = jnp.broadcast_to(high, self.shape)
        self.dtype = dtype

    def sample(self, key: PRNGKey) -> Array:
        # Unbounded dimensions are sampled from a unit normal, as gymnasium does.
        bounded_everywhere = self.bounded
        if bounded_everywhere is None:
            try:
                bounded_everywhere = bool(np.all(np.isfinite(np.asarray(self.low)))
                                          and np.all(np.isfinite(np.asarray(self.high))))
            except jax.errors.TracerArrayConversionError:  # traced bounds of unknown kind
                bounded_everywhere = False
        if bounded_everywhere:  # one uniform draw: the common case, and the cheap one
            return jax.random.uniform(key, self.shape, self.dtype, self.low, self.high)
        low = jnp.where(jnp.isfinite(self.low), self.low, -1.0)
        high = jnp.where(jnp.isfinite(self.high), self.high, 1.0)
        k1, k2 = jax.random.split(key)
        uniform = jax.random.uniform(k1, self.shape, self.dtype, low, high)
        normal = jax.random.normal(k2, self.shape, self.dtype)
        bounded = jnp.isfinite(self.low) & jnp.isfinite(self.high)
        return jnp.where(bounded, uniform, normal)

    def contains(self, x: Array) -> Array:
        x = jnp.asarray(x)
        return jnp.all((x >= self.low) & (x <= self.high))

    def __repr__(self) -> str:
        return f"Box(shape={self.shape}, low={self.low.tolist()}, high={self.high.tolist()})"


# --------------------------------------------------------------------------------------------
# Params and state
# --------------------------------------------------------------------------------------------
@struct.dataclass
class EnvParams:
    """Base of every env's params. Subclasses add physics constants and variant switches."""

    max_steps_in_episode: int = 1000


@struct.dataclass
class EnvState:
    """Base of every env's state: the step counter of the current episode."""

    time: Array


# --------------------------------------------------------------------------------------------
# Env
# --------------------------------------------------------------------------------------------
class Env:
    """Base class: subclasses implement `reset_env`, `step_env`, `get_obs` and the spaces."""

    id: str = "Env"

    # An env without instance state is its class: two of them behave identically, so they compare
    # and hash equal, and a function jitted with one as a static argument is not compiled again
    # for another made by a second `envs.make`. An env that holds state (a wrapper, the Brax and
    # gymnasium adapters) keeps identity semantics.
    def __eq__(self, other) -> bool:
        return self is other or (type(self) is type(other) and not vars(self) and not vars(other))

    def __hash__(self) -> int:
        return hash(type(self)) if not vars(self) else object.__hash__(self)

    @property
    def default_params(self) -> EnvParams:
        raise NotImplementedError

    # -- subclass interface ------------------------------------------------------------------
    def reset_env(self, key: PRNGKey, params: EnvParams) -> tuple[Array, EnvState]:
        raise NotImplementedError

    def step_env(
        self, key: PRNGKey, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, dict]:
        """One transition without auto-reset and without the time limit.

        Returns (obs, state, reward, terminated, info); `state.time` must be incremented.
        """
        raise NotImplementedError

    def step_uses_key(self, params: EnvParams) -> bool:
        """Whether `step_env` draws random numbers (a static answer). Where it does not, `step`
        hands its key to the reset whole instead of splitting it: one hash fewer per env step,
        which is a good part of a light env's cost."""
        return True

    def reset_batch_fraction(self, params: EnvParams) -> float | None:
        """None (the default): `step` computes the reset for every env and selects it where the
        episode ended, which is cheapest where a reset is cheap. A fraction f: under vmap, only
        the envs that ended are reset, ceil(f * n) per round (`envs.resets`), for envs whose
        reset is dear. The results are the same either way."""
        return None

    def check_params(self, params: EnvParams) -> None:
        """Raise a one-line ValueError for params out of their range (`envs.make` calls it)."""

    def check_ranges(self, params: EnvParams, positive=(), non_negative=()) -> None:
        """The common ranges, for `check_params`: the named params > 0 (lengths, masses, rates),
        >= 0 (frictions). Arrays (a batch of params) are checked element-wise; traced values
        (params vmapped inside a program) are not checked there (`envs.make` checks them)."""
        for names, ok, word in ((positive, lambda v: v > 0, "> 0"),
                                (non_negative, lambda v: v >= 0, ">= 0")):
            for name in names:
                value = getattr(params, name)
                try:
                    concrete = np.asarray(value)
                except (jax.errors.TracerArrayConversionError,
                        jax.errors.ConcretizationTypeError):
                    continue
                if not bool(np.all(ok(concrete))):
                    raise ValueError(f"param {name!r} of {self.id} must be {word}, got {value}")

    def observation_space(self, params: EnvParams) -> Space:
        raise NotImplementedError

    def action_space(self, params: EnvParams) -> Space:
        raise NotImplementedError

    # -- what the env says of its own episodes and frames (optional) -------------------------
    def success_rule(self, params: EnvParams) -> EpisodeRule | None:
        """The env's success rule under `params` (None: it has none). One rule for the
        training-time metrics and for evaluation."""
        return None

    def endings(self, params: EnvParams) -> dict[str, EpisodeRule] | None:
        """How an episode ended, `{name: rule}`, rules that put every episode in exactly one
        ending (None: the env names none)."""
        return None

    def make_renderer(self, params: EnvParams):
        """A renderer, `r(state, action=None) -> (H, W, 3) uint8` for one unbatched state with
        `r.close()`, or None where the env does not draw itself (`envs.render`)."""
        return None

    # -- public contract ---------------------------------------------------------------------
    def reset(self, key: PRNGKey, params: EnvParams | None = None) -> tuple[Array, EnvState]:
        """Start an episode. Returns (obs, state)."""
        params = self.default_params if params is None else params
        return self.reset_env(key, params)

    def step(
        self, key: PRNGKey, state: EnvState, action: Array, params: EnvParams | None = None
    ) -> tuple[Array, EnvState, Array, Array, Array, dict]:
        """One auto-resetting transition.

        Returns (obs, state, reward, terminated, truncated, info) with `info["final_obs"]` the
        observation that ended the episode (equal to `obs` when the episode goes on).
        """
        params = self.default_params if params is None else params
        action = jnp.asarray(action)  # a Python number works too
        key_step, key_reset = self._step_keys(key, params)
        obs_st, state_st, reward, terminated, truncated, info = self._transition(
            key_step, state, action, params)
        done = jnp.logical_or(terminated, truncated)
        obs, state = reset_where_done(self.reset_env, self.reset_batch_fraction(params), done,
                                      key_reset, obs_st, state_st, params)
        info["final_obs"] = obs_st
        return obs, state, reward, terminated, truncated, info

    def step_no_reset(
        self, key: PRNGKey, state: EnvState, action: Array, params: EnvParams | None = None
    ) -> tuple[Array, EnvState, Array, Array, Array, dict]:
        """`step` without its auto-reset: the same transition from the same key (reward,
        terminated, truncated and info equal `step`'s), and where the episode ended, the state
        it ended in instead of a fresh one. For a caller that plays each env one episode and
        ignores it after its end (an evaluation), which `step` would pay a reset on every step
        that it never uses (a quarter of a lander step's program). No `info["final_obs"]`."""
        params = self.default_params if params is None else params
        key_step, _ = self._step_keys(key, params)
        return self._transition(key_step, state, jnp.asarray(action), params)

    def _step_keys(self, key, params):
        """(step key, reset key) of one `step`: split only where `step_env` draws numbers."""
        if self.step_uses_key(params):
            key_step, key_reset = jax.random.split(key)
            return key_step, key_reset
        return key, key

    def _transition(self, key, state, action, params):
        obs, state, reward, terminated, info = self.step_env(key, state, action, params)
        truncated = state.time >= params.max_steps_in_episode
        return (obs, state, jnp.asarray(reward, jnp.float32), jnp.asarray(terminated, jnp.bool_),
                jnp.asarray(truncated, jnp.bool_), dict(info))

    # -- helpers -----------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.id

    def num_actions(self, params: EnvParams | None = None) -> int:
        space = self.action_space(self.default_params if params is None else params)
        if not isinstance(space, Discrete):
            raise TypeError(f"{self.id} has a continuous action space")
        return space.n

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.id}>"


# --------------------------------------------------------------------------------------------
# Batch envs: num_envs envs stepped together, the interface every agent steps
# --------------------------------------------------------------------------------------------
class BatchEnv:
    """`num_envs` envs stepped together as one: what an agent's update steps.

    `jaxrl.rollout.VecEnv` vmaps a JAX `Env` into one; `envs.atari.AtariVecEnv` (ale-py's
    emulator pool) and `envs.gym_import.HostVecEnv` (a gymnasium vector env) are ones by
    themselves, with *host state*: their emulators live in this process, so the trainer runs
    one seed per process and never saves their state in a checkpoint.

    reset(key) -> (obs [N, *obs_shape], state)
    step(key, state, action [N, ...]) -> (obs, state, reward, terminated, truncated, info), with
        info["final_obs"], info["episode_done"], info["episode_return"],
        info["episode_length"] (the finished episode's totals where episode_done, counted by
        `envs.wrappers.count_episode`) and, where `masks_steps`, info["valid"]
    sample_actions(key) -> action [N, ...]
    """

    host_state: bool = True  # False for a vmapped JAX env, whose state is a pure pytree
    masks_steps: bool = False  # info["valid"] marks the steps that are transitions
    eval_epsilon: float = 0.0  # the evaluation's epsilon (Atari's protocol: 0.05)
    # The algorithms that train on it (None: every one whose action space fits).
    trains_with: tuple[str, ...] | None = None
    kind: str = "a batch env"  # what a one-line error calls it ("Atari")

    num_envs: int
    action_space: Space
    observation_space: Space

    @property
    def discrete(self) -> bool:
        return isinstance(self.action_space, Discrete)

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return self.observation_space.shape

    @property
    def action_dim(self) -> int:
        return self.action_space.n if self.discrete else self.action_space.shape[0]

    def reset(self, key: PRNGKey):
        raise NotImplementedError

    def step(self, key: PRNGKey, state, action: Array):
        raise NotImplementedError

    def sample_actions(self, key: PRNGKey) -> Array:
        keys = jax.random.split(key, self.num_envs)
        return jax.vmap(self.action_space.sample)(keys)

    def success_rule(self, params=None) -> EpisodeRule | None:
        """The envs' success rule (None: none), as `Env.success_rule`."""
        return None

    def endings(self, params=None):
        """The envs' named endings (None: none), as `Env.endings`."""
        return None

    def make_renderer(self, params=None):
        """None: a batch env's frames are its emulators' own, not drawn from a state."""
        return None

    @property
    def has_success(self) -> bool:
        return self.success_rule() is not None

    def episode_success(self, ret, length, term, last) -> Array:
        rule = self.success_rule()
        return jnp.zeros_like(term) if rule is None else rule(ret, length, term, last)

    def close(self) -> None:
        """Release what the envs hold on the host (emulators, processes)."""
