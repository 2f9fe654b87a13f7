"""Command line: `python -m jaxrl.train [--algo A] [--env E] [flags]`.

With no arguments it trains the embedded default, PPO on CartPole-v1 (the fastest of our
algorithms on that task on a laptop CPU), evaluates it greedily and writes a run folder:

    runs/<env>_<algo>_<time>/config.json        the resolved config (--config re-runs it)
                             metrics.csv        one row per seed per chunk
                             learning_curve.png mean and min-max band over seeds
                             summary.json       final evaluation per seed

Every algorithm hyper-parameter is a flag; `--algo NAME --help` lists that algorithm's.
Bad input is a one-line error, exit code 2, and nothing is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import sys
import time

from jaxrl.config import (
    ALGORITHMS,
    DEFAULT_ALGO,
    DEFAULT_TOTAL_STEPS,
    ConfigError,
    RunConfig,
    algo_config_class,
    algo_module,
    make_env,
    preset,
    validate,
)

RUN_FLAGS = {
    "algo": (str, f"algorithm: {', '.join(ALGORITHMS)}"),
    "env": (str, "environment id (see --list-envs)"),
    "num_seeds": (int, "independent seeds trained together in one jitted program"),
    "total_steps": (int, "env steps per seed (default: the tuned preset for algo x env)"),
    "seed": (int, "base random seed; seed i of a run uses fold_in(seed, i)"),
    "chunk_updates": (int, "updates per jitted chunk between host logging (0: ~20 chunks)"),
    "scan_unroll": (int, "updates per iteration of the chunk's loop: > 1 unrolls lax.scan, "
                         "fewer loop iterations (and kernel launches on a GPU) for a longer "
                         "compile"),
    "eval_episodes": (int, "greedy evaluation episodes per seed at the end"),
    "checkpoint_every": (int, "chunks between checkpoints of the full training state "
                              "(one is always written after the last chunk; 0: only then)"),
    "keep_checkpoints": (int, "how many of the newest checkpoints to keep"),
    "devices": (str, "'all' or N: shard the seeds (or one seed's envs) over that many devices "
                     "with jax.sharding"),
    "time_limit": (float, "stop after the chunk that ends past this many seconds of "
                          "wall-clock, compile included, then evaluate (0: no limit)"),
    "keep_best_episodes": (int, "with N > 0, --keep-best scores each chunk's policy by N "
                                "greedy episodes of its own (keys of their own per chunk, never "
                                "the final evaluation's) instead of the chunk's training "
                                "episodes; implies --keep-best"),
    "out": (str, "run folder (default runs/<env>_<algo>_<time>)"),
}
# Several processes (hosts): jax.distributed; also read from JAX_COORDINATOR_ADDRESS,
# JAX_NUM_PROCESSES and JAX_PROCESS_ID.
DISTRIBUTED_FLAGS = ("--coordinator", "--num-processes", "--process-id")

# The PRNG seed offsets of the final evaluation's episodes and of --keep-best-episodes' per-chunk
# episodes (folded with the chunk index): the choice never plays a test episode.
EVAL_KEY_OFFSET = 1_000_003
SELECT_KEY_OFFSET = 2_000_003


def _parse_value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def _tuple_of_ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.replace(" ", "").split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        raise ConfigError(message)


def build_parser(algo: str) -> argparse.ArgumentParser:
    cfg_cls = algo_config_class(algo)
    p = _Parser(
        prog="python -m jaxrl.train",
        description="Train a jaxrl agent on a JAX environment, vmapped over seeds. With no "
        "arguments: PPO on CartPole-v1, then a greedy evaluation and a run folder with "
        "config.json, metrics.csv, learning_curve.png and summary.json.",
        epilog="Algorithms: " + "; ".join(f"{k} ({v[3]})" for k, v in ALGORITHMS.items())
        + ". Use --algo NAME --help for that algorithm's hyper-parameters.",
        argument_default=argparse.SUPPRESS,
    )
    run = p.add_argument_group("run")
    defaults = RunConfig()
    for name, (typ, help_) in RUN_FLAGS.items():
        default = getattr(defaults, name)
        suffix = "" if default is None else f" (default: {default})"
        run.add_argument("--" + name.replace("_", "-"), type=typ, help=help_ + suffix)
    run.add_argument("--sweep", action="append", metavar="NAME=V1,V2,...",
                     help="train a grid over float hyper-parameters in one jitted program, "
                     "e.g. --sweep lr=1e-3,3e-4 --sweep gamma=0.99,0.995 (repeatable); "
                     "writes sweep.csv and sweep.png")
    run.add_argument("--env-param", action="append", metavar="NAME=VALUE",
                     help="override an env param, e.g. --env-param gravity=9.81 (repeatable)")
    run.add_argument("--config", help="JSON or YAML file of a run (e.g. a run folder's "
                     "config.json); flags override its values")
    run.add_argument("--tensorboard", action="store_true",
                     help="also write TensorBoard event files to RUN_DIR/tensorboard "
                     "(needs tensorboardX: pip install tensorboardX)")
    run.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its "
                     "last checkpoint to its original budget (other flags: --quiet, --devices, "
                     "--time-limit for this session)")
    run.add_argument("--keep-best", action="store_true",
                     help="also keep each seed's best policy so far, by the success rate and "
                     "then the mean return of each chunk's training episodes (or, with "
                     "--keep-best-episodes N, of N greedy episodes of each chunk's policy), in "
                     "RUN_DIR/best_policy.msgpack, and evaluate it at the end as well "
                     "(summary.json's best_policy; python -m jaxrl.evaluate RUN_DIR --best)")
    run.add_argument("--quiet", action="store_true", help="no progress bar, only the summary")
    run.add_argument("--coordinator", metavar="HOST:PORT", help="multi-host: the address of "
                     "process 0, for jax.distributed (or JAX_COORDINATOR_ADDRESS)")
    run.add_argument("--num-processes", type=int, help="multi-host: how many processes")
    run.add_argument("--process-id", type=int, help="multi-host: this process's index")
    run.add_argument("--list-envs", action="store_true", help="print the env ids and exit")
    hp = p.add_argument_group(f"{algo} hyper-parameters")
    for f in dataclasses.fields(cfg_cls):
        flag = "--" + f.name.replace("_", "-")
        help_ = f"{f.metadata.get('help', '')} (default: {f.default})"
        if f.type in ("bool", bool):
            hp.add_argument(flag, action=argparse.BooleanOptionalAction, help=help_)
        elif isinstance(f.default, tuple):
            hp.add_argument(flag, type=_tuple_of_ints, help=help_ + "; comma-separated")
        else:
            typ = {"int": int, "float": float, "str": str}.get(f.type, type(f.default))
            hp.add_argument(flag, type=typ, help=help_)
    return p


def parse_args(argv: list[str]) -> tuple[RunConfig, object, dict]:
    """argv -> (RunConfig, algo config, extra {quiet, list_envs}). Raises ConfigError."""
    pre = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS)
    pre.add_argument("--algo")
    pre.add_argument("--config")
    pre.add_argument("--resume")
    known, _ = pre.parse_known_args(argv)
    file_values: dict = {}
    resume = getattr(known, "resume", None)
    if resume:
        allowed = ("--resume", "--quiet", "--devices", "--time-limit", *DISTRIBUTED_FLAGS)
        others = [a for a in argv if a.startswith("--") and a.split("=")[0] not in allowed]
        if others:
            raise ConfigError(f"--resume takes no other flags than --quiet, --devices, "
                              f"--time-limit and the multi-host ones, got {others[0]}")
        if not os.path.isfile(os.path.join(resume, "config.json")):
            raise ConfigError(f"--resume {resume}: no config.json there, so no run to resume")
        known.config = os.path.join(resume, "config.json")
    if getattr(known, "config", None):
        try:
            with open(known.config) as f:
                if known.config.endswith((".yaml", ".yml")):
                    import yaml

                    file_values = yaml.safe_load(f)
                else:
                    file_values = json.load(f)
        except Exception as e:  # OSError, JSON or YAML syntax: one line either way
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ConfigError(f"cannot read --config {known.config}: {msg}") from None
        if not isinstance(file_values, dict):
            raise ConfigError(f"--config {known.config} must hold a JSON object")
    algo = getattr(known, "algo", None) or file_values.get("algo", DEFAULT_ALGO)
    algo_module(algo)  # unknown algo -> ConfigError
    args = vars(build_parser(algo).parse_args(argv))

    # Precedence: dataclass defaults < preset < config file < flags.
    run_fields = {f.name for f in dataclasses.fields(RunConfig)}
    run_values = {k: v for k, v in file_values.items() if k in run_fields}
    run_values.update({k: v for k, v in args.items() if k in run_fields})
    run_values["algo"] = algo
    env_params = dict(file_values.get("env_params", {}))
    for item in args.get("env_param", []) or []:
        if "=" not in item:
            raise ConfigError(f"--env-param expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        env_params[k] = _parse_value(v)
    run_values["env_params"] = env_params
    sweep = dict(file_values.get("sweep", {}))
    for item in args.get("sweep", []) or []:
        name, _, values = item.partition("=")
        try:
            sweep[name.replace("-", "_")] = [float(v) for v in values.split(",") if v]
        except ValueError:
            raise ConfigError(f"--sweep expects NAME=V1,V2,... with numbers, got {item!r}") from None
        if not values:
            raise ConfigError(f"--sweep expects NAME=V1,V2,..., got {item!r}")
    run_values["sweep"] = sweep
    unknown = set(file_values) - run_fields - {"algo_config"}
    if unknown:
        raise ConfigError(f"unknown key {sorted(unknown)[0]!r} in --config")
    run = RunConfig(**run_values)
    if run.keep_best_episodes > 0:
        run.keep_best = True

    cfg_cls = algo_config_class(algo)
    cfg_fields = {f.name: f for f in dataclasses.fields(cfg_cls)}
    pre_values = preset(algo, run.env)
    # A preset's env params sit under the config file's and the flags' (already in the run).
    run.env_params = {**pre_values.get("env_params", {}), **run.env_params}
    if run.total_steps is None:
        run.total_steps = pre_values.get("total_steps", DEFAULT_TOTAL_STEPS)
    cfg_values = {k: v for k, v in pre_values.items() if k in cfg_fields}
    file_cfg = file_values.get("algo_config", {})
    bad = set(file_cfg) - set(cfg_fields)
    if bad:
        raise ConfigError(f"unknown {algo} hyper-parameter {sorted(bad)[0]!r} in --config")
    cfg_values.update(file_cfg)
    cfg_values.update({k: v for k, v in args.items() if k in cfg_fields})
    for k, v in cfg_values.items():  # JSON lists -> tuples, ints given for floats -> floats
        default = cfg_fields[k].default
        if isinstance(default, tuple) and isinstance(v, list):
            cfg_values[k] = tuple(v)
        elif isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
            cfg_values[k] = float(v)
        elif type(default) is not type(cfg_values[k]):
            raise ConfigError(f"{algo} hyper-parameter {k} must be {type(default).__name__}, "
                              f"got {v!r}")
    algo_cfg = cfg_cls(**cfg_values)
    extra = {"quiet": args.get("quiet", False), "list_envs": args.get("list_envs", False),
             "resume": resume, "tensorboard": args.get("tensorboard", False)}
    if extra["tensorboard"]:
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            raise ConfigError("--tensorboard needs tensorboardX: pip install tensorboardX") from None
    if resume:
        run.out = resume
        if "devices" in args:  # a checkpoint restores onto another device count
            run.devices = args["devices"]
        if "time_limit" in args:  # this session's limit; the saved one otherwise
            run.time_limit = args["time_limit"]
    extra["distributed"] = {k: args[k] for k in ("coordinator", "num_processes", "process_id")
                            if k in args}
    return run, algo_cfg, extra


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
    if os.path.exists(os.path.join(out, "config.json")):
        raise ConfigError(f"{out} already holds a run; choose another --out")
    parent = os.path.dirname(os.path.abspath(out))
    probe = parent
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.access(probe, os.W_OK):
        raise ConfigError(f"cannot write to {out}: {probe} is not writable")
    return out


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
    hp, members = loop.sweep_hparams(algo_cfg, run.sweep, run.num_seeds)
    num_runs = len(members) * run.num_seeds
    trainer = loop.make_train(algo, num_runs, updates_per_chunk, unroll=run.scan_unroll)
    return types.SimpleNamespace(env=env, env_params=env_params, algo=algo, trainer=trainer, hp=hp,
                                 members=members, num_runs=num_runs, num_chunks=num_chunks,
                                 updates_per_chunk=updates_per_chunk)


def restore_states(path: str, fresh, env):
    """The states saved at `path`, restored into the structure of `fresh` (a new init). A
    batch-level env's saved state is dead (its emulators lived in the process that saved it),
    so such a run plays on from `fresh`'s games."""
    from jaxrl import checkpoint

    states = checkpoint.restore(path, fresh)
    if getattr(env, "is_batch_env", False):
        states = states.replace(env=fresh.env)
    return states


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

    from jaxrl import evaluate

    if not getattr(env, "is_batch_env", False):
        return evaluate.evaluate_params(algo, env, env_params, params, key, run.eval_episodes,
                                        greedy)
    eval_env, _ = make_env(run, run.eval_episodes)
    try:
        result = evaluate.run_batch_env_episodes(eval_env, algo.act,
                                                 jax.tree.map(lambda x: x[0], params), key,
                                                 int(env_params.max_steps_in_episode),
                                                 eval_env.eval_epsilon)
    finally:
        eval_env.close()
    return jax.tree.map(lambda x: x[None], result)


def train(run: RunConfig, algo_cfg, quiet: bool = True, out_dir: str | None = None,
          resume: bool = False, tensorboard: bool = False) -> dict:
    """Train `run.num_seeds` seeds, evaluate greedily, write the run folder if `out_dir`.

    With `resume`, continue from the newest checkpoint in `out_dir/checkpoints` (if any).

    Returns a summary dict (also written as summary.json) with the final states under "states"
    and, with `run.keep_best`, the best policies' params under "best_policy_params".
    """
    import jax
    import numpy as np

    from jaxrl import checkpoint, evaluate, loop, plots, sharding
    from jaxrl.logging import (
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
    states = trainer.init(jax.random.key(run.seed), hp, seeds_per_member=run.num_seeds)
    start_chunk = 0
    ckpt_dir = os.path.join(out_dir, "checkpoints") if out_dir else None
    if resume and ckpt_dir and checkpoint.list_checkpoints(ckpt_dir):
        latest = checkpoint.list_checkpoints(ckpt_dir)[-1]
        states = restore_states(latest, states, env)
        start_chunk = checkpoint.chunk_of(latest) + 1
        if not quiet:
            print(f"resuming from {latest} (chunk {start_chunk} of {num_chunks})", flush=True)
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
    compile_s = trainer.compile(states)
    t_run = time.perf_counter()
    has_rule = evaluate.success_fn(run.env, env_params) is not None
    training_success = TrainingSuccess(num_runs, has_rule, resume_from=kept)
    # The non-finite guard first: nothing bad is logged or saved. Then the success report, which
    # turns the raw episode-order metrics into columns for the loggers.
    callbacks = [non_finite_guard(algo, ckpt_dir), training_success]
    csv_logger = CSVLogger(metrics_csv) if out_dir and main_process else None
    if csv_logger:
        callbacks.append(csv_logger)
    every = run.checkpoint_every

    def periodic(index):  # chunks whose checkpoint is written inside the loop
        return bool(every) and (index + 1) % every == 0

    if out_dir:  # every process: the checkpoint's gather is collective

        def save_checkpoint(info, states):
            if periodic(info.index):
                checkpoint.save(ckpt_dir, info.index, states, keep=run.keep_checkpoints)

        callbacks.append(save_checkpoint)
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
    tb = TensorBoardLogger(os.path.join(out_dir, "tensorboard")) \
        if tensorboard and out_dir and main_process else None
    if tb:
        callbacks.append(tb)
    try:
        states, history = loop.run(trainer, states, num_chunks, callbacks,
                                   start_chunk=start_chunk, start_time=t0,
                                   time_limit=run.time_limit or None)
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
    if out_dir and chunks_run and not periodic(last_chunk):
        checkpoint.save(ckpt_dir, last_chunk, states, keep=run.keep_checkpoints)
    steps_per_seed = (start_chunk + chunks_run) * trainer.steps_per_chunk

    eval_key = jax.random.key(run.seed + EVAL_KEY_OFFSET)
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
        **eval_numbers(run, result, env_params),
        # Greedy episodes that ran to the episode limit (a lander that hovers, a CartPole that
        # balances): neither ended by the env nor a success unless the env says so.
        "eval_time_limit_rate_per_seed": [
            round(float(x), 4) for x in (~np.asarray(result.terminated, bool)).mean(axis=1)],
        **training_success.summary(),
    }
    summary["best_policy"], best_params = best_policy_summary(
        run, algo, env, env_params, states, best, eval_key) if best else (None, None)
    if run.sweep:
        per_run = returns.mean(axis=1).reshape(len(members), run.num_seeds)
        summary["sweep"] = [
            {**m, "eval_return_mean": round(float(r.mean()), 3),
             "eval_return_min": round(float(r.min()), 3), "eval_return_max": round(float(r.max()), 3)}
            for m, r in zip(members, per_run)
        ]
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


def selection_key(run: RunConfig, chunk: int):
    """The key of chunk `chunk`'s --keep-best-episodes episodes."""
    import jax

    return jax.random.fold_in(jax.random.key(run.seed + SELECT_KEY_OFFSET), chunk)


def selection_scorer(run: RunConfig, algo, env, env_params):
    """`scorer(chunk, params) -> [S, 2]` for `jaxrl.best.BestPolicy`: the success rate and mean
    return of `run.keep_best_episodes` greedy episodes per seed of policy params [S, ...], on
    chunk `chunk`'s own keys (`selection_key`); the final evaluation's code path, compiled once
    for every chunk."""
    import jax

    from jaxrl import evaluate
    from jaxrl.best import episode_scores

    def scorer(chunk, params):
        result = jax.device_get(evaluate.evaluate_params(
            algo, env, env_params, params, selection_key(run, chunk), run.keep_best_episodes))
        return episode_scores(evaluate.success(run.env, result, env_params), result.returns)

    return scorer


def best_policy_summary(run: RunConfig, algo, env, env_params, states, best, key):
    """(summary, params [S, ...]) of each seed's best policy (`jaxrl.best`), evaluated on `key`
    (the final evaluation's: the same episodes' randomness): a seed without a scored chunk plays
    its final policy."""
    import jax

    from jaxrl import sharding
    from jaxrl.best import or_final

    final = jax.tree.map(sharding.to_host, jax.vmap(algo.policy_params)(states))
    params = or_final(best.params, best.chunks, final)
    result = jax.tree.map(sharding.to_host,
                          evaluate_policy(run, algo, env, env_params, params, key))
    return {**best.extra(), **eval_numbers(run, result, env_params)}, params


def eval_numbers(run: RunConfig, result, env_params) -> dict:
    """The evaluation's summary.json numbers from a host EpisodeResult [seeds, episodes]: mean
    return, per seed return and success rate, and how the episodes ended, for envs that name
    their endings (the landers: landed, crashed, asleep off the flag, time limit)."""
    import numpy as np

    from jaxrl import evaluate

    returns = np.asarray(result.returns)
    success = evaluate.success(run.env, result, env_params)
    return {
        "eval_return_mean": float(returns.mean()),
        "eval_return_per_seed": [round(float(x), 3) for x in returns.mean(axis=1)],
        "eval_success_rate_per_seed": None if success is None
        else [round(float(x), 4) for x in np.asarray(success).mean(axis=1)],
        "eval_endings_per_seed": evaluate.ending_rates(run.env, result, env_params),
    }


def report(summary: dict, out_dir: str | None) -> None:
    import numpy as np

    per_seed = np.array(summary["eval_return_per_seed"])
    runs = (f"{summary['num_runs']} runs ({summary['num_seeds']} seeds per sweep member)"
            if summary.get("sweep") else f"{summary['num_seeds']} seed(s)")
    print(f"trained {runs} x {summary['env_steps_per_seed']:,} steps in "
          f"{summary['train_seconds']:.1f} s (compile {summary['compile_seconds']:.1f} s, "
          f"{summary['compiles']} compile of the training chunk), "
          f"{summary['steps_per_second']:,} env steps/s after compile"
          + (", stopped by --time-limit" if summary.get("stopped_by_time_limit") else ""))
    eps = summary.get("eval_epsilon")
    greedy = f"epsilon-greedy ({eps})" if eps else "greedy"
    line = (f"{greedy} evaluation, {summary['eval_episodes_per_seed']} episodes per seed: "
            f"mean return {per_seed.mean():.1f}")
    if len(per_seed) > 1:
        line += f" (per seed min {per_seed.min():.1f}, max {per_seed.max():.1f})"
    if summary["eval_success_rate_per_seed"] is not None:
        line += f", success rate {np.mean(summary['eval_success_rate_per_seed']):.0%}"
    print(line)
    if summary.get("eval_endings_per_seed"):
        from jaxrl.evaluate import format_endings

        print(f"endings: {format_endings(summary['eval_endings_per_seed'])}")
    firsts = summary.get("train_first_success_episode_per_seed")
    if firsts is not None:
        hit = [f for f in firsts if f is not None]
        first = f"{np.mean(hit):.1f} (mean of {len(hit)}/{len(firsts)} seeds)" if hit else "none"
        ratio = np.mean(summary["train_success_ratio_first_100_per_seed"])
        print(f"training: first successful episode {first}, success ratio over the first 100 "
              f"episodes {ratio:.1%}")
    b = summary.get("best_policy")
    if b:
        rates = b["eval_success_rate_per_seed"]
        print(f"best policy (chunk per seed {b['chunks']}, scored by "
              f"{b.get('scored_by', 'training episodes')}): {greedy} mean return "
              f"{b['eval_return_mean']:.1f}"
              + ("" if rates is None else f", success rate {np.mean(rates):.0%}")
              + "; in best_policy.msgpack" * bool(out_dir))
    for m in summary.get("sweep", []):
        print("  " + "  ".join(f"{k}={v:g}" for k, v in m.items() if not k.startswith("eval_"))
              + f": mean return {m['eval_return_mean']:.1f} "
              f"(min {m['eval_return_min']:.1f}, max {m['eval_return_max']:.1f})")
    if out_dir:
        extra = " sweep.csv sweep.png" if summary.get("sweep") else ""
        print(f"wrote {out_dir}/: config.json metrics.csv learning_curve.png summary.json{extra}")


def _start_distributed(argv: list[str]) -> None:
    """jax.distributed must start before anything touches a JAX backend."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--coordinator")
    pre.add_argument("--num-processes", type=int)
    pre.add_argument("--process-id", type=int)
    known, _ = pre.parse_known_args(argv)
    if known.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS"):
        from jaxrl import sharding

        sharding.initialize(known.coordinator, known.num_processes, known.process_id)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        _start_distributed(argv)
    except (ValueError, RuntimeError) as e:
        print(f"jaxrl.train: error: cannot start jax.distributed: {str(e).splitlines()[0]}",
              file=sys.stderr)
        return 2
    import jax

    main_process = jax.process_index() == 0
    try:
        run, algo_cfg, extra = parse_args(argv)
        if extra["list_envs"]:
            import envs

            print("\n".join(envs.list_envs()))
            print("ALE/<Game>-v5      Atari through ale-py (pip install -e '.[atari]'): dqn, a2c, "
                  "reinforce\ngym:<gymnasium id> any gymnasium env, stepped on the host (slow)")
            return 0
        validate(run, algo_cfg)
        if jax.process_count() > 1 and not run.out:
            raise ConfigError("several processes need one --out folder for all of them")
        out_dir = run.out if extra["resume"] or not main_process else prepare_out_dir(run)
    except ConfigError as e:
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 2
    if not extra["resume"] and main_process:
        write_config(out_dir, run, algo_cfg)
    from jaxrl.checkpoint import DiskSpaceError

    try:
        summary = train(run, algo_cfg, quiet=extra["quiet"], out_dir=out_dir,
                        resume=bool(extra["resume"]), tensorboard=extra["tensorboard"])
    except TrainingDiverged as e:
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 1
    except DiskSpaceError as e:
        if not extra["resume"]:  # nothing was trained: leave no run folder behind
            import shutil

            shutil.rmtree(out_dir, ignore_errors=True)
        print(f"jaxrl.train: error: {e}", file=sys.stderr)
        return 2
    if main_process:
        report(summary, out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
