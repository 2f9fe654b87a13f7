"""Results as data: the records a benchmark writes to `benchmarks/results/*.json`.

Each file is a JSON list of records. A training record has exactly the keys of `REQUIRED`, plus
any of `OPTIONAL`:

    algo, env                 what was trained
    env_params                the env params that differ from the env's defaults (preset's and
                              flags'), an object
    device                    the accelerator's name ("NVIDIA H200", "cpu")
    date, commit              when (YYYY-MM-DD) and from which commit of the project
    command                   the exact command line that produced the record
    seeds                     independent seeds, trained vmapped in one program
    env_steps_per_seed        env steps each seed trained
    wall_seconds              training wall-clock, compile included (the evaluation excluded)
    compile_seconds           the training program's compile
    eval_episodes             evaluation episodes per seed
    return_per_seed           greedy evaluation return, each seed's mean (a list)
    sampled_return_per_seed   the same with the policy's sampled actions (DQN: epsilon-greedy at
                              its final epsilon; null for agents whose greedy policy is their
                              policy: DDPG, TD3)
    success_per_seed          fraction of evaluation episodes that succeed by the env's own rule
                              (`Env.success_rule`), or null for envs without one

    config                    (optional) the sweep member's hyper-parameters, where a run swept
    note                      (optional) one sentence a reader needs (what the run is not)
    source                    (optional) "journal": carried over from the project's older
                              results journal, whose per-seed figures it quotes as printed
    learning_curve            (optional) a PNG beside the records, path from the repository root
    pbt                       (optional) a population-based training result: {members_per_seed,
                              interval_chunks, exploits (how many times the population copied
                              and perturbed its members: 0 is the best of independently trained
                              members, no search)}; return_per_seed is then each seed's best member
                              (picked by its training episodes), not independent seeds of one
                              config
    schedule                  (optional) the hyper-parameter schedule a run replayed as fixed
                              settings (`--pbt-schedule`): its segments, [{from_chunk, name:
                              value, ...}], copied from the file the command names

A throughput record has `kind: "throughput"` and names its peer and the ratio measured in the same
command (`THROUGHPUT`). `benchmarks/report.py` renders `docs/results.md` from every record.
"""

from __future__ import annotations

import datetime
import json
import os
import shlex
import subprocess
import sys

REQUIRED = ("algo", "env", "env_params", "device", "date", "commit", "command", "seeds",
            "env_steps_per_seed", "wall_seconds", "compile_seconds", "eval_episodes",
            "return_per_seed", "sampled_return_per_seed", "success_per_seed")
OPTIONAL = ("config", "note", "source", "learning_curve", "pbt", "schedule")
THROUGHPUT = ("kind", "what", "env", "device", "date", "commit", "command", "ours", "peer",
              "peer_value", "ours_value", "unit", "ratio")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS_DIR = os.path.join(ROOT, "benchmarks", "results")


def device_name() -> str:
    """The name of the device JAX computes on: "NVIDIA H200", or "cpu"."""
    import jax

    device = jax.devices()[0]
    return "cpu" if device.platform == "cpu" else device.device_kind


def commit() -> str:
    """The project's commit: $JAXRL_COMMIT where set (a copy of the tree on another machine,
    whose git metadata may not be its own), else git's short hash ("+changes" if the tree
    differs from it), else "unknown"."""
    if os.environ.get("JAXRL_COMMIT"):
        return os.environ["JAXRL_COMMIT"]
    try:
        head = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short=10", "HEAD"],
                              capture_output=True, text=True, timeout=10, check=True)
        dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def command_line(argv: list[str] | None = None) -> str:
    """This process's command as a user would type it: `python benchmarks/x.py ARGS`."""
    argv = sys.argv if argv is None else argv
    script = os.path.relpath(os.path.abspath(argv[0]), ROOT) if argv else "?"
    return " ".join(["python", shlex.quote(script), *map(shlex.quote, argv[1:])])


def _round(xs, digits=3):
    return None if xs is None else [round(float(x), digits) for x in xs]


def training_records(summary: dict, run, command: str, sampled_return_per_seed=None,
                     learning_curve: str | None = None, note: str | None = None) -> list[dict]:
    """The records of one training run (`jaxrl.run.train`'s summary of `run`, a RunConfig):
    one per sweep member (runs are member-major: run r is member r // num_seeds), one without
    a sweep. `sampled_return_per_seed`: [num_runs] returns of the sampled-action evaluation."""
    seeds = run.num_seeds
    members = summary.get("sweep") or [{}]
    common = {"algo": run.algo, "env": run.env, "env_params": dict(run.env_params),
              "device": device_name(), "date": datetime.date.today().isoformat(),
              "commit": commit(), "command": command, "seeds": seeds,
              "env_steps_per_seed": int(summary["env_steps_per_seed"]),
              "wall_seconds": round(float(summary["train_seconds"]), 1),
              "compile_seconds": round(float(summary["compile_seconds"]), 1),
              "eval_episodes": int(summary["eval_episodes_per_seed"])}
    pbt = summary.get("pbt")
    if pbt:  # one record: each seed's best member, marked as a population's
        best = pbt["best_run_per_seed"]
        success = summary["eval_success_rate_per_seed"]
        record = {**common,
                  "return_per_seed": _round([summary["eval_return_per_seed"][r] for r in best]),
                  "sampled_return_per_seed": None if sampled_return_per_seed is None
                  else _round([sampled_return_per_seed[r] for r in best]),
                  "success_per_seed": None if success is None
                  else _round([success[r] for r in best], 4),
                  "pbt": {"members_per_seed": pbt["members_per_seed"],
                          "interval_chunks": pbt["interval_chunks"],
                          "exploits": pbt["exploits"]},
                  "note": note or pbt["note"]}
        if learning_curve:
            record["learning_curve"] = learning_curve
        return [record]
    records = []
    for i, member in enumerate(members):
        part = slice(i * seeds, (i + 1) * seeds)
        success = summary["eval_success_rate_per_seed"]
        record = {**common,
                  "return_per_seed": _round(summary["eval_return_per_seed"][part]),
                  "sampled_return_per_seed": None if sampled_return_per_seed is None
                  else _round(sampled_return_per_seed[part]),
                  "success_per_seed": None if success is None else _round(success[part], 4)}
        config = {k: v for k, v in member.items() if not k.startswith("eval_")}
        if config:
            record["config"] = config
        if getattr(run, "pbt_schedule", None):
            from jaxrl.pbt import Schedule

            record["schedule"] = Schedule.load(run.pbt_schedule).segments
        if learning_curve:
            record["learning_curve"] = learning_curve
        if note:
            record["note"] = note
        records.append(record)
    return records


def throughput_record(what: str, env: str, ours: str, peer: str, ours_value: float,
                      peer_value: float, unit: str, command: str, note: str | None = None) -> dict:
    """A throughput record: `ours` against `peer` measured in the same command on this device
    (ratio = ours_value / peer_value: higher is better for ours)."""
    r = {"kind": "throughput", "what": what, "env": env, "device": device_name(),
         "date": datetime.date.today().isoformat(), "commit": commit(), "command": command,
         "ours": ours, "peer": peer, "peer_value": float(f"{peer_value:.4g}"),
         "ours_value": float(f"{ours_value:.4g}"), "unit": unit,
         "ratio": round(ours_value / peer_value, 3)}
    if note:
        r["note"] = note
    return r


def problems(record: dict) -> list[str]:
    """What is wrong with a record against the schema above ([] if nothing)."""
    if record.get("kind") == "throughput":
        missing = [k for k in THROUGHPUT if k not in record]
        extra = [k for k in record if k not in THROUGHPUT and k not in OPTIONAL]
        out = [f"lacks {k!r}" for k in missing] + [f"unknown key {k!r}" for k in extra]
        if not missing and not isinstance(record["ratio"], (int, float)):
            out.append("ratio is not a number")
        return out
    missing = [k for k in REQUIRED if k not in record]
    extra = [k for k in record if k not in REQUIRED and k not in OPTIONAL]
    out = [f"lacks {k!r}" for k in missing] + [f"unknown key {k!r}" for k in extra]
    if missing:
        return out
    seeds = record["seeds"]
    if not isinstance(seeds, int) or seeds < 1:
        out.append(f"seeds must be a positive integer, got {seeds!r}")
        return out
    for key in ("return_per_seed", "sampled_return_per_seed", "success_per_seed"):
        value = record[key]
        if value is None and (key != "return_per_seed" or record.get("source") == "journal"):
            continue  # null: not measured (a greedy return only where the journal lacks it)
        if not (isinstance(value, list) and len(value) == seeds
                and all(isinstance(x, (int, float)) for x in value)):
            out.append(f"{key} must be a list of {seeds} numbers, got {value!r}")
    if record["success_per_seed"] and not all(0 <= x <= 1 for x in record["success_per_seed"]):
        out.append("success_per_seed holds fractions in [0, 1]")
    if record["return_per_seed"] is None and record["success_per_seed"] is None:
        out.append("a record needs the greedy returns or the success rates per seed")
    if not isinstance(record["env_params"], dict):
        out.append("env_params must be an object")
    for key in ("env_steps_per_seed", "eval_episodes"):
        if not isinstance(record[key], int) or record[key] < 1:
            out.append(f"{key} must be a positive integer")
    for key in ("wall_seconds", "compile_seconds"):
        if record[key] is not None and not isinstance(record[key], (int, float)):
            out.append(f"{key} must be a number (seconds) or null")
    schedule = record.get("schedule")
    if schedule is not None and not (isinstance(schedule, list) and schedule and all(
            isinstance(s, dict) and isinstance(s.get("from_chunk"), int) for s in schedule)):
        out.append("schedule must be a list of settings, each with its from_chunk")
    try:
        datetime.date.fromisoformat(record["date"])
    except (TypeError, ValueError):
        out.append(f"date must be YYYY-MM-DD, got {record['date']!r}")
    return out


def append(path: str, records: list[dict]) -> None:
    """Add `records` to the JSON list at `path` (created if missing), atomically: a killed run
    leaves the file as it was. A record that breaks the schema is refused."""
    for r in records:
        bad = problems(r)
        if bad:
            raise ValueError(f"a record for {path} is invalid: {'; '.join(bad)}")
    existing = []
    if os.path.exists(path):
        with open(path) as f:
            existing = json.load(f)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(existing + list(records), f, indent=1)
        f.write("\n")
    os.replace(tmp, path)


def load_all(directory: str = RESULTS_DIR) -> list[tuple[str, dict]]:
    """(file name, record) of every record under `directory`, file by file in name order."""
    out = []
    for name in sorted(os.listdir(directory)) if os.path.isdir(directory) else []:
        if name.endswith(".json"):
            with open(os.path.join(directory, name)) as f:
                out.extend((name, r) for r in json.load(f))
    return out


def default_path(script: str) -> str:
    """benchmarks/results/<script's name>.json."""
    return os.path.join(RESULTS_DIR, os.path.splitext(os.path.basename(script))[0] + ".json")
