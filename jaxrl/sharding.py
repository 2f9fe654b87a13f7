"""Scale out with JAX's own SPMD partitioner: a 1-D mesh over the devices, NamedShardings on the
training state, `jax.distributed` for several hosts.

The trainer's state has a leading runs axis (seeds x sweep members, `jaxrl.loop.make_train`).
- Several runs: that axis is sharded over the mesh. The runs are independent, so each device
  trains its own runs and no collective is needed.
- One run: the env axis of its env states (`state.env`, the `EnvCarry` of every agent; A3C's
  per-actor carries) is sharded; parameters, optimiser state and replay buffer are replicated.
  jit then partitions the rollout over devices and the mean over the batch in the loss becomes
  an all-reduce, inserted by XLA: the gradient is the same mean as on one device (the partial sums
  are added in another order: equal to float32 rounding, ~1e-7 relative).

Nothing here knows an algorithm: shardings are chosen from the state's pytree paths (leaves
under an `env` attribute) and shapes. Multi-host: `initialize()` wraps `jax.distributed` (flags or
the usual environment variables); process 0 writes logs and checkpoints, and checkpoints are
gathered to host numpy, so they restore onto any device count.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

AXIS = "devices"


class ShardingError(ValueError):
    """A device count or layout that cannot work; the message is one line for the user."""


def devices(spec: str | int = "all") -> list:
    """The devices a `--devices` value names: "all" or a count N (the first N)."""
    all_devices = jax.devices()
    if spec in ("all", None):
        return all_devices
    try:
        n = int(spec)
    except (TypeError, ValueError):
        raise ShardingError(f"--devices must be 'all' or a positive count, got {spec!r}") from None
    if not 1 <= n <= len(all_devices):
        raise ShardingError(f"--devices {n}: this process sees {len(all_devices)} device(s)")
    return all_devices[:n]


def make_mesh(spec: str | int = "all") -> Mesh:
    return Mesh(np.array(devices(spec)), (AXIS,))


def _under_env(path) -> bool:
    return any(getattr(k, "name", None) == "env" for k in path)


def state_shardings(states, mesh: Mesh, num_runs: int, num_envs: int | None = None):
    """A pytree of NamedShardings for the trainer's `states` (leading axis: runs).

    With several runs the runs axis is sharded (num_runs must divide by the device count). With
    one run, leaves under `env` whose axis after the runs axis has `num_envs` entries are sharded
    on that axis and everything else is replicated."""
    n = mesh.devices.size
    replicated = NamedSharding(mesh, P())
    if n == 1:
        return jax.tree.map(lambda _: replicated, states)
    if num_runs > 1:
        if num_runs % n:
            raise ShardingError(f"{num_runs} runs do not split evenly over {n} devices; use a "
                                f"multiple of {n} seeds (or --devices with a divisor)")
        return jax.tree.map(lambda _: NamedSharding(mesh, P(AXIS)), states)
    if num_envs is None or num_envs % n:
        raise ShardingError(f"one run: its {num_envs} envs do not split evenly over {n} devices; "
                            f"use a multiple of {n} envs")

    def leaf(path, x):
        shape = np.shape(x)
        if _under_env(path) and len(shape) >= 2 and shape[1] == num_envs:
            return NamedSharding(mesh, P(None, AXIS))
        # A3C: per-actor env carries [runs, actors, envs, ...]
        if _under_env(path) and len(shape) >= 3 and shape[2] == num_envs:
            return NamedSharding(mesh, P(None, None, AXIS))
        return replicated

    return jax.tree_util.tree_map_with_path(leaf, states)


def shard(states, shardings):
    """Place `states` with `shardings`. Every process holds the same full `states` (they come
    from the same seed or the same checkpoint); each one fills its own devices' shards."""

    def leaf(x, s):
        if jax.process_count() == 1:
            return jax.device_put(x, s)
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            data = leaf(jax.random.key_data(x), s)
            return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, s, lambda index: host[index])

    return jax.tree.map(leaf, states, shardings)


# --------------------------------------------------------------------------------------------
# several hosts
# --------------------------------------------------------------------------------------------
def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> bool:
    """`jax.distributed.initialize` from arguments or the usual environment variables
    (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID; or a cluster jax detects, e.g.
    SLURM). Returns True when running multi-process. On CPU the collectives go through gloo."""
    coordinator = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    if num_processes is None and os.environ.get("JAX_NUM_PROCESSES"):
        num_processes = int(os.environ["JAX_NUM_PROCESSES"])
    if process_id is None and os.environ.get("JAX_PROCESS_ID"):
        process_id = int(os.environ["JAX_PROCESS_ID"])
    if coordinator is None:
        return False
    if jax.config.jax_platforms in (None, "", "cpu") or os.environ.get("JAX_PLATFORMS") == "cpu":
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)
    return jax.process_count() > 1


def is_main_process() -> bool:
    return jax.process_index() == 0


def to_host(x):
    """A global array as one host numpy array on every process (all-gathered when it spans
    several processes); plain arrays pass through."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def policy_params_on_host(algo, states):
    """Every run's policy params (`algo.policy_params` of the batched states [S, ...]) as host
    numpy arrays on every process: what evaluation, --keep-best and PBT's scorer read."""
    return jax.tree.map(to_host, jax.vmap(algo.policy_params)(states))
