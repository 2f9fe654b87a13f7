"""Shared test helpers: train a small config through the library path and evaluate it."""

import dataclasses

import numpy as np

from jaxrl.config import RunConfig, algo_config_class, preset
from jaxrl.run import train


def train_eval(algo, env_id, total_steps=None, num_seeds=4, seed=0, eval_episodes=16, **overrides):
    """Returns (per-seed greedy eval returns, summary)."""
    cfg_cls = algo_config_class(algo)
    names = {f.name for f in dataclasses.fields(cfg_cls)}
    pre = preset(algo, env_id)
    values = {k: v for k, v in pre.items() if k in names}
    values.update(overrides)
    # A preset's env params too, as the CLI applies them (jaxrl.flags.parse_args).
    run = RunConfig(algo=algo, env=env_id, num_seeds=num_seeds, seed=seed,
                    total_steps=total_steps or pre["total_steps"], eval_episodes=eval_episodes,
                    env_params=dict(pre.get("env_params", {})))
    summary = train(run, cfg_cls(**values), quiet=True)
    return np.array(summary["eval_return_per_seed"]), summary
