"""Population-based training (Jaderberg et al. 2017) inside one compiled training program.

A population of `members` runs per seed is vmapped like a sweep (run r is member r // S, seed
r % S: each seed is a population of its own). The float hyper-parameters are leaves of every
agent's state (`state.hp`), so between chunks the host can change them without a recompile.
Every `interval` chunks each population is ranked by its members' score, the mean return of the
training episodes they finished in the interval (or, given a `scorer`, of greedy episodes each
member plays at the exploit: `--pbt-eval-episodes`); each member in the bottom `fraction` copies
the whole state of a member drawn from the top `fraction` (params, optimizer state, targets,
replay buffer, normaliser statistics, env states: one gather on the device) with its random keys
folded apart so that the copy diverges, then explores: each searched hyper-parameter is, with
probability `resample`, drawn afresh from its range, else multiplied by one of the `perturb`
factors on its scale and clipped to the range.

Scales: "log" for positive parameters (learning rates, coefficients: x * f), "one_minus_log"
for discount-like ones bounded by 1 (gamma, GAE lambda: 1 - (1 - x) * f), "linear" for the
rest (x + (f - 1) * (high - low)). A member's schedule, the hyper-parameters it trained with
from each chunk on along its lineage, replays as fixed settings (`Schedule`).

The host state (the interval's score sums, the lineage) is saved beside every checkpoint, so a
killed run resumes to the same final state.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os

import numpy as np

from jaxrl.algorithm import hyperparams

# The hyper-parameters searched by default, where the agent has them.
DEFAULT_FIELDS = ("lr", "actor_lr", "critic_lr", "alpha_lr", "ent_coef", "exploration_noise",
                  "gamma", "gae_lambda")
SCALES = ("log", "one_minus_log", "linear")
FILE = "pbt.csv"
SCHEDULE_FILE = "pbt_schedule.json"


def f32(x) -> float:
    """x as the float32 the training state holds, as a Python float (exact in JSON)."""
    return float(np.float32(x))


class PBTError(ValueError):
    """A PBT setting that cannot run (one line)."""


@dataclasses.dataclass(frozen=True)
class Space:
    name: str
    low: float
    high: float
    scale: str

    def to_u(self, x):
        x = np.asarray(x, np.float64)
        if self.scale == "log":
            return np.log(x)
        if self.scale == "one_minus_log":
            return np.log1p(-x)
        return x

    def from_u(self, u):
        u = np.asarray(u, np.float64)
        if self.scale == "log":
            return np.exp(u)
        if self.scale == "one_minus_log":
            return -np.expm1(u)
        return u

    def clip(self, x) -> float:
        """x clipped to [low, high], as the float32 the state holds, still inside."""
        v = np.float32(np.clip(x, self.low, self.high))
        if float(v) < self.low:  # compared in float64 (numpy compares a float32 in float32)
            v = np.nextafter(v, np.float32(np.inf))
        if float(v) > self.high:
            v = np.nextafter(v, np.float32(-np.inf))
        return float(v)

    def grid(self, n: int) -> list[float]:
        """n points evenly spaced on the scale from low to high (the middle for n = 1)."""
        a, b = self.to_u(self.low), self.to_u(self.high)
        us = [(a + b) / 2] if n == 1 else list(np.linspace(a, b, n))
        return [self.clip(float(self.from_u(u))) for u in us]

    def sample(self, rng) -> float:
        a, b = sorted((float(self.to_u(self.low)), float(self.to_u(self.high))))
        return self.clip(float(self.from_u(rng.uniform(a, b))))

    def perturb(self, x: float, factor: float) -> float:
        if self.scale == "log":
            return self.clip(x * factor)
        if self.scale == "one_minus_log":
            return self.clip(1.0 - (1.0 - x) * factor)
        return self.clip(x + (factor - 1.0) * (self.high - self.low))


def _field(algo_cfg, name):
    return next(f for f in dataclasses.fields(algo_cfg) if f.name == name)


def search_space(algo_cfg, fields=(), ranges: dict | None = None) -> list[Space]:
    """The searched hyper-parameters: `fields` (default: those of DEFAULT_FIELDS the agent has),
    each over `ranges[name]` = (low, high) or, without one, a default range around the
    config's value: [x / 10, 10 x] for a positive value (log scale), the same on 1 - x for a
    discount (a field bounded by 1), clipped to the field's declared bounds."""
    ranges = dict(ranges or {})
    leaves = hyperparams(algo_cfg)
    fields = list(fields) or [f for f in DEFAULT_FIELDS if f in leaves]
    for name in list(fields) + list(ranges):
        if name not in leaves:
            raise PBTError(f"--pbt searches float hyper-parameters of the agent; {name!r} is not "
                           f"one (choose from {', '.join(sorted(leaves))})")
    for name in ranges:
        if name not in fields:
            fields.append(name)
    if not fields:
        raise PBTError("--pbt found no hyper-parameter to search: name some with --pbt-fields")
    space = []
    for name in fields:
        meta = _field(algo_cfg, name).metadata
        value, f_low, f_high = float(getattr(algo_cfg, name)), meta.get("low"), meta.get("high")
        bounded_by_one = f_high == 1.0
        if name in ranges:
            low, high = (float(v) for v in ranges[name])
        elif bounded_by_one and 0.0 < value < 1.0:
            low, high = 1.0 - (1.0 - value) * 10.0, 1.0 - (1.0 - value) / 10.0
        elif value > 0:
            low, high = value / 10.0, value * 10.0
        else:
            raise PBTError(f"--pbt: {name} is {value:g} by default, which has no scale to search "
                           f"around: give its range, --pbt-range {name}=LOW,HIGH")
        if f_low is not None:
            low = max(low, f_low) if not meta.get("low_open") or low > f_low else \
                f_low + (high - f_low) * 1e-3
        if f_high is not None:
            high = min(high, f_high) if not (bounded_by_one and high >= 1.0) else \
                1.0 - (1.0 - low) * 1e-3
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise PBTError(f"--pbt-range {name}: needs finite LOW < HIGH inside the field's "
                           f"bounds, got {low:g}, {high:g}")
        scale = ("one_minus_log" if bounded_by_one and high < 1.0 else
                 "log" if low > 0 else "linear")
        space.append(Space(name, low, high, scale))
    return space


def initial_members(space: list[Space], n: int, seed: int) -> list[dict]:
    """n members spread over the space: each parameter's grid of n points (`Space.grid`), the
    first parameter's in order and the others' in a seeded random order (a Latin hypercube)."""
    rng = np.random.default_rng([seed, 0x9B7])
    columns = []
    for i, sp in enumerate(space):
        g = sp.grid(n)
        columns.append(g if i == 0 else [g[j] for j in rng.permutation(n)])
    return [{sp.name: col[m] for sp, col in zip(space, columns)} for m in range(n)]


def exploit_plan(scores: np.ndarray, members: int, seeds: int, fraction: float, rng):
    """Per run (r = member * seeds + seed), the run whose state it takes next: itself, or for
    the bottom `fraction` of each seed's population a run drawn from its top `fraction`.
    Members without a score (NaN: no episode finished) rank lowest; a member copies only a
    better-scored one. Returns (parents [R], copied [R] bool)."""
    runs = members * seeds
    parents = np.arange(runs)
    k = max(1, int(math.ceil(fraction * members))) if members > 1 else 0
    k = min(k, members // 2)
    for s in range(seeds):
        idx = np.arange(members) * seeds + s
        sc = np.where(np.isfinite(scores[idx]), scores[idx], -np.inf)
        if k == 0 or not np.isfinite(sc).any():
            continue
        order = np.lexsort((np.arange(members), sc))  # ascending score, ties by member index
        bottom, top = order[:k], order[-k:]
        for b in bottom:
            t = top[rng.integers(len(top))]
            if sc[t] > sc[b]:  # a tie copies nothing: the source must be better
                parents[idx[b]] = idx[t]
    return parents, parents != np.arange(runs)


def explore(hp: dict, space: list[Space], perturb, resample: float, rng) -> dict:
    """New values of the searched parameters of one member (the others unchanged)."""
    out = dict(hp)
    for sp in space:
        if rng.uniform() < resample:
            out[sp.name] = f32(sp.sample(rng))
        else:
            factor = float(perturb[rng.integers(len(perturb))])
            out[sp.name] = f32(sp.perturb(float(hp[sp.name]), factor))
    return out


def copy_states(states, parents, copied, salt: int):
    """Every leaf of run parents[r]'s state into run r (one gather), the random keys of the
    copied runs folded with (salt, r) so that a copy and its source draw apart."""
    import jax
    import jax.numpy as jnp

    parents = jnp.asarray(parents, jnp.int32)
    copied = jnp.asarray(copied)
    salt = jnp.asarray(salt, jnp.uint32)
    runs = jnp.arange(parents.shape[0], dtype=jnp.uint32)

    def leaf(x):
        y = x[parents]
        if not jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            return y
        flat = y.reshape((y.shape[0], -1))
        folded = jax.vmap(lambda ks, r: jax.vmap(
            lambda k: jax.random.fold_in(jax.random.fold_in(k, salt), r))(ks))(flat, runs)
        new, old = jax.random.key_data(folded), jax.random.key_data(flat)
        data = jnp.where(copied.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)
        return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x)).reshape(y.shape)

    return jax.tree.map(leaf, states)


def set_hp(states, hp: dict):
    """The states with their hyper-parameter leaves replaced ({name: [R]}, dtypes and device
    layout kept: runs sharded over devices stay so)."""
    import jax

    new = {k: jax.device_put(np.asarray(hp[k], v.dtype), v.sharding) if k in hp else v
           for k, v in states.hp.items()}
    return states.replace(hp=new)


class PBT:
    """The host side of a PBT run: a loop transform `(ChunkInfo, states) -> states`."""

    def __init__(self, space: list[Space], members: int, seeds: int, hp: dict, interval: int,
                 fraction: float, perturb, resample: float, seed: int,
                 out_dir: str | None = None, scorer=None):
        """`scorer(chunk, states) -> [R]`, if given, scores every run at each exploit and after
        the last chunk (held-out greedy episodes) in place of the training episodes."""
        self.space, self.members, self.seeds = space, members, seeds
        self.scorer = scorer
        self.interval, self.fraction, self.perturb = interval, fraction, tuple(perturb)
        self.resample, self.seed, self.out_dir = resample, seed, out_dir
        runs = members * seeds
        names = [sp.name for sp in space]  # the searched leaves: the others never change
        self.hp = [{k: f32(np.asarray(hp[k])[r]) for k in names} for r in range(runs)]
        self.return_sum = np.zeros(runs)
        self.episodes = np.zeros(runs)
        # One row per run per exploit: chunk (the hp hold from chunk + 1 on), run, score,
        # parent (the run whose state it took), and the hp it trains with next.
        self.rows: list[dict] = []
        self.last_scores = np.full(runs, np.nan)
        self._copy = None

    # -- the loop transform ------------------------------------------------------------------
    def __call__(self, info, states):
        self.return_sum += np.asarray(info.metrics["return_sum"], np.float64).reshape(-1)
        self.episodes += np.asarray(info.metrics["episodes"], np.float64).reshape(-1)
        exploit = not ((info.index + 1) % self.interval or info.last)
        if self.scorer is not None and (exploit or info.last):
            scores = np.asarray(self.scorer(info.index, states), np.float64).reshape(-1)
        elif exploit:
            with np.errstate(invalid="ignore", divide="ignore"):
                scores = np.where(self.episodes > 0, self.return_sum / self.episodes, np.nan)
        else:
            return states
        self.last_scores = scores
        if not exploit:  # the last chunk, scored for best_runs
            return states
        rng = np.random.default_rng([self.seed, info.index, 0x9B7])
        parents, copied = exploit_plan(scores, self.members, self.seeds, self.fraction, rng)
        new_hp = []
        for r, p in enumerate(parents):
            new_hp.append(explore(self.hp[p], self.space, self.perturb, self.resample, rng)
                          if copied[r] else dict(self.hp[r]))
        for r in range(len(parents)):
            self.rows.append({"chunk": info.index, "run": r, "member": r // self.seeds,
                              "seed": r % self.seeds, "score": float(scores[r]),
                              "parent": int(parents[r]), **new_hp[r]})
        self.hp = new_hp
        self.return_sum[:] = 0.0
        self.episodes[:] = 0.0
        if copied.any():
            states = self._copy_fn(states)(states, parents, copied, np.uint32(info.index))
        states = set_hp(states, {k: np.array([h[k] for h in new_hp], np.float32)
                                 for k in new_hp[0]})
        self.write_csv()
        return states

    def _copy_fn(self, states):
        """The jitted copy, its output laid out as its input (runs sharded over devices stay
        sharded: a replicated gather would hold every run's state, replay buffers included, on
        every device; the compiled training chunk expects the input's layout)."""
        if self._copy is None:
            import jax

            layout = jax.tree.map(lambda x: x.sharding, states)
            self._copy = jax.jit(copy_states, out_shardings=layout)  # one compile: salt traced
        return self._copy

    # -- persistence ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"return_sum": self.return_sum.tolist(), "episodes": self.episodes.tolist(),
                "hp": self.hp, "rows": self.rows, "last_scores": [
                    None if not np.isfinite(x) else float(x) for x in self.last_scores]}

    def load_state_dict(self, d: dict) -> None:
        self.return_sum = np.array(d["return_sum"], np.float64)
        self.episodes = np.array(d["episodes"], np.float64)
        self.hp, self.rows = [dict(h) for h in d["hp"]], [dict(r) for r in d["rows"]]
        self.last_scores = np.array([np.nan if x is None else x for x in d["last_scores"]])

    @staticmethod
    def sidecar(ckpt_dir: str, chunk: int) -> str:
        return os.path.join(ckpt_dir, f"pbt_{chunk:07d}.json")

    def save(self, ckpt_dir: str, chunk: int) -> None:
        """The host state as of chunk `chunk`, beside its checkpoint (written before it,
        atomically, so that every checkpoint on disk has its own)."""
        os.makedirs(ckpt_dir, exist_ok=True)
        path = self.sidecar(ckpt_dir, chunk)
        with open(path + ".tmp", "w") as f:
            json.dump(self.state_dict(), f)
        os.replace(path + ".tmp", path)

    def prune(self, ckpt_dir: str, keep_chunks) -> None:
        """Remove the sidecars of checkpoints no longer kept."""
        keep = {os.path.basename(self.sidecar(ckpt_dir, c)) for c in keep_chunks}
        for name in os.listdir(ckpt_dir):
            if name.startswith("pbt_") and name.endswith(".json") and name not in keep:
                os.remove(os.path.join(ckpt_dir, name))

    def restore(self, ckpt_dir: str, chunk: int) -> None:
        path = self.sidecar(ckpt_dir, chunk)
        if not os.path.exists(path):
            raise PBTError(f"cannot resume the PBT run: {path} (its host state at the "
                           "checkpoint's chunk) is missing")
        with open(path) as f:
            self.load_state_dict(json.load(f))

    def write_csv(self) -> None:
        if not self.out_dir:
            return
        path = os.path.join(self.out_dir, FILE)  # the header alone before the first exploit
        names = ["chunk", "run", "member", "seed", "score", "parent",
                 *(sp.name for sp in self.space)]
        with open(path + ".tmp", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=names)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(path + ".tmp", path)

    # -- results ------------------------------------------------------------------------------
    def final_scores(self) -> np.ndarray:
        """Each run's score over the chunks since the last exploit (the last exploit's score
        where none of its episodes finished since); with a scorer, its score after the last
        chunk."""
        if self.scorer is not None:
            return self.last_scores
        with np.errstate(invalid="ignore", divide="ignore"):
            now = np.where(self.episodes > 0, self.return_sum / self.episodes, np.nan)
        return np.where(np.isfinite(now), now, self.last_scores)

    def best_runs(self) -> list[int]:
        """Per seed, the run with the best final score (training episodes, or the scorer's
        episodes on keys of their own: the final evaluation does not pick it, so its evaluation
        is not selected on itself)."""
        scores = self.final_scores()
        best = []
        for s in range(self.seeds):
            idx = np.arange(self.members) * self.seeds + s
            sc = np.where(np.isfinite(scores[idx]), scores[idx], -np.inf)
            best.append(int(idx[int(np.argmax(sc))]))
        return best

    def schedule(self, run: int, initial_hp: list[dict]) -> list[dict]:
        """Run `run`'s hyper-parameters along its lineage: [{"from_chunk": c, **hp}], the first
        from chunk 0 (its first ancestor's initial values). Replayed by `Schedule`."""
        segments = []
        r = run
        for chunk in sorted({row["chunk"] for row in self.rows}, reverse=True):
            row = next(x for x in self.rows if x["chunk"] == chunk and x["run"] == r)
            segments.append({"from_chunk": chunk + 1,
                             **{sp.name: row[sp.name] for sp in self.space}})
            r = row["parent"]
        segments.append({"from_chunk": 0, **{sp.name: f32(initial_hp[r][sp.name])
                                             for sp in self.space}})
        segments.reverse()
        return [s for i, s in enumerate(segments)  # drop segments that change nothing
                if i == 0 or any(s[k] != segments[i - 1][k] for k in s if k != "from_chunk")]


class Schedule:
    """A fixed hyper-parameter schedule, [{"from_chunk": c, name: value, ...}], as a loop
    transform: from chunk c on, every run trains with those values (a PBT member's, replayed on
    fresh seeds)."""

    def __init__(self, segments: list[dict]):
        self.segments = sorted(segments, key=lambda s: s["from_chunk"])

    @classmethod
    def load(cls, path: str) -> Schedule:
        try:
            with open(path) as f:
                data = json.load(f)
        except OSError as e:
            raise PBTError(f"cannot read --pbt-schedule {path}: {e.strerror or e}") from None
        except ValueError:
            data = None
        segments = data.get("schedule") if isinstance(data, dict) else data
        if not (isinstance(segments, list) and segments
                and all(isinstance(s, dict) and isinstance(s.get("from_chunk"), int)
                        for s in segments)):
            raise PBTError(f"--pbt-schedule {path}: not a PBT schedule (a pbt_schedule.json "
                           "of a --pbt run)")
        return cls(segments)

    def initial(self) -> dict:
        return {k: v for k, v in self.segments[0].items() if k != "from_chunk"}

    def __call__(self, info, states):
        """After chunk `info.index`: the values that hold from the next chunk on."""
        nxt = [s for s in self.segments if s["from_chunk"] == info.index + 1]
        if not nxt:
            return states
        runs = next(iter(states.hp.values())).shape[0]
        return set_hp(states, {k: np.full(runs, v, np.float32) for k, v in nxt[0].items()
                               if k != "from_chunk"})
