"""A hyper-parameter sweep is one vmapped program whose members equal separate runs."""

import dataclasses

import jax
import numpy as np

from jaxrl.agents import a2c
from jaxrl.config import RunConfig
from jaxrl.run import train

SWEEP = {"lr": [1e-3, 3e-4], "gamma": [0.99, 0.9]}


def test_a_2x2_sweep_of_4_seeds_compiles_once_and_equals_separate_runs():
    cfg = a2c.A2CConfig(num_envs=4, rollout_len=8)
    base = dict(algo="a2c", num_seeds=4, total_steps=6_400, chunk_updates=50, eval_episodes=2)
    swept = train(RunConfig(**base, sweep=SWEEP), cfg)
    assert swept["compiles"] == 1 and swept["num_runs"] == 16
    assert len(swept["sweep"]) == 4
    # The grid's first and last members (every value of both axes) against runs of their own;
    # the two in between would repeat the check at two more compiles.
    grid = [(lr, gamma) for lr in SWEEP["lr"] for gamma in SWEEP["gamma"]]
    for member in (0, len(grid) - 1):
        lr, gamma = grid[member]
        alone = train(RunConfig(**base), dataclasses.replace(cfg, lr=lr, gamma=gamma))
        for x, y in zip(jax.tree.leaves(swept["states"].params),
                        jax.tree.leaves(alone["states"].params), strict=True):
            np.testing.assert_allclose(np.asarray(x)[member * 4:(member + 1) * 4],
                                       np.asarray(y), rtol=1e-5, atol=1e-6)  # rounding
        assert swept["sweep"][member]["lr"] == lr and swept["sweep"][member]["gamma"] == gamma
