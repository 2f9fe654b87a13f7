"""Action distributions as small pytrees: sample, log-prob, entropy and mode (the greedy action)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

_LOG_2PI_E = 1.0 + math.log(2 * math.pi)  # a Python float: no JAX backend at import


@struct.dataclass
class Categorical:
    """A categorical distribution over the last axis of `logits`."""

    logits: jax.Array  # [..., num_actions]

    def sample(self, key):
        return jax.random.categorical(key, self.logits).astype(jnp.int32)

    def log_prob(self, action):
        logp = jax.nn.log_softmax(self.logits)
        return jnp.take_along_axis(logp, action[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self, key=None):
        logp = jax.nn.log_softmax(self.logits)
        return -jnp.sum(jnp.exp(logp) * logp, axis=-1)

    def mode(self):
        return jnp.argmax(self.logits, axis=-1).astype(jnp.int32)


@struct.dataclass
class DiagGaussian:
    """A diagonal Gaussian; log-probs and entropies are summed over the last (action) axis."""

    mean: jax.Array  # [..., action_dim]
    log_std: jax.Array  # broadcastable to mean

    def sample(self, key):
        return self.mean + jnp.exp(self.log_std) * jax.random.normal(key, self.mean.shape)

    def log_prob(self, action):
        z = (action - self.mean) * jnp.exp(-self.log_std)
        log_std = jnp.broadcast_to(self.log_std, self.mean.shape)
        return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)

    def entropy(self, key=None):
        log_std = jnp.broadcast_to(self.log_std, self.mean.shape)
        return jnp.sum(log_std + 0.5 * _LOG_2PI_E, axis=-1)

    def mode(self):
        return self.mean


def tanh_log_det(u):
    """log |d tanh(u) / du| = log(1 - tanh(u)^2), in the form that stays finite for large |u|:
    2 (log 2 - u - softplus(-2u))."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


@struct.dataclass
class TanhNormal:
    """A diagonal Gaussian over a pre-squash variable u, squashed into (-1, 1) by a = tanh(u)
    (Brax's `NormalTanhDistribution`). `sample` and `mode` return u, as the agents store it;
    `squash` maps it to the action. `log_prob(u)` is the density of a = tanh(u): the Gaussian's
    minus log(1 - tanh(u)^2), by the change of variables. The entropy has no closed form: with
    a key it is the one-sample estimate H(u) + log|tanh'(u)| at a reparameterised sample, as
    Brax estimates it; without, the log-det at the mean."""

    mean: jax.Array  # [..., action_dim]
    log_std: jax.Array

    def _gaussian(self):
        return DiagGaussian(self.mean, self.log_std)

    def sample(self, key):
        return self._gaussian().sample(key)

    def log_prob(self, u):
        return self._gaussian().log_prob(u) - jnp.sum(tanh_log_det(u), axis=-1)

    def entropy(self, key=None):
        u = self.mean if key is None else self.sample(key)
        return self._gaussian().entropy() + jnp.sum(tanh_log_det(u), axis=-1)

    def mode(self):
        return self.mean

    @staticmethod
    def squash(u):
        return jnp.tanh(u)
