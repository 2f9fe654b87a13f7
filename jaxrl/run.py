"""A run as a library call: set up the env and algorithm once, restore, shard, compile, train
with callbacks between chunks, evaluate, and write the run folder and its summary.

    from jaxrl.flags import parse_args
    from jaxrl.run import train
    run, algo_cfg, _ = parse_args(["--algo", "ppo", "--env", "CartPole-v1", "--num-seeds", "4"])
    summary = train(run, algo_cfg, out_dir="runs/ppo")   # summary["eval_return_per_seed"] ...

`python -m jaxrl.train` is this module behind a command line; `python -m jaxrl.evaluate` and the
benchmarks call it too.
"""

from __future__ import annotations

import datetime
import dataclasses
import json
import os
import time

from envs.core import BatchEnv
from jaxrl.config import ConfigError, RunConfig, algo_module, make_env

# The PRNG seed offsets of the final evaluation's episodes and of --keep-best-episodes' per-chunk
# episodes (folded with the chunk index): the choice never plays a test episode.
EVAL_KEY_OFFSET = 1_000_003
SELECT_KEY_OFFSET = 2_000_003


def evaluation_key(seed: int):
    """The key of a run's final evaluation (`--seed seed`): its seeds' episodes are
    `episodes.seed_keys(evaluation_key(seed), num_seeds)`."""
    import jax

    return jax.random.key(seed + EVAL_KEY_OFFSET)


def resolved_config(run: RunConfig, algo_cfg) -> dict:
    d = dataclasses.asdict(run)
    d["algo_config"] = dataclasses.asdict(algo_cfg)
    return d


def write_config(out_dir: str, run: RunConfig, algo_cfg) -> None:
    """config.json, written whole or not at all: what `--config`, `--resume` and
    `python -m jaxrl.evaluate` read back."""
    os.makedirs(out_dir, exist_ok=True)
    tmp = os.path.join(out_dir, "config.json.tmp")
    with open(tmp, "w") as f:
        json.dump(resolved_config(run, algo_cfg), f, indent=2)
    os.replace(tmp, os.path.join(out_dir, "config.json"))


def prepare_out_dir(run: RunConfig) -> str:
    out = run.out or os.path.join(
        "runs", f"{run.env.replace('/', '-').replace(':', '-')}_{run.algo}_"
                f"{datetime.datetime.now():%Y%m%d-%H%M%S}"
    )
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError(f"--out {out} is a file, not a folder; choose another --out")
    if os.path.exists(os.path.join(out, "config.json")):
        from jaxrl import checkpoint

        if not checkpoint.list_checkpoints(os.path.join(out, "checkpoints")):
            raise ConfigError(f"{out} holds a run that stopped before its first checkpoint: "
                              f"--resume {out} starts it again, or choose another --out")
        raise ConfigError(f"{out} already holds a run; choose another --out")
    check_writable(out)
    return out


def check_writable(path: str) -> None:
    """A ConfigError, in one line, where `path` (a folder or file to be made, with any missing
    folders above it) cannot be written: under a file, on a kernel filesystem, or refused by
    the system (a read-only mount, a full disk), found by writing a probe file."""
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise ConfigError(f"cannot write to {path}: {probe} is a file")
    real = os.path.realpath(probe)
    if any(real == v or real.startswith(v + "/") for v in VIRTUAL_FILESYSTEMS):
        raise ConfigError(f"cannot write to {path}: {real} is on a virtual filesystem")
    try:  # what os.access cannot see: a read-only mount, a full or virtual filesystem
        import tempfile

        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".jaxrl-probe-")
        os.close(fd)
        os.remove(tmp)
    except OSError as e:
        raise ConfigError(f"cannot write to {path}: {probe}: {e.strerror or e}") from None


# Kernel filesystems where files are not data: a run folder there cannot work.
VIRTUAL_FILESYSTEMS = ("/proc", "/sys", "/dev")


class Interrupted(RuntimeError):
    """The run stopped at a chunk boundary because a signal asked it to (SIGINT, SIGTERM); its
    checkpoint is written. `chunk` chunks of `num_chunks` are done."""

    def __init__(self, chunk: int, num_chunks: int, out_dir: str | None, signum: int):
        self.chunk, self.num_chunks, self.out_dir, self.signum = chunk, num_chunks, out_dir, signum
        resume = f"; continue with: python -m jaxrl.train --resume {out_dir}" if out_dir else ""
        super().__init__(f"interrupted at chunk {chunk} of {num_chunks}{resume}")


class StopOnSignal:
    """While active: SIGINT or SIGTERM asks the run to stop after the chunk in flight (its
    checkpoint is then written); a second SIGINT stops at once (KeyboardInterrupt). Call it:
    whether a stop was asked. Outside the main thread it does nothing."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self):
        self.signum = None
        self._old = {}

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name)
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        import signal

        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum
        _warn("stopping after the chunk in flight, then writing its checkpoint (Ctrl-C again "
              "to stop at once)")

    def __call__(self) -> bool:
        return self.signum is not None

    def __exit__(self, *exc):
        import signal

        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        return False


def compile_cache_dir() -> str:
    """The per-user folder of compiled programs: $JAXRL_CACHE_DIR, else
    $XDG_CACHE_HOME/jaxrl/xla, else ~/.cache/jaxrl/xla."""
    if os.environ.get("JAXRL_CACHE_DIR"):
        return os.environ["JAXRL_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxrl", "xla")


def _cpu_only() -> bool:
    """Whether this process can only run on the CPU: JAX_PLATFORMS says "cpu", or no jax
    plugin (CUDA, ROCm, TPU) is installed. Found without starting a backend."""
    platforms = os.environ.get("JAX_PLATFORMS", "")
    if platforms:
        return platforms.strip().lower() == "cpu"
    import importlib.metadata
    import importlib.util

    if importlib.metadata.entry_points(group="jax_plugins"):
        return False
    try:
        return importlib.util.find_spec("jax_plugins") is None and \
            importlib.util.find_spec("libtpu") is None
    except (ImportError, ValueError):
        return False


def enable_compile_cache(directory: str | None = None) -> str | None:
    """JAX's persistent compilation cache in `directory` (default `compile_cache_dir()`): a
    program compiled once (for at least a second) is loaded by every later run that builds the
    same one, instead of compiled again; the same executable, so the same results. Returns the
    folder, or None where it is turned off ($JAXRL_NO_COMPILE_CACHE=1) or cannot be made."""
    import jax

    if os.environ.get("JAXRL_NO_COMPILE_CACHE") == "1":
        return None
    if directory is None and jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir  # the user's own (JAX_COMPILATION_CACHE_DIR)
    directory = directory or compile_cache_dir()
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError:
        return None
    if "JAX_LOGGING_LEVEL" not in os.environ:
        # A cache hit on the CPU logs C++ lines per program that say nothing to a user of the
        # CLI, which is what calls this: a warning ("Assume version compatibility") on some
        # jaxlibs, on others an error-level page comparing the compile machine's features with
        # the host's, which on the same machine differ only in LLVM tuning flags
        # (+prefer-no-gather). In a process that can only run on the CPU, C++ logging is kept
        # to fatal messages; jax's Python loggers stay at ERROR either way.
        cpu_only = _cpu_only()
        jax.config.update("jax_logging_level", "CRITICAL" if cpu_only else "ERROR")
        if cpu_only:
            import logging

            for name in ("jax", "jaxlib"):
                logging.getLogger(name).setLevel(logging.ERROR)
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return directory


class DoesNotFit(RuntimeError):
    """A run that needs more memory than the device has; the message gives both figures."""


def tree_bytes(shapes) -> int:
    """The size in bytes of a pytree of arrays or shapes (`jax.ShapeDtypeStruct`s)."""
    import jax
    import numpy as np

    total = 0
    for x in jax.tree.leaves(shapes):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            total += 8 * int(np.prod(x.shape))  # a key's data: two uint32
        else:
            total += int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize
    return total


def program_bytes(compiled) -> int | None:
    """What a compiled program allocates beyond its arguments (which are in memory already):
    its outputs, less those that reuse a donated argument, and its temporaries, where XLA
    says."""
    try:
        m = compiled.memory_analysis()
    except Exception:  # not every backend or jax version reports it
        return None
    if m is None:
        return None
    return int(m.output_size_in_bytes + m.temp_size_in_bytes - m.alias_size_in_bytes)


def free_bytes() -> int | None:
    """The first device's free memory: a GPU's unused limit, the host's available memory for a
    CPU (JAXRL_FAKE_FREE_MEMORY fakes it, for tests); None where unknown."""
    import jax

    fake = os.environ.get("JAXRL_FAKE_FREE_MEMORY")
    if fake:
        return int(fake)
    device = jax.local_devices()[0]
    if device.platform != "cpu":
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0))
        return None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_fits(need: int | None, what: str) -> None:
    free = free_bytes()
    if need is not None and free is not None and need > free:
        raise DoesNotFit(f"{what} needs {need / 2**30:.2f} GiB, the device has "
                         f"{free / 2**30:.2f} GiB free; use fewer envs, seeds or a smaller "
                         "replay buffer")


def _warn(line: str) -> None:
    """One line to stderr, from process 0 (every process sees the same files)."""
    import sys

    import jax

    if jax.process_index() == 0:
        print(f"jaxrl: {line}", file=sys.stderr, flush=True)


class TrainingDiverged(RuntimeError):
    """A non-finite metric or parameter; the message names the chunk and what went bad."""


def non_finite_guard(algo, ckpt_dir):
    """A chunk callback that stops the run at the first non-finite metric or parameter."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxrl import checkpoint

    all_finite = jax.jit(lambda p: jnp.all(jnp.stack(
        [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(p)])))

    def check(info, states):
        bad = None
        for name, value in sorted(info.metrics.items()):
            if name in ("episode_return", "episode_length"):
                continue  # NaN there only means no episode ended in the chunk
            v = np.asarray(value, np.float64)
            if not np.all(np.isfinite(v)):
                bad = f"metric {name} is {v[~np.isfinite(v)][0]} (seed {int(np.argmax(~np.isfinite(v)))})"
                break
        if bad is None and not bool(all_finite(jax.vmap(algo.policy_params)(states))):
            bad = "the parameters are not finite"
        if bad:
            saved = checkpoint.list_checkpoints(ckpt_dir) if ckpt_dir else []
            last = f"; the last good checkpoint is {saved[-1]}" if saved else ""
            raise TrainingDiverged(f"chunk {info.index}: {bad}; training stopped{last}")

    return check


def setup(run: RunConfig, algo_cfg):
    """The env, algorithm, trainer and hyper-parameter grid a run config describes (shared by
    training and `jaxrl.evaluate`, so a checkpoint restores into exactly the same structure)."""
    import types

    from jaxrl import loop

    env, env_params = make_env(run, getattr(algo_cfg, "num_envs", None))
    algo = algo_module(run.algo).make(env, env_params, algo_cfg, total_steps=run.total_steps)
    wanted_chunk = run.chunk_updates or max(1, run.total_steps // algo.steps_per_update // 20)
    updates_per_chunk, num_chunks = loop.plan_chunks(
        algo.steps_per_update, run.total_steps, wanted_chunk
    )
    space = schedule = None
    if run.pbt:  # a population per seed, spread over the searched ranges
        from jaxrl import pbt

        space = pbt.search_space(algo_cfg, run.pbt_fields, run.pbt_ranges)
        members = pbt.initial_members(space, run.pbt, run.seed)
        hp = loop.member_hparams(algo_cfg, members, run.num_seeds)
    elif run.pbt_schedule:  # every run starts with the schedule's first values
        from jaxrl import pbt

        schedule = pbt.Schedule.load(run.pbt_schedule)
        members = [{}]
        hp = loop.member_hparams(algo_cfg, [schedule.initial()], run.num_seeds)
    else:
        hp, members = loop.sweep_hparams(algo_cfg, run.sweep, run.num_seeds)
    num_runs = len(members) * run.num_seeds
    trainer = loop.make_train(algo, num_runs, updates_per_chunk, unroll=run.scan_unroll)
    return types.SimpleNamespace(env=env, env_params=env_params, algo=algo, trainer=trainer, hp=hp,
                                 members=members, num_runs=num_runs, num_chunks=num_chunks,
                                 updates_per_chunk=updates_per_chunk, pbt_space=space,
                                 schedule=schedule)


def restore_states(path: str, fresh, env):
    """The states saved at `path`, restored into the structure of `fresh` (a new init). A
    batch-level env's saved state is dead (its emulators lived in the process that saved it),
    so such a run plays on from `fresh`'s games."""
    from jaxrl import checkpoint

    return _live_env(checkpoint.restore(path, fresh), fresh, env)


def restore_latest_states(directory: str, fresh, env, report=None):
    """(path, states) of the newest usable checkpoint in `directory` (`checkpoint.
    restore_latest`: newer unusable ones are skipped, each told to `report(line)`), or None
    where there is none; a CheckpointError where none of them can be used."""
    from jaxrl import checkpoint

    found = checkpoint.restore_latest(directory, fresh, report)
    return None if found is None else (found[0], _live_env(found[1], fresh, env))


def _live_env(states, fresh, env):
    return states.replace(env=fresh.env) if isinstance(env, BatchEnv) else states


def evaluate_states(run: RunConfig, algo, env, env_params, states, key, greedy: bool = True):
    """The end-of-run evaluation of the batched agent `states`: `evaluate_policy` of its policy
    params."""
    import jax

    return evaluate_policy(run, algo, env, env_params, jax.vmap(algo.policy_params)(states), key,
                           greedy)


def evaluate_policy(run: RunConfig, algo, env, env_params, params, key, greedy: bool = True):
    """EpisodeResult [seeds, episodes] of the policy params `params` [seeds, ...]: greedy
    episodes of a JAX env (`greedy=False`: the agent acts as in training, e.g. a policy's
    sampled actions); for a batch-level env, one episode in each of a fresh pool of
    `eval_episodes` envs, played at the env's `eval_epsilon` (Atari: 0.05, the Nature DQN's
    protocol; `eval_epsilon` in the summary says which)."""
    import jax

    from jaxrl import episodes

    if not isinstance(env, BatchEnv):
        return episodes.evaluate_params(algo, env, env_params, params, key, run.eval_episodes,
                                        greedy)
    eval_env, _ = make_env(run, run.eval_episodes)
    try:
        result = episodes.run_batch_env_episodes(eval_env, algo.act,
                                                 jax.tree.map(lambda x: x[0], params), key,
                                                 int(env_params.max_steps_in_episode),
                                                 eval_env.eval_epsilon)
    finally:
        eval_env.close()
    return jax.tree.map(lambda x: x[None], result)


def train(run: RunConfig, algo_cfg, quiet: bool = True, out_dir: str | None = None,
          resume: bool = False, tensorboard: bool = False, callbacks=(),
          handle_signals: bool = False) -> dict:
    """Train `run.num_seeds` seeds, evaluate greedily, write the run folder if `out_dir`.

    With `resume`, continue from the newest checkpoint in `out_dir/checkpoints` (if any).
    `callbacks`: more chunk callbacks, `cb(info: jaxrl.loop.ChunkInfo, states)`, called after
    the run's own (a logger of the caller's; one that raises stops the run).
    `handle_signals`: SIGINT / SIGTERM stop the run after the chunk in flight, write its
    checkpoint and raise `Interrupted` (the CLI's Ctrl-C); a second SIGINT stops at once.

    Returns a summary dict (also written as summary.json) with the final states under "states"
    and, with `run.keep_best`, the best policies' params under "best_policy_params".
    """
    import jax
    import numpy as np

    from jaxrl import checkpoint, loop, plots, sharding
    from jaxrl import episodes
    from jaxrl.logging import (
        ChunkLengthNote,
        CSVLogger,
        Progress,
        TensorBoardLogger,
        TrainingSuccess,
        read_metrics,
        truncate_metrics,
    )

    s = setup(run, algo_cfg)
    env, env_params, algo, trainer, hp, members = s.env, s.env_params, s.algo, s.trainer, s.hp, \
        s.members
    num_runs, num_chunks, updates_per_chunk = s.num_runs, s.num_chunks, s.updates_per_chunk
    steps_per_seed = num_chunks * trainer.steps_per_chunk
    if not quiet:
        grid = f" x {len(members)} sweep members" if run.sweep else ""
        print(f"jaxrl: {run.algo} on {run.env}, {run.num_seeds} seed(s){grid} x {steps_per_seed:,} "
              f"env steps, {num_chunks} chunks of {updates_per_chunk} updates"
              + (f" -> {out_dir}" if out_dir else ""), flush=True)

    main_process = jax.process_index() == 0  # writes the run folder; every process trains
    quiet = quiet or not main_process
    t0 = time.perf_counter()
    # The init traced once: its output shapes say, before anything is allocated, whether the
    # state fits (one line, not an XLA traceback), and its compiled form makes the state.
    init_args = trainer.init_args(jax.random.key(run.seed), hp, run.num_seeds)
    init_program = trainer.init_batch.lower(*init_args)
    shapes = getattr(init_program, "out_info", None)
    if shapes is None:  # a jax without Lowered.out_info: the shapes from a trace of their own
        shapes = jax.eval_shape(trainer.init_batch, *init_args)
    check_fits(tree_bytes(shapes), "the training state")
    states = init_program.compile()(*init_args)
    start_chunk = 0
    ckpt_dir = os.path.join(out_dir, "checkpoints") if out_dir else None
    population = None
    if run.pbt:
        from jaxrl import pbt

        scorer = None
        if run.pbt_eval_episodes:
            member_scorer = selection_scorer(run, algo, env, env_params, run.pbt_eval_episodes,
                                             populations=run.num_seeds)

            def scorer(chunk, states):  # every member's mean greedy return
                params = sharding.policy_params_on_host(algo, states)
                return member_scorer(chunk, params)[:, 1]
        population = pbt.PBT(s.pbt_space, run.pbt, run.num_seeds, hp, run.pbt_interval,
                             run.pbt_fraction, run.pbt_perturb, run.pbt_resample, run.seed,
                             out_dir if main_process else None, scorer)
    if resume and ckpt_dir:
        found = restore_latest_states(ckpt_dir, states, env, report=_warn)
        if found is None:
            _warn(f"no checkpoint in {ckpt_dir}: starting from chunk 0")
        else:
            latest, states = found
            start_chunk = checkpoint.chunk_of(latest) + 1
            if population is not None:
                population.restore(ckpt_dir, start_chunk - 1)
            if not quiet:
                print(f"resuming from {latest} (chunk {start_chunk} of {num_chunks})",
                      flush=True)
    mesh = sharding.make_mesh(run.devices)
    if mesh.devices.size > 1:
        shardings = sharding.state_shardings(states, mesh, num_runs,
                                             getattr(algo_cfg, "num_envs", None))
        states = sharding.shard(states, shardings)
        trainer = loop.make_train(algo, num_runs, updates_per_chunk, state_sharding=shardings,
                                  unroll=run.scan_unroll)
    if ckpt_dir and main_process:  # before any compute: a full disk is a clear error
        checkpoint.check_space(ckpt_dir, states, run.keep_checkpoints)
    kept = None
    metrics_csv = os.path.join(out_dir, "metrics.csv") if out_dir else None
    if out_dir and main_process:  # rows after the checkpoint (a crash) are replayed, not doubled
        if not os.path.exists(os.path.join(out_dir, "config.json")):  # a script's run folder
            write_config(out_dir, run, algo_cfg)
        truncate_metrics(metrics_csv, start_chunk)
    if out_dir and start_chunk and os.path.exists(metrics_csv):
        kept = read_metrics(metrics_csv)
    if not quiet:
        print("compiling the training program ...", end=" ", flush=True)
    compile_s = trainer.compile(states)
    if not quiet:
        print(f"done in {compile_s:.1f} s", flush=True)
    check_fits(program_bytes(trainer.chunk), "the training program (its outputs and "
               "temporaries, beyond the state)")
    t_run = time.perf_counter()
    has_rule = episodes.success_rule(env, env_params) is not None
    training_success = TrainingSuccess(num_runs, has_rule, resume_from=kept)
    # The non-finite guard first: nothing bad is logged or saved. Then the success report, which
    # turns the raw episode-order metrics into columns for the loggers.
    extra_callbacks, callbacks = list(callbacks), [non_finite_guard(algo, ckpt_dir),
                                                   training_success]
    csv_logger = CSVLogger(metrics_csv) if out_dir and main_process else None
    if csv_logger:
        callbacks.append(csv_logger)
    every = run.checkpoint_every

    def periodic(index):  # chunks whose checkpoint is written inside the loop
        return bool(every) and (index + 1) % every == 0

    def save(index, states):  # PBT's host state first: every checkpoint has its own
        if population is not None and main_process:
            population.save(ckpt_dir, index)
        checkpoint.save(ckpt_dir, index, states, keep=run.keep_checkpoints)
        if population is not None and main_process:
            population.prune(ckpt_dir, [checkpoint.chunk_of(p)
                                        for p in checkpoint.list_checkpoints(ckpt_dir)])

    # After the callbacks, which see the chunk's own states: PBT's exploit or the replayed
    # schedule, then the checkpoint of the states the next chunk starts from.
    transforms = [t for t in (population, s.schedule) if t is not None]
    if out_dir:  # every process: the checkpoint's gather is collective

        def save_checkpoint(info, states):
            if periodic(info.index):
                save(info.index, states)
            return states

        transforms.append(save_checkpoint)
    best = None
    if run.keep_best:
        from jaxrl.best import FILE, BestPolicy

        scorer = selection_scorer(run, algo, env, env_params) if run.keep_best_episodes \
            else None
        best = BestPolicy(algo, has_rule, jax.vmap(algo.policy_params)(states),
                          os.path.join(out_dir, FILE) if out_dir else None,
                          trainer.steps_per_chunk, scorer,
                          f"{run.keep_best_episodes} greedy episodes per chunk" if scorer
                          else "training episodes")
        callbacks.append(best)
    progress = Progress(steps_per_seed, num_runs, quiet, desc=f"{run.algo} {run.env}")
    callbacks.append(progress)
    # A warning, not progress: --quiet keeps it (only the other processes of a run stay silent).
    callbacks.append(ChunkLengthNote(run.time_limit, updates_per_chunk, not main_process,
                                     resumed=start_chunk > 0))
    tb = TensorBoardLogger(os.path.join(out_dir, "tensorboard")) \
        if tensorboard and out_dir and main_process else None
    if tb:
        callbacks.append(tb)
    callbacks += extra_callbacks
    import contextlib

    stopper = StopOnSignal() if handle_signals else None
    try:
        with stopper or contextlib.nullcontext():
            states, history = loop.run(trainer, states, num_chunks, callbacks,
                                       start_chunk=start_chunk, start_time=t0,
                                       time_limit=run.time_limit or None, stop=stopper,
                                       transforms=transforms)
            jax.block_until_ready(states)
    finally:
        progress.close()
        if csv_logger:
            csv_logger.close()
        if tb:
            tb.close()
    train_s = time.perf_counter() - t0
    run_s = time.perf_counter() - t_run
    chunks_run = len(history)
    stopped_early = start_chunk + chunks_run < num_chunks  # the time limit
    last_chunk = start_chunk + chunks_run - 1
    # The last chunk's checkpoint, outside the timing (a large replay buffer takes seconds).
    # One that cannot be written (a full disk) loses no training: the states are evaluated and
    # reported all the same, and the summary says which checkpoint is missing.
    checkpoint_error = None
    if out_dir and chunks_run and not periodic(last_chunk):
        try:
            save(last_chunk, states)
        except checkpoint.CheckpointWriteError as e:
            checkpoint_error = str(e)
            import sys

            print(f"jaxrl: {e}; the trained states are evaluated all the same, but --resume "
                  f"would continue from the checkpoint before", file=sys.stderr)
    if stopper and stopper() and stopped_early:
        raise Interrupted(last_chunk + 1, num_chunks, out_dir, stopper.signum)
    steps_per_seed = (start_chunk + chunks_run) * trainer.steps_per_chunk

    eval_key = evaluation_key(run.seed)
    result = evaluate_states(run, algo, env, env_params, states, eval_key)
    result = jax.tree.map(sharding.to_host, result)  # gathered over processes
    returns = np.asarray(result.returns)  # [seeds, episodes]
    summary = {
        "algo": run.algo,
        "env": run.env,
        "num_seeds": run.num_seeds,
        "num_runs": num_runs,
        "env_steps_per_seed": steps_per_seed,
        "train_seconds": round(train_s, 3),
        "compile_seconds": round(compile_s, 3),
        "stopped_by_time_limit": stopped_early,
        "steps_per_second": round(chunks_run * trainer.steps_per_chunk
                                  * num_runs / max(run_s, 1e-9)),
        "resumed_at_chunk": start_chunk,
        "compiles": trainer.traces,
        "eval_episodes_per_seed": run.eval_episodes,
        "eval_epsilon": getattr(env, "eval_epsilon", 0.0),
        **eval_numbers(env, result, env_params),
        # Greedy episodes that ran to the episode limit (a lander that hovers, a CartPole that
        # balances): neither ended by the env nor a success unless the env says so.
        "eval_time_limit_rate_per_seed": [
            round(float(x), 4) for x in (~np.asarray(result.terminated, bool)).mean(axis=1)],
        **training_success.summary(),
    }
    if checkpoint_error:
        summary["checkpoint_error"] = checkpoint_error
    summary["best_policy"], best_params = best_policy_summary(
        run, algo, env, env_params, states, best, eval_key) if best else (None, None)
    if run.sweep:
        per_run = returns.mean(axis=1).reshape(len(members), run.num_seeds)
        summary["sweep"] = [
            {**m, "eval_return_mean": round(float(r.mean()), 3),
             "eval_return_min": round(float(r.min()), 3), "eval_return_max": round(float(r.max()), 3)}
            for m, r in zip(members, per_run)
        ]
    if population is not None:
        summary["pbt"] = pbt_summary(run, population, s.members, returns, out_dir, main_process)
    if out_dir and run.sweep and main_process:
        import csv

        with open(os.path.join(out_dir, "sweep.csv"), "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(summary["sweep"][0]))
            writer.writeheader()
            writer.writerows(summary["sweep"])
        plots.sweep_curves(read_metrics(os.path.join(out_dir, "metrics.csv")), members,
                           run.num_seeds, os.path.join(out_dir, "sweep.png"),
                           title=f"{run.algo} on {run.env}")
    if out_dir and main_process:
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(summary, f, indent=2)
        plots.learning_curve(read_metrics(os.path.join(out_dir, "metrics.csv")),
                             os.path.join(out_dir, "learning_curve.png"),
                             title=f"{run.algo} on {run.env}")
    summary["states"] = states
    summary["history"] = history
    summary["best_policy_params"] = best_params
    return summary


def pbt_summary(run: RunConfig, population, initial_members, returns, out_dir, main_process):
    """What a PBT run found: per seed, the best member (by its training episodes since the
    last exploit, or its --pbt-eval-episodes score after the last chunk; not by the evaluation
    reported), its greedy evaluation, final
    hyper-parameters and schedule; with `out_dir`, pbt_schedule.json (seed 0's best member's
    schedule, which `--pbt-schedule` replays), pbt_best_config.json (a config that replays it)
    and pbt.png."""
    import numpy as np

    from jaxrl import pbt, plots

    initial = [initial_members[r // run.num_seeds] for r in range(len(population.hp))]
    best = population.best_runs()
    per_run = returns.mean(axis=1)
    out = {
        "members_per_seed": run.pbt, "interval_chunks": run.pbt_interval,
        "scored_by": (f"{run.pbt_eval_episodes} greedy episodes per member"
                      if run.pbt_eval_episodes else "training episodes"),
        "searched": [dataclasses.asdict(sp) for sp in population.space],
        "exploits": len({row["chunk"] for row in population.rows}),
        "best_run_per_seed": best,
        "best_member_eval_return_per_seed": [round(float(per_run[r]), 3) for r in best],
        "best_member_hp_per_seed": [{sp.name: population.hp[r][sp.name]
                                     for sp in population.space} for r in best],
        "best_member_schedule_per_seed": [population.schedule(r, initial) for r in best],
        "population_eval_return_median": round(float(np.median(per_run)), 3),
        "note": "a PBT population's members are not independent seeds: the best member is "
                "picked from the population; its schedule replays on fresh seeds with "
                "--pbt-schedule",
    }
    if out["exploits"] == 0 and main_process:
        _warn(f"--pbt {run.pbt}: the run ended before its first exploit (every "
              f"{run.pbt_interval} chunks): its best member is the best of {run.pbt} members "
              "trained apart, not a PBT search; a smaller --chunk-updates or --pbt-interval "
              "gives the population exploits")
    if out_dir and main_process:
        schedule = out["best_member_schedule_per_seed"][0]
        with open(os.path.join(out_dir, pbt.SCHEDULE_FILE), "w") as f:
            json.dump({"run": best[0], "schedule": schedule}, f, indent=2)
        replay = dataclasses.replace(run, pbt=0, pbt_eval_episodes=0, out=None,
                                     pbt_schedule=os.path.join(out_dir, pbt.SCHEDULE_FILE))
        with open(os.path.join(out_dir, "config.json")) as f:
            algo_config = json.load(f)["algo_config"]
        with open(os.path.join(out_dir, "pbt_best_config.json"), "w") as f:
            json.dump({**dataclasses.asdict(replay), "algo_config": algo_config}, f, indent=2)
        population.write_csv()
        plots.pbt_lineage(population.rows, population.space, initial, best,
                          os.path.join(out_dir, "pbt.png"), title=f"PBT: {run.algo} on {run.env}")
    return out


def selection_key(run: RunConfig, chunk: int):
    """The key of chunk `chunk`'s --keep-best-episodes episodes."""
    import jax

    return jax.random.fold_in(jax.random.key(run.seed + SELECT_KEY_OFFSET), chunk)


def selection_scorer(run: RunConfig, algo, env, env_params, num_episodes: int | None = None,
                     populations: int | None = None):
    """`scorer(chunk, params) -> [S, 2]` for `jaxrl.best.BestPolicy` (and PBT's ranking): the
    success rate and mean return of `num_episodes` (default `run.keep_best_episodes`) greedy
    episodes per seed of policy params [S, ...], on chunk `chunk`'s own keys
    (`selection_key`); the final evaluation's code path, compiled once for every chunk. With
    `populations` (PBT), a population's members play the same episodes (`evaluate_params`)."""
    import jax

    from jaxrl import episodes
    from jaxrl.best import episode_scores

    def scorer(chunk, params):
        result = jax.device_get(episodes.evaluate_params(
            algo, env, env_params, params, selection_key(run, chunk),
            num_episodes or run.keep_best_episodes, populations=populations))
        return episode_scores(episodes.success(env, result, env_params), result.returns)

    return scorer


def best_policy_summary(run: RunConfig, algo, env, env_params, states, best, key):
    """(summary, params [S, ...]) of each seed's best policy (`jaxrl.best`), evaluated on `key`
    (the final evaluation's: the same episodes' randomness): a seed without a scored chunk plays
    its final policy."""
    import jax

    from jaxrl import sharding
    from jaxrl.best import or_final

    final = sharding.policy_params_on_host(algo, states)
    params = or_final(best.params, best.chunks, final)
    result = jax.tree.map(sharding.to_host,
                          evaluate_policy(run, algo, env, env_params, params, key))
    return {**best.extra(), **eval_numbers(env, result, env_params)}, params


def eval_numbers(env, result, env_params) -> dict:
    """The evaluation's summary.json numbers from a host EpisodeResult [seeds, episodes]: mean
    return, per seed return and success rate, and how the episodes ended, for envs that name
    their endings (the landers: landed, crashed, asleep off the flag, time limit)."""
    import numpy as np

    from jaxrl import episodes

    returns = np.asarray(result.returns)
    success = episodes.success(env, result, env_params)
    return {
        "eval_return_mean": float(returns.mean()),
        "eval_return_per_seed": [round(float(x), 3) for x in returns.mean(axis=1)],
        "eval_success_rate_per_seed": None if success is None
        else [round(float(x), 4) for x in np.asarray(success).mean(axis=1)],
        "eval_endings_per_seed": episodes.ending_rates(env, result, env_params),
    }


