"""What the agents share: optimizers with a traced learning rate, replay minibatches (one-step
or n-step, uniform or by priority), and the actor-critic pair."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxrl import losses, replay
from jaxrl.algorithm import Algorithm, field, hyperparams, make_algorithm  # noqa: F401
from jaxrl.networks import PolicyNet, ValueNet


OPTIMIZERS = ("adam", "rmsprop", "rmsprop_tf", "sgd")
GRAD_CLIPS = ("per_network", "global")


def scale_by_rms(decay: float = 0.99, eps=1e-5) -> optax.GradientTransformation:
    """RMSProp's direction as PyTorch and Stable-Baselines3 define it, eps *outside* the square
    root:  nu <- decay nu + (1 - decay) g^2,  direction = g / (sqrt(nu) + eps),  nu_0 = 0.
    (optax's `scale_by_rms` puts eps inside, sqrt(nu + eps): with eps 1e-5 and gradients of
    1e-4 that is a step ~30x smaller; it is `rmsprop_tf`, TensorFlow 1's form.)"""

    def init(params):
        return optax.ScaleByRmsState(nu=jax.tree.map(jnp.zeros_like, params))

    def update(updates, state, params=None):
        nu = jax.tree.map(lambda g, n: decay * n + (1.0 - decay) * g * g, updates, state.nu)
        updates = jax.tree.map(lambda g, n: g / (jnp.sqrt(n) + eps), updates, nu)
        return updates, optax.ScaleByRmsState(nu=nu)

    return optax.GradientTransformation(init, update)


def clip_per_network(max_norm) -> optax.GradientTransformation:
    """Each network's gradient (each top-level entry of the gradient dict: "policy", "value")
    clipped by its own global norm, so that a large critic gradient does not shrink the actor's
    step. A gradient that is not a dict is one network, clipped as a whole."""
    whole = optax.clip_by_global_norm(max_norm)

    def update(updates, state, params=None):
        if not isinstance(updates, dict):
            return whole.update(updates, state)[0], state
        return {k: whole.update(v, state)[0] for k, v in updates.items()}, state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def make_optimizer(name: str, max_grad_norm, eps=1e-5, clip: str = "global"
                   ) -> optax.GradientTransformation:
    """Gradient clipping (`clip`: "global" over all networks together, or "per_network") then the
    Adam / RMSProp / SGD *direction*; the learning rate is applied by `apply_gradients`, so that
    it can be a traced hyper-parameter. `eps`: Adam's and RMSProp's epsilon."""
    if name == "adam":
        direction = optax.scale_by_adam(eps=eps)
    elif name == "rmsprop":
        direction = scale_by_rms(decay=0.99, eps=eps)
    elif name == "rmsprop_tf":  # eps inside the square root, statistics start at 1 (TF1)
        direction = optax.scale_by_rms(decay=0.99, eps=eps, initial_scale=1.0)
    elif name == "sgd":
        direction = optax.identity()
    else:
        raise ValueError(f"unknown optimizer {name!r}; choose {', '.join(OPTIMIZERS)}")
    if clip == "global":
        clipping = optax.clip_by_global_norm(max_grad_norm)
    elif clip == "per_network":
        clipping = clip_per_network(max_grad_norm)
    else:
        raise ValueError(f"unknown grad_clip {clip!r}; choose {', '.join(GRAD_CLIPS)}")
    return optax.chain(clipping, direction)


def optimizer_fn(config, name: str | None = None):
    """`tx(hp)`: the config's optimizer (its `optimizer` field, else `name`, else Adam) with
    the gradient clip `hp["max_grad_norm"]` (per network where the config's `grad_clip` says
    so) and the epsilon `hp["opt_eps"]` (1e-5 where the config has none): traced
    hyper-parameters."""
    name = name or getattr(config, "optimizer", "adam")
    clip = getattr(config, "grad_clip", "global")
    return lambda hp: make_optimizer(name, hp["max_grad_norm"], hp.get("opt_eps", 1e-5), clip)


def learning_rate(lr, updates, num_updates: int | None, anneal: bool):
    """`lr`, or `lr` decayed linearly to 0 over `num_updates` updates when `anneal` is set."""
    if not anneal or not num_updates:
        return lr
    return lr * jnp.maximum(1.0 - updates / num_updates, 0.0)


def num_updates_for(total_steps: int | None, steps_per_update: int) -> int | None:
    if not total_steps:
        return None
    return -(-total_steps // steps_per_update)


def apply_gradients(tx, grads, opt_state, params, lr):
    """One optimizer step: params - lr * direction(grads)."""
    updates, opt_state = tx.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
    return params, opt_state


class ReplayPlan(NamedTuple):
    capacity: int  # buffer_size, rounded up to a multiple of num_envs for n-step targets
    learning_starts: int  # at least n transitions of each env for n-step targets
    store_done: bool  # n-step targets stop at episode ends, so the buffer keeps "done"


def replay_plan(config) -> ReplayPlan:
    """The replay buffer an off-policy config (num_envs, buffer_size, learning_starts, n_step)
    needs. With n-step targets an env's consecutive transitions sit `num_envs` slots apart."""
    n, envs = config.n_step, config.num_envs
    if n < 1:
        raise ValueError(f"n_step must be at least 1, got {n}")
    if n == 1:
        return ReplayPlan(config.buffer_size, config.learning_starts, False)
    return ReplayPlan(-(-config.buffer_size // envs) * envs,
                      max(config.learning_starts, n * envs), True)


def replay_batch(buffer, key, batch_size: int, n_step: int, num_envs: int, gamma) -> dict:
    """A minibatch of transitions with its TD "discount": gamma * (1 - terminated) for one-step
    transitions; for n-step ones the n-step return as "reward", the observation the target
    bootstraps from as "next_obs", and gamma^k (1 - terminated) as "discount" (k transitions
    summed, fewer than n where the episode ended: `losses.n_step_return`). Only the scalars are
    read at every position of a run; observations once each."""
    if n_step == 1:
        batch = replay.sample(buffer, key, batch_size)
        return {**batch, "discount": gamma * (1.0 - batch["terminated"])}
    idx = replay.sequence_indices(buffer, key, batch_size, n_step, num_envs)  # [B, n]
    data = buffer.data
    ret, discount, last = losses.n_step_return(
        data["reward"][idx.T], data["terminated"][idx.T], data["done"][idx.T], gamma)
    batch = jax.tree.map(lambda x: x[idx[:, 0]], {k: v for k, v in data.items()
                                                   if k != "next_obs"})
    next_obs = jax.tree.map(lambda x: x[idx[jnp.arange(batch_size), last]], data["next_obs"])
    return {**batch, "reward": ret, "discount": discount, "next_obs": next_obs}


def prioritized_batch(buffer, priorities, key, batch_size: int, gamma, alpha, beta) -> dict:
    """A one-step minibatch drawn by priority (`replay.sample_prioritized`), with "idx" (the
    slots, for the priorities' update) and "weight", the importance-sampling correction
    (N P(i))^-beta scaled so that the batch's largest is 1 (Schaul et al. 2016)."""
    idx, prob = replay.sample_prioritized(buffer, priorities, key, batch_size, alpha)
    batch = jax.tree.map(lambda buf: buf[idx], buffer.data)
    weight = (jnp.maximum(buffer.size, 1) * jnp.maximum(prob, 1e-30)) ** -beta
    return {**batch, "discount": gamma * (1.0 - batch["terminated"]), "idx": idx,
            "weight": weight / jnp.max(weight)}


def obs_norm_init(obs_shape) -> dict:
    """Running observation statistics before any data: mean 0, variance 1, a tiny count."""
    return {"mean": jnp.zeros(obs_shape, jnp.float32), "var": jnp.ones(obs_shape, jnp.float32),
            "count": jnp.float32(1e-4)}


def obs_norm_apply(stats: dict, obs):
    """The observation standardised by the statistics, clipped to +-10; no gradient reaches
    the statistics."""
    stats = jax.lax.stop_gradient(stats)
    return jnp.clip((obs - stats["mean"]) / jnp.sqrt(stats["var"] + 1e-8), -10.0, 10.0)


def obs_norm_fold(stats: dict, obs) -> dict:
    """Fold a batch of observations [..., *obs_shape] into the statistics (the parallel form
    of Welford's algorithm: Chan et al.)."""
    shape = stats["mean"].shape
    x = obs.reshape((-1, *shape))
    n, mean, var = jnp.float32(x.shape[0]), x.mean(0), x.var(0)
    total = stats["count"] + n
    delta = mean - stats["mean"]
    new_mean = stats["mean"] + delta * n / total
    m2 = stats["var"] * stats["count"] + var * n + delta**2 * stats["count"] * n / total
    return {"mean": new_mean, "var": m2 / total, "count": total}


class ActorCritic:
    """A policy network and a separate value network over the same observation.

    With `normalize_obs`, both see the observation standardised by running statistics (mean,
    variance, count over every observation collected so far, clipped to +-10), kept in
    `params["obs_norm"]`: so they are part of the training state (checkpointed, vmapped over
    seeds) and of the policy params used for evaluation. Gradients never reach them (the
    optimizer's step for them is exactly zero); `update_obs_norm` folds a new batch in.

    Continuous actions: a Gaussian whose log-std starts at `init_log_std`. Unsquashed, its
    samples are clipped into the action bounds by the env's wrapper; with `squash`, a
    `TanhNormal` whose pre-squash samples u the agents store and learn from, and whose action
    is low + (tanh(u) + 1) (high - low) / 2 (`to_env`)."""

    def __init__(self, vec_env, hidden, activation, normalize_obs: bool = False,
                 init_log_std: float = 0.0, squash: bool = False):
        image = len(vec_env.obs_shape) == 3  # [C, H, W] frames (Atari): two Nature CNNs
        self.squash = bool(squash) and not vec_env.discrete
        if self.squash:
            space = vec_env.action_space
            self.low, self.high = np.asarray(space.low), np.asarray(space.high)
            if not (np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high))):
                raise ValueError("squash needs an action space with finite bounds")
        self.policy = PolicyNet(vec_env.action_dim, vec_env.discrete, tuple(hidden), activation,
                                init_log_std=float(init_log_std), image=image,
                                squash=self.squash)
        self.value = ValueNet(tuple(hidden), activation, image=image)
        self.obs_shape = vec_env.obs_shape
        self.discrete = vec_env.discrete
        self.normalize_obs = normalize_obs

    @classmethod
    def for_config(cls, vec_env, config, normalize_obs: bool | None = None):
        """The actor-critic a config's fields describe (hidden, activation, normalize_obs,
        init_log_std, squash)."""
        if normalize_obs is None:
            normalize_obs = getattr(config, "normalize_obs", False)
        return cls(vec_env, config.hidden, config.activation, normalize_obs,
                   getattr(config, "init_log_std", 0.0), getattr(config, "squash", False))

    def init(self, key):
        k1, k2 = jax.random.split(key)
        dummy = jnp.zeros(self.obs_shape, jnp.float32)
        params = {"policy": self.policy.init(k1, dummy), "value": self.value.init(k2, dummy)}
        if self.normalize_obs:
            params["obs_norm"] = obs_norm_init(self.obs_shape)
        return params

    def _obs(self, params, obs):
        return obs_norm_apply(params["obs_norm"], obs) if self.normalize_obs else obs

    def update_obs_norm(self, params, obs):
        """Fold a batch of observations [..., *obs_shape] into the running statistics."""
        if not self.normalize_obs:
            return params
        return {**params, "obs_norm": obs_norm_fold(params["obs_norm"], obs)}

    def dist(self, params, obs):
        return self.policy.apply(params["policy"], self._obs(params, obs))

    def values(self, params, obs):
        return self.value.apply(params["value"], self._obs(params, obs))

    def to_env(self, action):
        """The env's action for a stored one: the squashed and rescaled u with `squash`, else
        the action itself."""
        if not self.squash:
            return action
        return self.low + (jnp.tanh(action) + 1.0) * 0.5 * (self.high - self.low)

    def sample(self, params, key, obs):
        """-> (action, log_prob) for a batch of observations; the action as stored (the
        pre-squash u with `squash`: `to_env` gives the env's)."""
        dist = self.dist(params, obs)
        action = dist.sample(key)
        return action, dist.log_prob(action)

    def act(self, params, obs, key, greedy=False):
        dist = self.dist(params, obs)
        return self.to_env(dist.mode() if greedy else dist.sample(key))
