"""The best policy so far, per seed (`python -m jaxrl.train --keep-best`).

Some agents peak and then fall back: A2C and A3C on LunarLander, DDPG on the continuous Mars
lander. With `--keep-best`, each seed's training episodes of each chunk
are scored, and a seed whose chunk beats its best so far has its policy params
(`algo.policy_params`: what `act` needs) copied to the host and written, with the scores, to
RUN_DIR/best_policy.msgpack (atomically: a crash leaves the previous file). The end of the run
evaluates the best policies as well as the final ones (summary.json's "best_policy");
`python -m jaxrl.evaluate RUN_DIR --best` evaluates them again.

A chunk's score is (success rate, mean return) of the episodes that ended in it, compared in
that order: the success rate by the env's rule (`Env.success_rule`: a landing on Mars, return
>= 200 on LunarLander), 0 for an env without one, so a hovering Mars lander, paid well by the
spec's reward, never beats one that lands. The training episodes are the policy's own
(sampled actions, DQN's epsilon, DDPG's noise), not greedy test episodes: the choice sees
nothing the final evaluation measures. A chunk without a finished episode scores nothing.

Training episodes can flatter a policy that updates often: A3C on the Mars lander lands 58-61%
of its training episodes while it learns and 18-19% with its params frozen
(benchmarks/learning_on_off.py), since it adapts within an episode through its own pushes.
With `--keep-best-episodes N` each chunk's policy is scored instead by N greedy episodes of its
own, played with its params as they are at the chunk's end (`episode_scores` of them), on keys
drawn per chunk and never the final evaluation's, as a held-out evaluation (Stable-Baselines3's
EvalCallback) does; this costs an evaluation per chunk.
"""

from __future__ import annotations

import os

import jax
import numpy as np

FILE = "best_policy.msgpack"


def chunk_scores(metrics: dict, has_rule: bool) -> np.ndarray:
    """[S, 2] (success rate, mean return) of each seed's episodes in one chunk's metrics;
    -inf for a seed with none."""
    episodes = np.asarray(metrics["episodes"], np.float64).reshape(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ret = np.asarray(metrics["return_sum"], np.float64).reshape(-1) / episodes
        rate = (np.asarray(metrics["successes"], np.float64).reshape(-1) / episodes
                if has_rule and "successes" in metrics else np.zeros_like(ret))
    score = np.stack([rate, ret], axis=1)
    score[episodes <= 0] = -np.inf
    return score


def episode_scores(success, returns) -> np.ndarray:
    """[S, 2] (success rate, mean return) of evaluation episodes [S, episodes]: `success` the
    episodes' success flags (None for an env without a rule: rate 0), `returns` their
    returns."""
    returns = np.asarray(returns, np.float64)
    rate = np.zeros(returns.shape[0]) if success is None \
        else np.asarray(success, np.float64).mean(axis=1)
    return np.stack([rate, returns.mean(axis=1)], axis=1)


def beats(score: np.ndarray, best: np.ndarray) -> np.ndarray:
    """[S] bool: `score` is better than `best`, success rate first, then return."""
    return (score[:, 0] > best[:, 0]) | ((score[:, 0] == best[:, 0]) & (score[:, 1] > best[:, 1]))


def per_seed_where(mask: np.ndarray, a, b):
    """Per seed: the leaves of `a` where `mask` [S] is True, those of `b` elsewhere."""
    return jax.tree.map(
        lambda x, y: np.where(np.reshape(mask, (-1,) + (1,) * (np.ndim(x) - 1)), x, y), a, b)


def or_final(params, chunks, final):
    """The best params [S, ...], where a seed without a scored chunk (`chunks` -1) plays its
    final params `final`."""
    return final if params is None else per_seed_where(np.asarray(chunks) >= 0, params, final)


class BestPolicy:
    """A loop callback that keeps each seed's best policy params on the host (and in `path`).

    `template`: the policy params of a fresh init, [S, ...] (the structure a saved file is
    restored into on `--resume`). `scorer(index, params) -> [S, 2]`, if given, scores chunk
    `index`'s policy params [S, ...] (host arrays) in place of its training episodes;
    `scored_by` says how, for the summary."""

    def __init__(self, algo, has_rule: bool, template, path: str | None = None,
                 steps_per_chunk: int = 0, scorer=None, scored_by: str = "training episodes"):
        from jaxrl import checkpoint

        self.algo, self.has_rule, self.path = algo, has_rule, path
        self.steps_per_chunk = steps_per_chunk
        self.scorer, self.scored_by = scorer, scored_by
        num = jax.tree.leaves(template)[0].shape[0]
        self.params = None
        self.scores = np.full((num, 2), -np.inf)
        self.chunks = np.full(num, -1, np.int64)
        if path and os.path.exists(path):  # a resumed run carries on from its saved best
            from jaxrl.sharding import to_host

            params, extra = checkpoint.load_tree(path, jax.tree.map(to_host, template))
            self.params = params
            self.scores = np.asarray(extra["scores"], np.float64).reshape(num, 2)
            self.chunks = np.asarray(extra["chunks"], np.int64).reshape(num)

    def __call__(self, info, states):
        from jaxrl import checkpoint
        from jaxrl.sharding import policy_params_on_host

        now = None
        if self.scorer is None:
            score = chunk_scores(info.metrics, self.has_rule)
        else:
            now = policy_params_on_host(self.algo, states)
            score = np.asarray(self.scorer(info.index, now), np.float64)
        better = beats(score, self.scores)
        if not better.any():
            return
        # Every process gathers (a collective under jax.distributed); process 0 writes.
        if now is None:
            now = policy_params_on_host(self.algo, states)
        self.params = jax.tree.map(np.array, now) if self.params is None \
            else per_seed_where(better, now, self.params)
        self.scores = np.where(better[:, None], score, self.scores)
        self.chunks = np.where(better, info.index, self.chunks)
        if self.path and jax.process_index() == 0:
            checkpoint.save_tree(self.path, self.params, self.extra())

    def extra(self) -> dict:
        """The plain values saved beside the params (and reported in summary.json): each seed's
        chosen chunk, its env steps and its score (success rate and mean return of the episodes
        `scored_by` names)."""
        found = self.chunks >= 0
        return {
            "scored_by": self.scored_by,
            "scores": self.scores.tolist(),
            "chunks": self.chunks.tolist(),
            "env_steps_per_seed": [int((c + 1) * self.steps_per_chunk) if f else None
                                   for c, f in zip(self.chunks, found)],
            "score_success_rate_per_seed": [round(float(s), 4) if f else None
                                            for s, f in zip(self.scores[:, 0], found)],
            "score_return_per_seed": [round(float(s), 3) if f else None
                                      for s, f in zip(self.scores[:, 1], found)],
        }
