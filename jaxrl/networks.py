"""Networks (flax.linen): MLP torsos, policy / value / Q heads, the Nature CNN."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax.numpy as jnp
import numpy as np

from jaxrl.distributions import Categorical, DiagGaussian, TanhNormal

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu, "elu": nn.elu, "gelu": nn.gelu, "silu": nn.silu}


def orthogonal(scale: float = np.sqrt(2)):
    return nn.initializers.orthogonal(scale)


def hidden_layers(x, hidden: Sequence[int], activation: str, layer_norm: bool = False):
    """Dense layers of the widths `hidden` (flax's default init), each followed by the
    activation, with LayerNorm before it where `layer_norm`: the torso of the Q networks and
    the off-policy actors. Call it inside a compact module: the layers are that module's."""
    act = ACTIVATIONS[activation]
    for width in hidden:
        x = nn.Dense(width)(x)
        x = act(nn.LayerNorm()(x) if layer_norm else x)
    return x


class MLP(nn.Module):
    """Dense layers with orthogonal init; the last layer has `out_dim` units and no activation."""

    hidden: Sequence[int]
    out_dim: int
    activation: str = "tanh"
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        act = ACTIVATIONS[self.activation]
        for width in self.hidden:
            x = act(nn.Dense(width, kernel_init=orthogonal(), bias_init=nn.initializers.zeros)(x))
        return nn.Dense(
            self.out_dim, kernel_init=orthogonal(self.out_scale), bias_init=nn.initializers.zeros
        )(x)


class PolicyNet(nn.Module):
    """obs -> action distribution: Categorical logits, or a Gaussian with a learned,
    state-independent log-std starting at `init_log_std` (`squash`: tanh-squashed, a
    `TanhNormal`). `image`: uint8 [.., C, H, W] frames through the Nature CNN instead of the
    MLP."""

    action_dim: int
    discrete: bool
    hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = 0.0
    image: bool = False
    squash: bool = False

    @nn.compact
    def __call__(self, obs):
        out = (NatureCNN(self.action_dim)(obs) if self.image else
               MLP(self.hidden, self.action_dim, self.activation, out_scale=0.01)(obs))
        if self.discrete:
            return Categorical(out)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.init_log_std), (self.action_dim,)
        )
        return (TanhNormal if self.squash else DiagGaussian)(out, log_std)


class ValueNet(nn.Module):
    """obs -> scalar state value (`image`: through the Nature CNN)."""

    hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"
    image: bool = False

    @nn.compact
    def __call__(self, obs):
        if self.image:
            return NatureCNN(1)(obs)[..., 0]
        return MLP(self.hidden, 1, self.activation, out_scale=1.0)(obs)[..., 0]


class QNet(nn.Module):
    """obs -> one Q-value per discrete action; optionally a dueling head (Wang et al. 2016) and
    LayerNorm before each hidden activation (Gallici et al. 2024, "Simplifying Deep Temporal
    Difference Learning": normalised features keep off-policy TD from diverging)."""

    num_actions: int
    hidden: Sequence[int] = (64, 64)
    activation: str = "relu"
    dueling: bool = False
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs):
        x = hidden_layers(obs, self.hidden, self.activation, self.layer_norm)
        if not self.dueling:
            return nn.Dense(self.num_actions)(x)
        value = nn.Dense(1)(x)
        advantage = nn.Dense(self.num_actions)(x)
        return value + advantage - advantage.mean(axis=-1, keepdims=True)


class DeterministicActor(nn.Module):
    """obs -> action in [low, high] via tanh (DDPG / TD3)."""

    action_dim: int
    low: Sequence[float]
    high: Sequence[float]
    hidden: Sequence[int] = (256, 256)
    activation: str = "relu"

    @nn.compact
    def __call__(self, obs):
        x = hidden_layers(obs, self.hidden, self.activation)
        x = nn.tanh(nn.Dense(self.action_dim)(x))
        low, high = jnp.asarray(self.low), jnp.asarray(self.high)
        return low + (x + 1.0) * 0.5 * (high - low)


class SquashedGaussianActor(nn.Module):
    """obs -> `TanhNormal` with a state-dependent log-std (SAC; Haarnoja et al. 2018): one
    MLP torso, a mean and a log-std head, the log-std squashed by tanh into
    [log_std_min, log_std_max] (as CleanRL's SAC), so that it stays bounded without a hard clip
    that stops its gradient."""

    action_dim: int
    hidden: Sequence[int] = (256, 256)
    activation: str = "relu"
    log_std_min: float = -5.0
    log_std_max: float = 2.0

    @nn.compact
    def __call__(self, obs):
        x = hidden_layers(obs, self.hidden, self.activation)
        mean = nn.Dense(self.action_dim)(x)
        t = nn.tanh(nn.Dense(self.action_dim)(x))
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (t + 1.0)
        return TanhNormal(mean, log_std)


class QCritic(nn.Module):
    """(obs, action) -> scalar Q-value (DDPG / TD3 / SAC), or with `num_atoms` > 1 the logits
    of a categorical distribution of the return over fixed atoms (C51; Bellemare et al. 2017,
    as FastTD3's critic). `layer_norm`: LayerNorm before each hidden activation, as `QNet`."""

    hidden: Sequence[int] = (256, 256)
    activation: str = "relu"
    layer_norm: bool = False
    num_atoms: int = 1

    @nn.compact
    def __call__(self, obs, action):
        x = hidden_layers(jnp.concatenate([obs, action], axis=-1), self.hidden, self.activation,
                          self.layer_norm)
        out = nn.Dense(self.num_atoms)(x)
        return out[..., 0] if self.num_atoms == 1 else out


class NatureCNN(nn.Module):
    """Mnih et al. 2015: conv 8x8/4 32, 4x4/2 64, 3x3/1 64, fc 512; uint8 [.., C, H, W] input.
    `dueling`: value and advantage heads on the 512 features (Wang et al. 2016)."""

    out_dim: int
    dueling: bool = False

    @nn.compact
    def __call__(self, x):
        x = jnp.transpose(x, (*range(x.ndim - 3), x.ndim - 2, x.ndim - 1, x.ndim - 3))
        x = x.astype(jnp.float32) / 255.0
        x = nn.relu(nn.Conv(32, (8, 8), (4, 4), padding="VALID")(x))
        x = nn.relu(nn.Conv(64, (4, 4), (2, 2), padding="VALID")(x))
        x = nn.relu(nn.Conv(64, (3, 3), (1, 1), padding="VALID")(x))
        x = x.reshape((*x.shape[:-3], -1))
        x = nn.relu(nn.Dense(512)(x))
        if not self.dueling:
            return nn.Dense(self.out_dim)(x)
        value, advantage = nn.Dense(1)(x), nn.Dense(self.out_dim)(x)
        return value + advantage - advantage.mean(axis=-1, keepdims=True)
