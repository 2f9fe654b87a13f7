"""Run-folder writers: per-chunk metrics as CSV (one row per seed per chunk), and a progress bar."""

from __future__ import annotations

import csv
import math
import os
import sys

import numpy as np


class CSVLogger:
    """Appends one row per seed per chunk to `metrics.csv`; columns fixed by the first chunk."""

    def __init__(self, path: str):
        self.path = path
        self.columns: list[str] | None = None
        self._file = None

    def __call__(self, info, states=None):
        names = sorted(info.metrics)
        if self.columns is None:
            self.columns = ["chunk", "env_steps", "wall_time", "seed", *names]
            new = not os.path.exists(self.path) or os.path.getsize(self.path) == 0
            self._file = open(self.path, "a", newline="")
            if new:
                csv.writer(self._file).writerow(self.columns)
        writer = csv.writer(self._file)
        num_seeds = np.asarray(info.metrics[names[0]]).reshape(-1).shape[0]
        for s in range(num_seeds):
            row = [info.index, info.env_steps, f"{info.wall_time:.3f}", s]
            for n in self.columns[4:]:
                v = np.asarray(info.metrics.get(n, np.nan), np.float64).reshape(-1)
                x = v[s] if v.size > 1 else v[0]
                row.append(str(int(x)) if float(x).is_integer() and abs(x) < 2**53 else f"{x:.6g}")
            writer.writerow(row)
        self._file.flush()

    def close(self):
        if self._file is not None:
            self._file.close()


def truncate_metrics(path: str, num_chunks: int) -> None:
    """Keep only the rows of the first `num_chunks` chunks (atomically): used on resume."""
    if not os.path.exists(path):
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) < num_chunks]
    if num_chunks == 0:
        kept = []
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        csv.writer(f).writerows(kept)
    os.replace(tmp, path)


def read_metrics(path: str) -> dict[str, np.ndarray]:
    """metrics.csv -> {column: array [chunks, seeds]}."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    seeds = sorted({int(r["seed"]) for r in rows})
    chunks = sorted({int(r["chunk"]) for r in rows})
    out = {}
    for name in rows[0]:
        arr = np.full((len(chunks), len(seeds)), np.nan)
        for r in rows:
            try:
                arr[chunks.index(int(r["chunk"])), seeds.index(int(r["seed"]))] = float(r[name])
            except ValueError:
                pass
        out[name] = arr
    return out


class TensorBoardLogger:
    """Per chunk, each metric's mean over seeds (and the per-seed returns) as TensorBoard scalars,
    at step = env steps per seed. Needs tensorboardX."""

    def __init__(self, logdir: str):
        from tensorboardX import SummaryWriter

        self.writer = SummaryWriter(logdir)

    def __call__(self, info, states=None):
        for name, value in sorted(info.metrics.items()):
            v = np.asarray(value, np.float64).reshape(-1)
            if np.any(np.isfinite(v)):
                self.writer.add_scalar(f"train/{name}", float(np.nanmean(v)), info.env_steps)
        self.writer.add_scalar("time/wall_seconds", info.wall_time, info.env_steps)
        self.writer.flush()

    def close(self):
        self.writer.close()


class Progress:
    """A tqdm bar over env steps with steps/s, ETA and the current mean return (or silence)."""

    def __init__(self, total_steps: int, num_seeds: int, quiet: bool = False, desc: str = ""):
        self.bar = None
        self.num_seeds = num_seeds
        self.done = 0
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=total_steps * num_seeds, unit="step", unit_scale=True,
                            desc=desc, file=sys.stderr, dynamic_ncols=True)

    def __call__(self, info, states=None):
        if self.bar is None:
            return
        total = info.env_steps * self.num_seeds
        self.bar.update(total - self.done)
        self.done = total
        ret = np.asarray(info.metrics.get("episode_return", np.nan), np.float64)
        mean = np.nanmean(ret) if np.any(np.isfinite(ret)) else math.nan
        self.bar.set_postfix(ret=f"{mean:.1f}", refresh=False)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class ChunkLengthNote:
    """Says once, on stderr, when a chunk is long for the run's `--time-limit` (which is checked
    between chunks), and which `--chunk-updates` would make chunks of about a 20th of it. A
    resumed run keeps its chunks (`--resume` takes no `--chunk-updates`): then the note says
    that the chunk length is the run's, for a new run."""

    def __init__(self, time_limit: float, updates_per_chunk: int, quiet: bool = False,
                 resumed: bool = False):
        self.time_limit, self.updates, self.said = time_limit, updates_per_chunk, quiet
        self.resumed = resumed

    def __call__(self, info, states=None):
        if self.said or not self.time_limit or info.seconds <= max(5.0, self.time_limit / 10):
            return
        self.said = True
        target = max(1.0, self.time_limit / 20)
        fewer = max(1, int(self.updates * target / info.seconds))
        advice = (f"a resumed run keeps its chunks; a new run with --chunk-updates {fewer} "
                  if self.resumed else f"--chunk-updates {fewer} ")
        print(f"jaxrl: a chunk of {self.updates} updates took {info.seconds:.0f} s, and "
              f"--time-limit {self.time_limit:g} is checked between chunks: {advice}"
              f"would make a chunk about {target:.0f} s", file=sys.stderr)


class TrainingSuccess:
    """Host side, first among the chunk callbacks: the training-time success report per seed.

    Each chunk's metrics carry the first episodes' success flags in the order they finished
    (`jaxrl.rollout.episode_metrics`); this turns them into the cumulative columns
    `train_episodes`, `first_success_episode` (1-based; NaN until one succeeds) and
    `successes_first_100` / `success_ratio_first_100` (over the first 100 training episodes, or
    those finished so far). For envs without a success rule it only drops the raw metrics.
    `resume_from` is the metrics.csv content of a resumed run's kept chunks."""

    def __init__(self, num_runs: int, enabled: bool, resume_from: dict | None = None):
        from jaxrl.rollout import EARLY_EPISODES

        self.k = EARLY_EPISODES
        self.enabled = enabled
        self.seen = np.zeros(num_runs, np.int64)
        self.first = np.zeros(num_runs, np.int64)  # 0: none yet
        self.early_successes = np.zeros(num_runs, np.int64)
        if enabled and resume_from and "train_episodes" in resume_from:
            last = lambda name: np.nan_to_num(resume_from[name][-1]).astype(np.int64)  # noqa: E731
            self.seen, self.first = last("train_episodes"), last("first_success_episode")
            self.early_successes = last("successes_first_100")

    def __call__(self, info, states=None):
        from jaxrl.rollout import NO_SUCCESS

        m = info.metrics
        seq, valid = m.pop("success_seq", None), m.pop("success_seq_valid", None)
        first_rank = m.pop("first_success_rank", None)
        if not self.enabled or seq is None:
            m.pop("successes", None)
            return
        seq, valid = np.asarray(seq, bool), np.asarray(valid, bool)
        first_rank = np.asarray(first_rank, np.int64)
        found = (self.first == 0) & (first_rank < NO_SUCCESS)
        self.first = np.where(found, self.seen + first_rank + 1, self.first)
        early_seen = np.minimum(self.seen, self.k)
        for s in range(len(self.seen)):
            take = min(self.k - int(early_seen[s]), int(valid[s].sum()))
            self.early_successes[s] += int(seq[s, :take].sum())
        self.seen = self.seen + np.asarray(m["episodes"], np.int64)
        early_n = np.minimum(self.seen, self.k)
        m["train_episodes"] = self.seen.copy()
        m["first_success_episode"] = np.where(self.first > 0, self.first, np.nan)
        m["successes_first_100"] = self.early_successes.copy()
        with np.errstate(invalid="ignore", divide="ignore"):
            m["success_ratio_first_100"] = np.where(early_n > 0, self.early_successes / early_n,
                                                    np.nan)

    def summary(self) -> dict:
        if not self.enabled:
            return {"train_first_success_episode_per_seed": None,
                    "train_success_ratio_first_100_per_seed": None}
        early_n = np.maximum(np.minimum(self.seen, self.k), 1)
        return {
            "train_first_success_episode_per_seed": [int(x) if x > 0 else None for x in self.first],
            "train_success_ratio_first_100_per_seed": [round(float(x), 4) for x in
                                                       self.early_successes / early_n],
        }
