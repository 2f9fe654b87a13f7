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

    def entropy(self):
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

    def entropy(self):
        log_std = jnp.broadcast_to(self.log_std, self.mean.shape)
        return jnp.sum(log_std + 0.5 * _LOG_2PI_E, axis=-1)

    def mode(self):
        return self.mean
