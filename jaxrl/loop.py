"""The one training loop: chunks of a jitted `lax.scan` over `update`, vmapped over seeds.

    trainer = make_train(algo, num_seeds=8, updates_per_chunk=50)
    states = trainer.init(jax.random.key(0))          # [num_seeds, ...] pytree
    states, metrics = trainer.chunk(states)            # 50 updates of every seed, one XLA call

`run` drives it: it calls `chunk` until the step budget is spent and, between chunks, hands the
per-chunk metrics to callbacks (logging, progress, checkpoints). Metrics are reduced inside the
chunk — counts and sums are added, everything else averaged — so memory does not grow with the
run. The loop knows nothing about any algorithm.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl.algorithm import Algorithm, hyperparams
from jaxrl.sharding import to_host

# Metric names that are added over a chunk rather than averaged.
SUMMED = ("episodes", "return_sum", "length_sum", "successes")


def reduce_metrics(stacked: dict) -> dict:
    """[updates, ...] metrics of one chunk -> one value per metric."""
    out = {}
    if "success_seq" in stacked:
        from jaxrl.rollout import compose_episode_order

        out["success_seq"], out["success_seq_valid"], out["first_success_rank"] = \
            compose_episode_order(stacked["episodes"], stacked["success_seq"],
                                  stacked["success_seq_valid"], stacked["first_success_rank"])
    for name, value in stacked.items():
        if name in out:
            continue
        if name in SUMMED or name.endswith("_sum"):
            out[name] = jnp.sum(value, axis=0)
        elif name.endswith("_max"):
            out[name] = jnp.max(value, axis=0)
        else:
            out[name] = jnp.mean(value, axis=0)
    return out


def finish_metrics(m: dict) -> dict:
    """Host side: turn episode sums into means (NaN where no episode finished in the chunk)."""
    m = dict(m)
    if "episodes" in m:
        episodes = np.asarray(m["episodes"], np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            m["episode_return"] = np.where(episodes > 0, m["return_sum"] / episodes, np.nan)
            m["episode_length"] = np.where(episodes > 0, m["length_sum"] / episodes, np.nan)
    return m


@dataclasses.dataclass
class Trainer:
    algo: Algorithm
    num_seeds: int
    updates_per_chunk: int
    init: Callable  # key -> states [num_seeds, ...]
    init_batch: Callable  # (keys [S], hp {name: [S]}) -> states
    init_args: Callable  # (key, hp, seeds_per_member) -> the (keys, hp) `init` calls init_batch on
    chunk: Callable  # states -> (states, metrics {name: [S]})
    trace_counter: list

    @property
    def traces(self) -> int:
        """How many times the chunk function was traced (1 for a run that compiled once)."""
        return self.trace_counter[0]

    def compile(self, states) -> float:
        """Compile the chunk function for `states` ahead of time; returns the seconds it took."""
        t0 = time.perf_counter()
        self.chunk = self.chunk.lower(states).compile()
        return time.perf_counter() - t0

    @property
    def steps_per_chunk(self) -> int:
        """Env steps per chunk, per seed."""
        return self.algo.steps_per_update * self.updates_per_chunk


def init_compiler_options() -> dict | None:
    """XLA options for the program that makes a run's first states, on the CPU: LLVM at level 1,
    not XLA's default 2. That program runs once, so how fast its code is does not matter, but
    its compile is most of a short run's wait: the network initialisers' threefry and erf_inv
    kernels take LLVM's level 2 seconds (A2C on CartPole, 4 seeds: 9.2 s, at level 1 3.1 s;
    on LunarLander-v3 18.9 s and 6.8 s). The states come out bit for bit the same (compared
    leaf by leaf for REINFORCE, A2C, PPO, A3C, DQN, DDPG, TD3 and SAC on classic tasks and
    landers; tests/test_loop.py checks one). Level 0 would change them (by an ulp: another
    float order), so it is not used. Other backends compile as they do by default."""
    return {"xla_backend_optimization_level": 1} if jax.default_backend() == "cpu" else None


def make_train(algo: Algorithm, num_seeds: int = 1, updates_per_chunk: int = 10,
               state_sharding=None, unroll: int = 1) -> Trainer:
    """Jitted init and chunk functions for `num_seeds` independent runs in one program.

    `state_sharding` (a pytree of shardings for the states, `jaxrl.sharding.state_shardings`)
    pins the chunk's input and output states to it; XLA partitions the program over the mesh.
    `unroll` updates run per iteration of the chunk's loop (`lax.scan`'s unroll): the same
    arithmetic in fewer loop iterations, for a longer compile."""
    counter = [0]

    def chunk_one(state):
        state, stacked = jax.lax.scan(lambda s, _: algo.update(s), state, None, updates_per_chunk,
                                     unroll=min(unroll, updates_per_chunk))
        return state, reduce_metrics(stacked)

    if algo.vmap_seeds:
        seeds_map = jax.vmap
    else:  # a batch-level env (Atari) owns host state: one seed, run without vmap
        if num_seeds != 1:
            raise ValueError(f"{algo.name} on this env runs one seed per process "
                             f"(its env steps a host emulator pool), not {num_seeds}")

        def seeds_map(fn):  # the seed axis of size 1, kept so the host code sees [1, ...]
            def one(*args):
                out = fn(*jax.tree.map(lambda x: x[0], args))
                return jax.tree.map(lambda x: x[None], out)
            return one

    def chunk(states):
        counter[0] += 1  # runs only while tracing
        return seeds_map(chunk_one)(states)

    init_batch = jax.jit(seeds_map(algo.init), compiler_options=init_compiler_options())

    def init_args(key, hp: dict | None = None, seeds_per_member: int | None = None):
        index = jnp.arange(num_seeds) % (seeds_per_member or num_seeds)
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(index)
        if hp is None:
            hp = {k: jnp.full((num_seeds,), v) for k, v in hyperparams(algo.config).items()}
        return keys, hp

    def init(key, hp: dict | None = None, seeds_per_member: int | None = None):
        """States of `num_seeds` runs; run i uses fold_in(key, i % seeds_per_member), so in a
        sweep every grid member sees the same seeds. hp: {name: [num_seeds]} or None."""
        return init_batch(*init_args(key, hp, seeds_per_member))

    return Trainer(
        algo=algo,
        num_seeds=num_seeds,
        updates_per_chunk=updates_per_chunk,
        init=init,
        init_batch=init_batch,
        init_args=init_args,
        chunk=jax.jit(chunk, donate_argnums=0) if state_sharding is None else
        jax.jit(chunk, donate_argnums=0, in_shardings=(state_sharding,),
                out_shardings=(state_sharding, None)),
        trace_counter=counter,
    )


def sweep_hparams(config, sweep: dict, num_seeds: int) -> tuple[dict, list[dict]]:
    """Hyper-parameter leaves for a grid: run r is member r // num_seeds, seed r % num_seeds.

    sweep: {name: [values]} over float fields of `config`. Returns ({name: [M * S]}, members).
    """
    names = list(sweep)
    members = [dict(zip(names, values)) for values in itertools.product(*sweep.values())]
    return member_hparams(config, members, num_seeds), members


def member_hparams(config, members: list[dict], num_seeds: int) -> dict:
    """Hyper-parameter leaves {name: [M * S]} of members (each a dict of the values it sets,
    the config's elsewhere): run r is member r // num_seeds."""
    base = {k: float(v) for k, v in hyperparams(config).items()}  # Python floats: a list of
    return {                                                     # arrays converts slowly
        k: jnp.array([m.get(k, v) for m in members for _ in range(num_seeds)], jnp.float32)
        for k, v in base.items()
    }


def plan_chunks(steps_per_update: int, total_steps: int, updates_per_chunk: int) -> tuple[int, int]:
    """(updates_per_chunk, num_chunks) covering `total_steps` per seed in whole chunks.

    Every chunk has the same length, so the chunk function compiles once; the budget is rounded
    up to whole updates and, when it is not a multiple of the chunk, the chunk is shortened.
    """
    num_updates = max(1, math.ceil(total_steps / steps_per_update))
    updates_per_chunk = max(1, min(updates_per_chunk, num_updates))
    num_chunks = math.ceil(num_updates / updates_per_chunk)
    updates_per_chunk = math.ceil(num_updates / num_chunks)
    return updates_per_chunk, num_chunks


@dataclasses.dataclass
class ChunkInfo:
    index: int  # 0-based chunk number
    num_chunks: int
    env_steps: int  # per seed, after this chunk
    wall_time: float  # seconds since the run began (compile included)
    metrics: dict  # {name: np.ndarray [num_seeds]}
    last: bool = False  # the run stops after this chunk (its end, or the time limit)
    seconds: float = 0.0  # since the previous chunk's end (its callbacks included): this one's


def run(
    trainer: Trainer,
    states,
    num_chunks: int,
    callbacks: Sequence[Callable[[ChunkInfo, object], None]] = (),
    start_chunk: int = 0,
    start_time: float | None = None,
    time_limit: float | None = None,
    stop: Callable[[], bool] | None = None,
    transforms: Sequence[Callable[[ChunkInfo, object], object]] = (),
):
    """Call `trainer.chunk` `num_chunks - start_chunk` times; callbacks see each chunk's metrics.

    With `time_limit` (seconds since `start_time`), stop after the last chunk expected to end
    within it: after a chunk that ends past it, or whose successor, as long as this chunk took,
    would (a chunk once begun runs to its end); with `stop`, after the first chunk at whose end
    `stop()` is true (a signal asked the run to stop). That chunk's `ChunkInfo.last` is True,
    as the final chunk's always is.
    Returns (final states, list of ChunkInfo). A callback may raise to stop the run.
    `transforms`, after the callbacks: `(info, states) -> states`, the states the next chunk
    starts from (population-based training's exploit, a hyper-parameter schedule, the
    checkpoint of what the next chunk starts from).
    """
    t0 = time.perf_counter() if start_time is None else start_time
    history = []
    previous = time.perf_counter() - t0
    for i in range(start_chunk, num_chunks):
        states, metrics = trainer.chunk(states)
        metrics = finish_metrics(jax.tree.map(to_host, metrics))
        wall = time.perf_counter() - t0
        seconds, previous = wall - previous, wall
        info = ChunkInfo(
            index=i,
            num_chunks=num_chunks,
            env_steps=(i + 1) * trainer.steps_per_chunk,
            wall_time=wall,
            metrics=metrics,
            last=i == num_chunks - 1 or bool(time_limit and wall + seconds > time_limit)
            or bool(stop and stop()),
            seconds=seconds,
        )
        history.append(info)
        for cb in callbacks:
            cb(info, states)
        for transform in transforms:
            states = transform(info, states)
        if info.last:
            break
    return states, history
