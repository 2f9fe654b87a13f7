"""An on-device circular replay buffer as pure `(init, add, sample)` functions (optax's pair
shape): fixed shapes, so it lives inside the jitted training state and vmaps over seeds.

Items are any pytree; the agents store (obs, action, reward, terminated, next_obs) with
`next_obs` the *final* observation where the episode ended, so truncated transitions bootstrap
from it and terminated ones do not.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ReplayState:
    data: object  # pytree, every leaf [capacity, ...]
    pos: jax.Array  # next slot to write
    size: jax.Array  # filled slots (<= capacity)

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init(example_item, capacity: int) -> ReplayState:
    """An empty buffer for items shaped like `example_item` (one item, no batch axis)."""
    data = jax.tree.map(
        lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example_item
    )
    return ReplayState(data, jnp.int32(0), jnp.int32(0))


def add(state: ReplayState, items) -> ReplayState:
    """Write a batch of items (leading axis B <= capacity), overwriting the oldest slots."""
    capacity = state.capacity
    batch = jax.tree.leaves(items)[0].shape[0]
    if batch > capacity:
        raise ValueError(f"cannot add {batch} items to a buffer of capacity {capacity}")
    idx = added_slots(state, batch)
    data = jax.tree.map(lambda buf, x: buf.at[idx].set(x), state.data, items)
    return ReplayState(
        data, (state.pos + batch) % capacity, jnp.minimum(state.size + batch, capacity)
    )


def added_slots(state: ReplayState, batch: int):
    """[batch] the slots the next `add` of `batch` items writes (the oldest ones once full)."""
    return (state.pos + jnp.arange(batch)) % state.capacity


def sample(state: ReplayState, key, batch_size: int):
    """`batch_size` items drawn uniformly, with replacement, from the filled slots only."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    # The filled slots are 0..size-1 until the buffer wraps, then all of them.
    return jax.tree.map(lambda buf: buf[idx], state.data)


def sample_prioritized(state: ReplayState, priorities, key, batch_size: int, alpha):
    """Proportional prioritized sampling (Schaul et al. 2016), stratified as theirs: slot i of
    the filled ones with P(i) = p_i^alpha / sum_k p_k^alpha, one draw from each of `batch_size`
    equal slices of the total mass. An inverse-CDF lookup (a cumulative sum and a binary
    search) instead of their sum tree: O(capacity) a minibatch, and fixed shapes.
    Returns ([B] slots, [B] their probabilities)."""
    filled = jnp.arange(state.capacity) < state.size
    mass = jnp.where(filled, priorities.astype(jnp.float32) ** alpha, 0.0)
    cdf = jnp.cumsum(mass)
    total = cdf[-1]
    u = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) / batch_size * total
    # The first slot whose cumulative mass exceeds u; a slot of mass 0 is never it.
    idx = jnp.searchsorted(cdf, u, side="right")
    idx = jnp.minimum(idx, jnp.maximum(state.size - 1, 0)).astype(jnp.int32)
    return idx, mass[idx] / jnp.maximum(total, 1e-30)


def sequence_indices(state: ReplayState, key, batch_size: int, length: int, stride: int):
    """Slots of `batch_size` runs of `length` consecutive transitions of one env: [B, length].

    For a buffer fed `stride` items per `add` (one per env) whose capacity is a multiple of
    `stride`, an env's next transition sits `stride` slots after its last one. Starts are drawn
    uniformly from the filled slots that have `length - 1` later transitions of their env in the
    buffer, so a run never reads an empty or an overwritten slot. Callers gather only the fields
    they need at each position (`buf[idx]`).
    """
    capacity = state.capacity
    if capacity % stride:
        raise ValueError(f"sequences need a capacity that is a multiple of the stride "
                         f"({capacity} % {stride} != 0)")
    starts = jnp.maximum(state.size - (length - 1) * stride, 1)
    oldest = (state.pos - state.size) % capacity
    first = (oldest + jax.random.randint(key, (batch_size,), 0, starts)) % capacity
    return (first[:, None] + stride * jnp.arange(length)[None, :]) % capacity


def transition_item(obs, action, masked: bool = False, done: bool = False):
    """The example item of a transition buffer (one transition, no batch axis). Observations
    keep their dtype (Atari frames stay uint8). `masked` adds a 0/1 "mask" (see `transitions`);
    `done` a 0/1 "done" (terminated or truncated), which n-step returns stop at."""
    item = {"obs": obs, "action": action, "reward": jnp.float32(0.0),
            "terminated": jnp.float32(0.0), "next_obs": obs}
    if masked:
        item["mask"] = jnp.float32(0.0)
    if done:
        item["done"] = jnp.float32(0.0)
    return item


def transitions(traj, masked: bool = False, done: bool = False):
    """The items of a one-step `rollout` Transition [1, N, ...]: N transitions to `add`.
    `masked`: keep `traj.valid` as "mask", which the losses use as a weight (an env's reset
    step, such as ale-py's after game over, is stored but weighs nothing). `done`: keep
    terminated-or-truncated as "done" (for n-step returns)."""
    items = {"obs": traj.obs[0], "action": traj.action[0], "reward": traj.reward[0],
             "terminated": traj.terminated[0].astype(jnp.float32), "next_obs": traj.next_obs[0]}
    if masked:
        items["mask"] = traj.valid[0].astype(jnp.float32)
    if done:
        items["done"] = (traj.terminated[0] | traj.truncated[0]).astype(jnp.float32)
    return items
