"""Population-based training: the exploit's copy, the explore's bounds and scales, the plan's
ranking, one compile for a whole run, a resumed run bit for bit, a population that finds what
a grid misses on CartPole, and its best member's schedule replayed as fixed settings."""

import json
import math
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import envs
from jaxrl import checkpoint, loop, pbt
from jaxrl.agents import a2c, dqn
from jaxrl.config import RunConfig
from jaxrl.run import train


def _leaves_equal(a, b):
    if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
        a, b = jax.random.key_data(a), jax.random.key_data(b)
    return np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("agent", ["a2c", "dqn"])
def test_exploit_copies_every_leaf_of_the_source_and_changes_nothing_else(agent):
    env, params = envs.make("CartPole-v1")
    if agent == "a2c":
        algo = a2c.make(env, params, a2c.A2CConfig(num_envs=4, normalize_rewards=True,
                                                   normalize_obs=True))
    else:  # a replay buffer and target network in the state
        algo = dqn.make(env, params, dqn.DQNConfig(num_envs=4, buffer_size=64,
                                                   learning_starts=8, batch_size=8))
    trainer = loop.make_train(algo, 4, 3)
    states = trainer.init(jax.random.key(0))
    states, _ = jax.jit(trainer.chunk)(states)  # runs apart after some training
    parents, copied = np.array([2, 1, 2, 0]), np.array([True, False, False, True])
    new = pbt.copy_states(states, parents, copied, 7)
    keys = 0
    for (path, old), leaf in zip(jax.tree_util.tree_flatten_with_path(states)[0],
                                 jax.tree.leaves(new)):
        is_key = jax.dtypes.issubdtype(old.dtype, jax.dtypes.prng_key)
        keys += is_key
        for r in (1, 2):  # not copied: every leaf as it was, keys included
            assert _leaves_equal(leaf[r], old[r]), (jax.tree_util.keystr(path), r)
        for r in (0, 3):  # copied: the source's leaf exactly, but its keys folded apart
            same = _leaves_equal(leaf[r], old[parents[r]])
            assert same != is_key, (jax.tree_util.keystr(path), r)
    assert keys >= 1  # the agent's key at least
    # the copies draw apart from their sources: the next chunk differs
    after, _ = jax.jit(trainer.chunk)(new)
    assert any(not np.array_equal(np.asarray(x[0]), np.asarray(x[2]))
               for x in jax.tree.leaves(after.params))


def test_the_plan_copies_the_bottom_from_the_top_of_each_seeds_population():
    # 4 members x 2 seeds: run r = member * 2 + seed. Seed 0 scores members 10, 30, 20, 40;
    # seed 1: 5, NaN (no episode), 1, 9.
    scores = np.array([10, 5, 30, np.nan, 20, 1, 40, 9], float)
    parents, copied = pbt.exploit_plan(scores, 4, 2, 0.25, np.random.default_rng(0))
    # one bottom member per population copies its top one: seed 0 member 0 <- member 3
    # (run 0 <- run 6); seed 1 the NaN member 1 <- member 3 (run 3 <- run 7)
    assert parents.tolist() == [6, 1, 2, 7, 4, 5, 6, 7]
    assert copied.tolist() == [True, False, False, True, False, False, False, False]
    # a tie copies nothing; a population with no score copies nothing
    flat, _ = pbt.exploit_plan(np.array([3.0, 3.0, 3.0, 3.0]), 4, 1, 0.5,
                               np.random.default_rng(0))
    assert flat.tolist() == [0, 1, 2, 3]
    none, _ = pbt.exploit_plan(np.full(4, np.nan), 4, 1, 0.5, np.random.default_rng(0))
    assert none.tolist() == [0, 1, 2, 3]


def test_explore_stays_in_bounds_and_on_its_scale():
    lr = pbt.Space("lr", 1e-4, 1e-2, "log")
    gamma = pbt.Space("gamma", 0.9, 0.999, "one_minus_log")
    coef = pbt.Space("c", -1.0, 1.0, "linear")
    assert lr.perturb(1e-3, 1.25) == pytest.approx(1.25e-3)
    assert lr.perturb(9e-3, 1.25) == pytest.approx(1e-2)  # clipped to the range
    assert gamma.perturb(0.99, 0.8) == pytest.approx(1 - 0.01 * 0.8)  # on 1 - gamma
    assert gamma.perturb(0.9985, 0.5) == pytest.approx(0.999)  # 0.99925, clipped
    assert coef.perturb(0.0, 1.25) == pytest.approx(0.5)  # (f - 1) of the range's width
    # grids are even on the scale: a geometric one for lr, on 1 - gamma for gamma
    g = lr.grid(3)
    assert g == pytest.approx([1e-4, 1e-3, 1e-2])
    assert [1 - x for x in gamma.grid(2)] == pytest.approx([0.1, 0.001], rel=1e-4)  # float32
    rng = np.random.default_rng(0)
    for sp in (lr, gamma, coef):
        xs = [sp.sample(rng) for _ in range(2000)]
        assert min(xs) >= sp.low and max(xs) <= sp.high
        u = sp.to_u(np.array(xs))  # uniform on the scale: its mean is the range's middle
        assert float(u.mean()) == pytest.approx((sp.to_u(sp.low) + sp.to_u(sp.high)) / 2,
                                                abs=0.05 * abs(sp.to_u(sp.high) - sp.to_u(sp.low)))
    hp = {"lr": 1e-3, "gamma": 0.99, "c": 0.0, "other": 5.0}
    for _ in range(200):
        hp = pbt.explore(hp, [lr, gamma, coef], (0.8, 1.25), 0.25, rng)
        assert lr.low <= hp["lr"] <= lr.high and gamma.low <= hp["gamma"] <= gamma.high
        assert coef.low <= hp["c"] <= coef.high and hp["other"] == 5.0


def test_the_search_space_defaults_and_checks():
    space = {sp.name: sp for sp in pbt.search_space(a2c.A2CConfig())}
    assert set(space) == {"lr", "ent_coef", "gamma", "gae_lambda"}
    assert (space["lr"].low, space["lr"].high, space["lr"].scale) == pytest.approx(
        (7e-5, 7e-3, "log"))  # A2C's default lr 7e-4, x/10..10x
    assert space["gamma"].scale == "one_minus_log"
    assert space["gamma"].low == pytest.approx(0.9) and space["gamma"].high == pytest.approx(0.999)
    with pytest.raises(pbt.PBTError, match="not one"):
        pbt.search_space(a2c.A2CConfig(), fields=("num_envs",))
    with pytest.raises(pbt.PBTError, match="LOW < HIGH"):
        pbt.search_space(a2c.A2CConfig(), ranges={"lr": (0.1, 0.01)})


def _run(tmp, name, **kw):
    run = RunConfig(algo="a2c", total_steps=7_680, chunk_updates=4, checkpoint_every=1,
                    keep_checkpoints=20, eval_episodes=2, pbt=4, pbt_interval=2, num_seeds=2,
                    pbt_fields=("lr", "ent_coef"), **kw)
    out = tmp / name
    os.makedirs(out)
    return run, out


def test_a_pbt_run_compiles_once_and_resumes_bit_for_bit(tmp_path, capsys):
    cfg = a2c.A2CConfig(num_envs=8, rollout_len=8, normalize_rewards=True)
    run, base = _run(tmp_path, "base")
    summary = train(run, cfg, out_dir=str(base))  # 30 chunks of 256 steps, 14 exploits
    assert summary["compiles"] == 1
    assert summary["pbt"]["exploits"] == 14
    assert "first exploit" not in capsys.readouterr().err
    rows = list(open(base / "pbt.csv"))
    assert len(rows) == 1 + 14 * 8  # a row per run per exploit
    ckpts = checkpoint.list_checkpoints(str(base / "checkpoints"))
    with open(ckpts[-1], "rb") as f:
        final = f.read()
    # The same run in a process that dies, as a killed one does (os._exit: no cleanup), while
    # writing the checkpoint of chunk 23, an exploit's chunk: its population's host state is
    # already on disk, its checkpoint is not, so the resume must take chunk 22's of both.
    cut = tmp_path / "cut"
    script = ("import pathlib, sys; sys.path.insert(0, sys.argv[1]); import test_pbt; "
              "from jaxrl.agents import a2c; from jaxrl.run import train; "
              "run, _ = test_pbt._run(pathlib.Path(sys.argv[2]), 'cut'); "
              "train(run, a2c.A2CConfig(num_envs=8, rollout_len=8, normalize_rewards=True), "
              "out_dir=sys.argv[2] + '/cut')")
    died = subprocess.run([sys.executable, "-c", script, os.path.dirname(__file__),
                           str(tmp_path)], env=dict(os.environ, JAXRL_CRASH_IN_CHECKPOINT="23"),
                          capture_output=True, text=True, timeout=300)
    assert died.returncode == 3, died.stderr  # died mid-write of checkpoint 23
    ckpt_dir = str(cut / "checkpoints")
    assert checkpoint.chunk_of(checkpoint.list_checkpoints(ckpt_dir)[-1]) == 22
    assert os.path.exists(pbt.PBT.sidecar(ckpt_dir, 23))
    train(run, cfg, out_dir=str(cut), resume=True)
    with open(checkpoint.list_checkpoints(str(cut / "checkpoints"))[-1], "rb") as f:
        assert f.read() == final
    assert open(cut / "pbt.csv").read() == open(base / "pbt.csv").read()
    # every checkpoint kept has its host state beside it
    for path in checkpoint.list_checkpoints(str(cut / "checkpoints")):
        assert os.path.exists(pbt.PBT.sidecar(str(cut / "checkpoints"), checkpoint.chunk_of(path)))


def test_a_run_that_ends_before_its_first_exploit_says_so_and_its_record_too(capsys):
    # 3 chunks under an interval of 5: the population never copies a member, so its "best
    # member" is the best of members trained apart. The CLI says so in one line, and the
    # results record and page carry the exploit count.
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))
    import records
    import report

    run = RunConfig(algo="a2c", total_steps=768, chunk_updates=4, eval_episodes=2, pbt=2,
                    pbt_interval=5, num_seeds=1, pbt_fields=("lr",))
    summary = train(run, a2c.A2CConfig(num_envs=8, rollout_len=8), quiet=True)
    assert summary["pbt"]["exploits"] == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "exploit" in line]
    assert err == ["jaxrl: --pbt 2: the run ended before its first exploit (every 5 chunks): "
                   "its best member is the best of 2 members trained apart, not a PBT search; "
                   "a smaller --chunk-updates or --pbt-interval gives the population exploits"]
    (record,) = records.training_records(summary, run, "python -m jaxrl.train --pbt 2")
    assert record["pbt"] == {"members_per_seed": 2, "interval_chunks": 5, "exploits": 0}
    assert records.problems(record) == []
    assert report._config(record).startswith("PBT best of 2 members, no exploit")
    record["pbt"]["exploits"] = 3
    assert report._config(record).startswith("PBT best of 2 members, 3 exploits")


def test_a_population_finds_what_the_same_grid_misses_and_its_schedule_replays(tmp_path):
    # A2C on CartPole, learning rates spanning 1e-5..1e-1 on 8 members: as a plain sweep, 3 of
    # the 8 reached 500 on this CPU (1e-5: 154, 0.1: 9); as a population the best member (by
    # its training episodes) is greedy 500 and all 8 end there.
    from jaxrl.flags import parse_args

    lrs = ",".join(f"{x:.3g}" for x in np.geomspace(1e-5, 0.1, 8))
    run, cfg, _ = parse_args(["--algo", "a2c", "--sweep", f"lr={lrs}", "--total-steps",
                              "300000", "--eval-episodes", "8"])
    grid = train(run, cfg)
    reached = [m["eval_return_mean"] >= 475 for m in grid["sweep"]]
    assert sum(reached) <= 4, grid["sweep"]  # most members of the grid fall short

    out = tmp_path / "pbt"
    os.makedirs(out)
    run, cfg, _ = parse_args(["--algo", "a2c", "--pbt", "8", "--pbt-fields", "lr",
                              "--pbt-range", "lr=1e-5,0.1", "--total-steps", "300000",
                              "--eval-episodes", "8", "--out", str(out)])
    initial = [m["lr"] for m in pbt.initial_members(pbt.search_space(cfg, ("lr",),
                                                                     {"lr": (1e-5, 0.1)}), 8, 0)]
    assert initial == pytest.approx(list(np.geomspace(1e-5, 0.1, 8)))  # the grid's values
    population = train(run, cfg, out_dir=str(out))
    assert population["compiles"] == 1
    best = population["pbt"]["best_member_eval_return_per_seed"][0]
    assert best >= 475, population["pbt"]
    for name in ("pbt.csv", "pbt.png", "pbt_schedule.json", "pbt_best_config.json"):
        assert os.path.getsize(out / name) > 0

    # The best member's schedule replayed as fixed settings: every chunk trains with the
    # values the schedule holds for it (read from the states the chunk ran with).
    with open(out / "pbt_schedule.json") as f:
        segments = json.load(f)["schedule"]
    seen = []
    run, cfg, _ = parse_args(["--config", str(out / "pbt_best_config.json"), "--num-seeds",
                              "2", "--seed", "5", "--eval-episodes", "8"])
    assert run.pbt == 0 and run.pbt_schedule.endswith("pbt_schedule.json")
    replay = train(run, cfg, callbacks=[lambda info, states: seen.append(
        (info.index, np.asarray(states.hp["lr"]).tolist()))])
    for chunk, lrs_now in seen:
        want = [s for s in segments if s["from_chunk"] <= chunk][-1]["lr"]
        assert lrs_now == [pytest.approx(want, rel=1e-7)] * 2, (chunk, want)
    assert len(seen) == 21 and not math.isnan(replay["eval_return_per_seed"][0])
    # Its results record carries the schedule it replayed, and is not the preset's.
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))
    import records
    import report

    (record,) = records.training_records(replay, run, "python -m jaxrl.train --config c.json")
    assert record["schedule"] == segments and records.problems(record) == []
    assert report._config(record).startswith(f"a PBT member's schedule replayed ({len(segments)}")
    eight = {**record, "seeds": 8, "return_per_seed": [1.0] * 8, "sampled_return_per_seed": None,
             "success_per_seed": None}  # the README's table takes records of >= 4 seeds
    plain = {k: v for k, v in eight.items() if k != "schedule"}
    assert "| a2c |" in report.readme_table([("x", plain)])
    assert "| a2c |" not in report.readme_table([("x", eight)])
    assert records.problems({**record, "schedule": [{"lr": 1.0}]}) == [
        "schedule must be a list of settings, each with its from_chunk"]


def test_a_scorer_ranks_the_members_in_place_of_their_training_episodes():
    # 4 members, 1 seed, an exploit every chunk. The training episodes rank member 0 first and
    # member 3 last; the scorer (held-out greedy episodes) the other way round.
    env, params = envs.make("CartPole-v1")
    cfg = a2c.A2CConfig(num_envs=4)
    algo = a2c.make(env, params, cfg)
    states = loop.make_train(algo, 4, 1).init(jax.random.key(0))
    space = pbt.search_space(cfg, fields=("lr",))
    hp = {"lr": np.full(4, 7e-4, np.float32)}
    calls = []

    def scorer(chunk, st):
        calls.append(chunk)
        return np.array([1.0, 2.0, 3.0, 4.0]) + 10 * chunk

    population = pbt.PBT(space, 4, 1, hp, interval=1, fraction=0.25, perturb=(0.8, 1.25),
                         resample=0.0, seed=0, scorer=scorer)
    training = {"return_sum": np.array([40.0, 30.0, 20.0, 10.0]), "episodes": np.ones(4)}
    info = loop.ChunkInfo(index=0, num_chunks=2, env_steps=0, wall_time=0.0, metrics=training)
    population(info, states)
    rows = population.rows
    assert [r["score"] for r in rows] == [1.0, 2.0, 3.0, 4.0]
    assert [r["parent"] for r in rows] == [3, 1, 2, 3]  # the scorer's last copies its first
    # the last chunk is scored too (no exploit), and the best member is the scorer's pick
    last = loop.ChunkInfo(index=1, num_chunks=2, env_steps=0, wall_time=0.0, metrics=training,
                          last=True)
    population(last, states)
    assert calls == [0, 1] and len(population.rows) == 4
    assert population.best_runs() == [3]
    # without a scorer, the same training episodes rank the other way
    plain = pbt.PBT(space, 4, 1, hp, interval=1, fraction=0.25, perturb=(0.8, 1.25),
                    resample=0.0, seed=0)
    plain(info, states)
    assert [r["parent"] for r in plain.rows] == [0, 1, 2, 0]


def test_pbt_eval_episodes_scores_each_member_by_its_own_greedy_episodes(tmp_path):
    # Each exploit's pbt.csv score is the mean return of 3 greedy episodes of that member's
    # policy as the chunk left it (seen by a callback before the exploit), on the chunk's own
    # selection keys: evaluated again here, they give the same numbers.
    from jaxrl import episodes
    from jaxrl.run import selection_key

    run = RunConfig(algo="a2c", total_steps=6_144, chunk_updates=8, eval_episodes=2, pbt=4,
                    pbt_interval=2, num_seeds=1, pbt_fields=("lr",), pbt_eval_episodes=3)
    cfg = a2c.A2CConfig(num_envs=8, rollout_len=8)
    seen = {}

    def keep(info, states):
        seen[info.index] = jax.device_get(jax.vmap(algo.policy_params)(states))

    env, env_params = envs.make("CartPole-v1")
    algo = a2c.make(env, env_params, cfg, total_steps=run.total_steps)
    summary = train(run, cfg, out_dir=str(tmp_path), callbacks=[keep])
    assert summary["compiles"] == 1
    assert summary["pbt"]["scored_by"] == "3 greedy episodes per member"
    import csv

    rows = list(csv.DictReader(open(tmp_path / "pbt.csv")))
    chunks = sorted({int(r["chunk"]) for r in rows})
    assert chunks == [1, 3, 5, 7, 9]  # 12 chunks, an exploit after every second but the last
    for chunk in chunks:
        result = episodes.evaluate_params(algo, env, env_params, seen[chunk],
                                          selection_key(run, chunk), 3, populations=1)
        expected = np.asarray(result.returns).mean(axis=1)
        scores = [float(r["score"]) for r in rows if int(r["chunk"]) == chunk]
        np.testing.assert_allclose(scores, expected, rtol=1e-6)
    # greedy CartPole returns are whole numbers of steps: a mean of 3 is a multiple of 1/3
    assert all(abs(3 * float(r["score"]) - round(3 * float(r["score"]))) < 1e-3 for r in rows)
    # the config that replays the best member's schedule is a plain run: no population to rank
    from jaxrl.flags import parse_args

    replay, _, _ = parse_args(["--config", str(tmp_path / "pbt_best_config.json")])
    assert (replay.pbt, replay.pbt_eval_episodes) == (0, 0) and replay.pbt_schedule


def test_a_populations_members_are_scored_on_the_same_episodes():
    """With populations P, run r plays population r % P's episodes: one policy scores the same
    in every member of a population and differently across populations, each population's
    episodes being the plain evaluation's episodes of that seed."""
    import types

    import jax.numpy as jnp

    from jaxrl import episodes

    env, params = envs.make("Pendulum-v1")
    zero = types.SimpleNamespace(act=lambda p, obs, key, greedy: jnp.zeros((1,)))
    runs = {"w": jnp.zeros((6, 1))}  # 3 members x 2 populations
    key = jax.random.key(7)
    common = np.asarray(episodes.evaluate_params(zero, env, params, runs, key, 3,
                                                 populations=2).returns)
    plain = np.asarray(episodes.evaluate_params(zero, env, params, {"w": jnp.zeros((2, 1))},
                                                key, 3).returns)
    for r in range(6):
        np.testing.assert_array_equal(common[r], plain[r % 2])
    assert not np.allclose(common[0], common[1])
    own = np.asarray(episodes.evaluate_params(zero, env, params, runs, key, 3).returns)
    assert not np.allclose(own[0], own[2])  # without populations each run has its own


def test_pbt_eval_episodes_needs_a_population(capsys):
    from jaxrl.train import main

    assert main(["--pbt-eval-episodes", "4", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["jaxrl.train: error: --pbt-eval-episodes ranks the members of a --pbt "
                   "population: give --pbt N too"]
