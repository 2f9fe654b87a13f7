"""The benchmark scripts' --quick modes run, so the scripts never rot."""

import os
import sys

import pytest
from pytest import approx

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))


def test_a3c_vs_a2c_quick():
    import a3c_vs_a2c

    results = a3c_vs_a2c.main(["--quick", "--envs", "CartPole-v1"])
    runs = {r["algo"]: r for r in results["runs"]}
    assert set(runs) == {"a3c", "a2c"}
    assert runs["a3c"]["steps_per_s"] > 0 and runs["a2c"]["steps_per_s"] > 0
    # K=4 actors pulling after their own push: mean staleness K-1 = 3; A2C has none.
    assert 2.0 <= runs["a3c"]["staleness_mean"] <= 4.0
    assert runs["a2c"]["staleness_mean"] == 0.0


def test_env_throughput_quick(tmp_path):
    import env_throughput

    png = tmp_path / "throughput.png"
    results = env_throughput.main(["--quick", "--envs", "CartPole-v1,Pendulum-v1",
                                   "--plot", str(png)])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the plot of steps/s against batch
    rows = results["rows"]
    assert {r["env"] for r in rows} == {"CartPole-v1", "Pendulum-v1"}
    assert all(r["ours"]["steps_per_s"] > 0 for r in rows)
    assert rows[0]["gymnasium_single"]["steps_per_s"] > 0  # gymnasium is a dependency


def test_lander_throughput_quick():
    import lander_throughput

    results = lander_throughput.main(["--quick", "--envs", "LunarLander-v3"])
    (row,) = results["rows"]
    assert row["ours"]["steps_per_s"] > 0 and row["ours"]["finite"]
    assert results["gymnasium"]["LunarLander-v3"]["single"]["steps_per_s"] > 0


def test_classic_control_quick():
    import classic_control

    results = classic_control.main(["--quick", "--pairs", "CartPole-v1"])
    (row,) = results["rows"]
    assert row["env"] == "CartPole-v1" and row["seeds"] == 2
    assert 0.0 <= row["eval_success_median"] <= 1.0 and row["train_s_with_compile"] > 0
    assert 0.0 <= row["ratio_first_100_median"] <= 1.0


def test_train_throughput_quick():
    import train_throughput

    results = train_throughput.main(["--quick", "--cases", "ppo"])
    rows = results["rows"]
    assert [r["seeds"] for r in rows] == [1, 2]
    assert all(r["ours"]["steps_per_s"] > 0 and r["ours"]["raw_env_steps_per_s"] > 0 for r in rows)
    assert all(r["rejax"] is None for r in rows)  # --quick skips the peer


def test_rejax_peer_is_skipped_cleanly_where_it_is_not_installed(tmp_path):
    import importlib.util

    import pytest
    import train_throughput

    if importlib.util.find_spec("rejax") is not None:
        pytest.skip("rejax is installed here")
    assert train_throughput.run_rejax("ppo", "CartPole-v1", 1, str(tmp_path), 100) is None


def test_sharding_overhead_quick():
    import sharding_overhead

    (row,) = sharding_overhead.main(["--quick"])["rows"]
    assert row["plain_steps_per_s"] > 0 and row["sharded_steps_per_s"] > 0 and row["devices"] >= 1


def test_landers_moving_average_to_the_solve_line_by_hand():
    import landers
    import numpy as np

    from jaxrl.loop import ChunkInfo

    def chunk(i, episodes, mean):
        e = np.array(episodes, float)
        return ChunkInfo(i, 4, (i + 1) * 1000, 0.0,
                         {"episodes": e, "return_sum": e * np.array(mean, float)})

    # Seed 0: 60 episodes at 100, then 60 at 250 -> window of the newest >= 100: 120 episodes,
    # mean 175 (< 200); then 60 at 300 -> newest 120 episodes: (60*250 + 60*300) / 120 = 275.
    # Seed 1 never gets there.
    history = [chunk(0, [60, 60], [100, 0]), chunk(1, [60, 60], [250, 0]),
               chunk(2, [60, 60], [300, 0])]
    assert landers.episodes_to_solve(history, 200.0) == [(180, 3000), None]
    # Mars: a landing rate. Seed 0 lands 30 of 60, then 60 of 60 -> newest 120: 90 / 120 =
    # 0.75 >= 0.6 at 120 episodes; seed 1 lands 40 of 100 twice (0.4) and never gets there,
    # though its mean return (hovering on the flag) of 400 passes a return line of 200.
    def landings(i, episodes, landed):
        e = np.array(episodes, float)
        return ChunkInfo(i, 4, (i + 1) * 1000, 0.0, {"episodes": e, "return_sum": 400 * e,
                                                      "successes": np.array(landed, float)})

    mars = [landings(0, [60, 100], [30, 40]), landings(1, [60, 100], [60, 40])]
    assert landers.solve_line("MarsLander-v0") == ("successes", 0.6, "landing rate")
    assert landers.episodes_to_solve(mars, 0.6, metric="successes") == [(120, 2000), None]
    assert landers.episodes_to_solve(mars, 200.0) == [(120, 2000), (100, 1000)]


def test_landers_splits_a_sweep_into_one_row_per_member():
    import landers
    import numpy as np

    from jaxrl.loop import ChunkInfo

    # 2 members x 2 seeds, member-major: runs 0, 1 are lr=1e-3; runs 2, 3 are lr=3e-4. Only run
    # 3 reaches the line (its 120 episodes average 250).
    e = np.full(4, 120.0)
    history = [ChunkInfo(0, 1, 5000, 0.0, {"episodes": e,
                                          "return_sum": e * np.array([0, 0, 0, 250.0])})]
    summary = {"history": history, "eval_return_per_seed": [10.0, 30.0, 100.0, 260.0],
               "eval_success_rate_per_seed": [0.0, 0.1, 0.5, 1.0],
               "eval_time_limit_rate_per_seed": [1.0, 0.9, 0.2, 0.0],
               "eval_endings_per_seed": {"landed": [0.0, 0.1, 0.5, 1.0],
                                         "crashed": [0.0, 0.0, 0.3, 0.0],
                                         "time_limit": [1.0, 0.9, 0.2, 0.0]},
               "sweep": [{"lr": 1e-3, "eval_return_mean": 20.0}, {"lr": 3e-4}],
               "env_steps_per_seed": 5000, "stopped_by_time_limit": True,
               "train_seconds": 12.0, "compile_seconds": 2.0}
    sampled = ([1.0, 2.0, 3.0, 5.0], [0.0, 0.2, 0.3, 0.4])
    a, b = landers.member_rows(summary, "a2c", "LunarLander-v3", 2, 10, sampled)
    assert a["sampled_return_per_seed"] == [1.0, 2.0] and b["sampled_return_median"] == 4.0
    assert a["sampled_successes_per_seed"] == [0, 2] and b["sampled_successes_per_seed"] == [3, 4]
    assert landers.member_rows(summary, "dqn", "LunarLander-v3", 2, 10)[0][
        "sampled_return_median"] is None
    assert a["sweep"] == {"lr": 1e-3} and b["sweep"] == {"lr": 3e-4}
    assert a["eval_return_per_seed"] == [10.0, 30.0] and b["eval_return_median"] == 180.0
    assert a["successes_per_seed"] == [0, 1] and b["successes_median"] == 7.5
    assert a["at_time_limit_per_seed"] == [10, 9] and b["at_time_limit_median"] == 1.0
    assert b["endings_per_seed"] == {"landed": [5, 10], "crashed": [3, 0], "time_limit": [2, 0]}
    assert a["crashed_median"] == 0.0 and b["crashed_median"] == 1.5
    assert (a["seeds_solved"], b["seeds_solved"]) == (0, 1) and b["steps_to_solve_median"] == 5000
    assert a["train_s_without_compile"] == 10.0 and a["stopped_by_time_limit"]
    assert a["best_policy"] is None  # no --keep-best
    # --keep-best: each member's seeds' best chunks and their evaluation, split the same way.
    summary["best_policy"] = {"chunks": [3, 1, 0, 2], "env_steps_per_seed": [4, 2, 1, 3],
                              "eval_success_rate_per_seed": [0.2, 0.4, 0.6, 0.9],
                              "eval_return_per_seed": [50.0, 70.0, 150.0, 250.0]}
    a, b = landers.member_rows(summary, "a2c", "LunarLander-v3", 2, 10, sampled)
    assert a["best_policy"] == {"chunk_per_seed": [3, 1], "env_steps_per_seed": [4, 2],
                                "successes_per_seed": [2, 4], "successes_median": approx(3.0),
                                "eval_return_per_seed": [50.0, 70.0], "eval_return_median": 60.0}
    assert b["best_policy"]["successes_per_seed"] == [6, 9]
    assert b["best_policy"]["eval_return_median"] == 200.0
    # A PBT run (2 seeds' populations of 2, seed-major runs as the population orders them): one
    # row of each seed's best member, as its results record has, not the rows of runs 0 and 1.
    pbt = {**summary, "sweep": None, "pbt": {"best_run_per_seed": [3, 0]}}
    (p,) = landers.member_rows(pbt, "a2c", "LunarLander-v3", 2, 10, sampled)
    assert p["pbt_best_member"] and not a["pbt_best_member"] and p["sweep"] == {}
    assert p["eval_return_per_seed"] == [260.0, 10.0] and p["sampled_return_per_seed"] == [5.0, 1.0]
    assert p["successes_per_seed"] == [10, 0] and p["seeds_solved"] == 1
    assert p["best_policy"]["chunk_per_seed"] == [2, 3]


def test_landers_evaluates_a_policy_agent_with_sampled_actions_too():
    """A policy-gradient run gets a second evaluation with sampled actions; DQN does not.
    CartPole (not a lander) keeps it cheap: run_one takes any env."""
    import landers
    import numpy as np

    (row,) = landers.run_one("a2c", "CartPole-v1", 2, None, total_steps=2048, eval_episodes=4)
    assert len(row["sampled_return_per_seed"]) == 2 and len(row["sampled_successes_per_seed"]) == 2
    # The same policies, another way of acting: the returns are not the greedy ones.
    assert row["sampled_return_per_seed"] != row["eval_return_per_seed"]
    assert row["sampled_return_median"] == float(np.median(row["sampled_return_per_seed"]))


# benchmarks/landers.py runs in tests/test_lander_learning.py (one short run per lander).


def test_pendulum_optimum_quick():
    """The DP bound's greedy policy really swings up and balances: a coarse grid's rollouts score
    far above a random policy (about -1200) and beside the grid's own estimate."""
    import pendulum_optimum

    out = pendulum_optimum.main(["--grid", "64,41,11", "--episodes", "50"]) or {}
    assert out["return_mean"] > -200, out
    assert abs(out["return_mean"] - out["estimate_mean"]) < 25, out
    assert 0.5 < out["success_rate"] < 0.95, out


def test_pendulum_optimum_plays_the_episodes_a_runs_final_evaluation_plays(tmp_path, capsys):
    """--paired-seeds draws the starts of a run's final evaluation: a zero-torque policy scores
    the same returns, seed by seed, through the evaluation (`evaluate_params` on the run's
    evaluation key) and from the paired reset keys; --records compares a matching record."""
    import json
    import types

    import jax
    import jax.numpy as jnp
    import numpy as np
    import pendulum_optimum

    import envs
    from jaxrl import episodes
    from jaxrl.run import evaluation_key

    env, params = envs.make("Pendulum-v1")
    zero = types.SimpleNamespace(act=lambda p, obs, key, greedy: jnp.zeros((1,)))
    seeds, n, run_seed = 3, 4, 5
    evaluated = episodes.evaluate_params(zero, env, params, {"w": jnp.zeros((seeds, 1))},
                                         evaluation_key(run_seed), n).returns

    def played(k):
        _, state = env.reset(k, params)

        def step(carry, _):
            state, total = carry
            _, state, r, *_ = env.step_env(k, state, jnp.zeros((1,)), params)
            return (state, total + r), None

        return jax.lax.scan(step, (state, 0.0), None, length=200)[0][1]

    keys = pendulum_optimum.paired_reset_keys(seeds, n, run_seed)
    mine = jax.vmap(jax.vmap(played))(keys)
    np.testing.assert_allclose(np.asarray(mine), np.asarray(evaluated), rtol=1e-5)
    assert len(set(np.asarray(evaluated).ravel().round(3))) == seeds * n  # distinct episodes

    rec = {"algo": "sac", "env": "Pendulum-v1", "device": "cpu", "date": "2026-12-24",
           "command": f"python benchmarks/classic_control.py --seed {run_seed}", "seeds": seeds,
           "eval_episodes": n, "wall_seconds": 1.0, "success_per_seed": [0.5, 0.5, 0.5]}
    other = dict(rec, command="python benchmarks/classic_control.py")  # run seed 0: not paired
    path = tmp_path / "cc.json"
    path.write_text(json.dumps([rec, other]))
    out = pendulum_optimum.main(["--grid", "64,41,11", "--episodes", str(n), "--paired-seeds",
                                 str(seeds), "--run-seed", str(run_seed), "--records", str(path)])
    (row,) = out["records"]
    dp = np.asarray(out["success_per_seed"])
    expected = 0.5 / np.maximum(dp, 1e-9)
    np.testing.assert_allclose(row["ratio_per_seed"], expected.round(4), rtol=1e-6)
    assert row["ratio_median"] == float(np.median(expected))
    # A file that is not a list of records is one error line, not a traceback.
    for text in ('{"env": "Pendulum-v1"}', "[1, 2]", "not json"):
        path.write_text(text)
        with pytest.raises(SystemExit) as e:
            pendulum_optimum.main(["--paired-seeds", "2", "--records", str(path)])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert ": error: --records: " in err[-1] and err[0].startswith("usage: ")
        assert "is not a results file" in err[-1] and "Traceback" not in "".join(err)


def test_env_throughput_writes_a_record_per_size_measured_against_gymnax(tmp_path):
    """Each size with a gymnax figure becomes a throughput record (ratio ours / gymnax) that
    the schema accepts and the results page renders; a size without one (gymnax missing) none."""
    import env_throughput
    import records
    import report

    rows = [{"env": "Acrobot-v1", "num_envs": 256, "ours": {"steps_per_s": 3.0e6},
             "gymnax": {"steps_per_s": 2.0e6}},
            {"env": "Acrobot-v1", "num_envs": 512, "ours": {"steps_per_s": 4.0e6},
             "gymnax": None}]
    (rec,) = env_throughput.env_records(rows, "python benchmarks/env_throughput.py", "a note",
                                        peer="gymnax 1.0.1")
    assert records.problems(rec) == [] and rec["kind"] == "throughput"
    assert (rec["ratio"], rec["ours_value"], rec["peer_value"]) == (1.5, 3.0e6, 2.0e6)
    assert "256 envs" in rec["what"] and rec["peer"] == "gymnax 1.0.1" and rec["note"] == "a note"
    assert env_throughput.env_records(rows[1:], "cmd") == []
    path = tmp_path / "env_throughput.json"
    records.append(str(path), [rec])
    page = report.render(records.load_all(str(tmp_path)))
    assert "| raw env steps/s, 256 envs, random actions, auto-reset | Acrobot-v1 |" in page
    assert "**1.50x**" in page


def test_atari_quick(tmp_path):
    import pytest

    pytest.importorskip("ale_py")
    import atari

    results = atari.main(["--quick", "--out", str(tmp_path)])
    (env_row,) = results["env"]
    assert env_row["ours"]["steps_per_s"] > 0 and env_row["ale_host"]["steps_per_s"] > 0
    assert env_row["ratio_vs_gymnasium"] > 0
    (train_row,) = results["train"]
    assert "failed" not in train_row, train_row
    assert train_row["frames"] >= 4 * 1024 and train_row["eval_episodes"] == 1
    assert (tmp_path / "pong" / "summary.json").exists()


def test_last_episodes_mean_weights_chunks_by_their_episodes(tmp_path):
    import atari

    path = tmp_path / "metrics.csv"
    path.write_text("chunk,episodes,episode_return\n0,50,-21\n1,0,nan\n2,60,-10\n3,40,0\n")
    # Newest first until 100 episodes: 40 x 0 + 60 x -10 = -600 over 100.
    assert atari.last_episodes_mean(str(path)) == -6.0
    assert atari.last_episodes_mean(str(path), episodes=150) == (-600 - 50 * 21) / 150


def test_profile_summary_of_a_hand_made_trace():
    """Two device lines (the busier one is read), a host line (ignored): counts, busy fraction
    and the ranking by total time, by hand."""
    import profile_lander

    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 7, "args": {"name": "Stream #7"}}]
    stream = [{"ph": "X", "pid": 1, "tid": 7, "name": n, "ts": ts, "dur": d}
              for n, ts, d in [("fusion_a", 0, 10), ("fusion_b", 20, 35), ("fusion_a", 60, 20),
                               ("inner", 65, 5)]]  # nested inside the last fusion_a
    other = [{"ph": "X", "pid": 1, "tid": 8, "name": "module", "ts": 0, "dur": 80}]
    host = [{"ph": "X", "pid": 2, "tid": 1, "name": h, "ts": 0, "dur": 5} for h in "abcd"]
    s = profile_lander.summarise(meta + stream + other + host, steps=3)
    assert s["line"] == "Stream #7" and s["kernels"] == 4 and s["kernels_per_step"] == 4 / 3
    assert s["span_us"] == 80 and s["busy_us"] == 65 and s["busy_fraction"] == 65 / 80
    assert s["event_us_sum"] == 70  # the nested event counts in the sum, not in the busy time
    assert [(k["name"], k["count"], k["total_us"]) for k in s["top"]] == [
        ("fusion_b", 1, 35), ("fusion_a", 2, 30), ("inner", 1, 5)]


def test_profile_lander_quick(tmp_path, monkeypatch):
    import tempfile

    import profile_lander

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    results = profile_lander.main(["--quick"])
    assert [r["num_envs"] for r in results["rows"]] == [16, 64]
    assert all(r["kernels"] > 0 and 0 < r["busy_fraction"] <= 1.0 for r in results["rows"])
    assert "fixed_us_per_step" in results
    assert not list(tmp_path.glob("jaxrl_profile_*"))  # its default trace folder is removed


def test_ant_refuses_extra_flags_that_its_own_flags_would_override(capsys):
    import ant
    import pytest

    for extra, own in (("--total-steps 400000000", "--steps"), ("--num-seeds=3", "--seeds")):
        with pytest.raises(SystemExit):
            ant.main(["--parts", "ppo", f"--extra={extra}"])
        assert f"would be overridden: use {own}" in capsys.readouterr().err


def test_learning_on_off_quick(tmp_path):
    import jax.numpy as jnp
    import learning_on_off
    import pytest

    hp = {k: jnp.float32(v) for k, v in
          {"lr": 1e-3, "actor_lr": 3e-4, "critic_lr": 1e-3, "gamma": 0.99, "tau": 0.005}.items()}
    assert {k: float(v) for k, v in learning_on_off.frozen(hp).items()} == approx(
        {"lr": 0.0, "actor_lr": 0.0, "critic_lr": 0.0, "gamma": 0.99, "tau": 0.005})
    # The third play's start: the end's params and counters, the start's keys and envs.
    import jax
    from flax import struct

    @struct.dataclass
    class S:
        params: jax.Array
        key: jax.Array
        env: jax.Array

    start = S(jnp.zeros(2), jax.random.key(1), jnp.ones(2))
    end = S(jnp.ones(2), jax.random.key(2), 2 * jnp.ones(2))
    again = learning_on_off.restart(end, start)
    assert again.params.tolist() == [1.0, 1.0] and again.env.tolist() == [1.0, 1.0]
    assert (jax.random.key_data(again.key) == jax.random.key_data(start.key)).all()
    out = tmp_path / "on_off.json"
    result = learning_on_off.main(["--quick", "--json", str(out)])
    assert out.exists() and (result["algo"], result["env"]) == ("a3c", "CartPole-v1")
    # 64 rounds of 4 actors x 2 envs x A3C's default t_max of 5 steps.
    assert result["updates"] == 64 and result["env_steps_per_seed"] == 64 * 4 * 2 * 5
    learning, still, after = result["learning"], result["frozen"], result["after"]
    # Learning moves every seed's policy; at rate 0 not one parameter moves, from the
    # checkpoint's params or from the learning play's last ones.
    assert all(m > 0 for m in learning["policy_change_per_seed"])
    assert still["policy_change_per_seed"] == after["policy_change_per_seed"] == [0.0, 0.0]
    # The third play starts from other params on the same envs and keys: other episodes.
    assert after["return_per_seed"] != still["return_per_seed"]
    for part in (learning, still, after):
        assert len(part["episodes_per_seed"]) == 2 and all(e > 0 for e in part["episodes_per_seed"])
        assert all(0.0 <= r <= 1.0 for r in part["success_rate_per_seed"])
        # CartPole pays 1 a step: a finished episode's mean return is at least 8 steps' worth.
        assert all(r >= 8.0 for r in part["return_per_seed"])
    with pytest.raises(SystemExit) as e:
        learning_on_off.main([str(tmp_path)])
    assert str(e.value) == f"learning_on_off.py: error: no config.json in {tmp_path}"


def test_ant_names_a_pbt_runs_best_members(monkeypatch, capsys):
    # A PBT run's summary evaluates every member; the script's output names each seed's best
    # member (its record holds that member alone). The training itself is stood in for: a real
    # one compiles the Ant's programs for most of a minute here.
    import ant

    import jaxrl.run

    summary = {"env_steps_per_seed": 100, "train_seconds": 2.0, "compile_seconds": 1.0,
               "steps_per_second": 50.0, "eval_return_per_seed": [1.0, 9.0], "history": [],
               "pbt": {"best_run_per_seed": [1]}}
    monkeypatch.setattr(jaxrl.run, "train", lambda run, cfg, **kw: summary)
    out = ant.main(["--parts", "ddpg", "--results", "", "--extra", "--pbt 2"])
    assert out["ddpg"]["pbt_best_run_per_seed"] == [1]
    assert "(PBT: each seed's best member is run [1])" in capsys.readouterr().out
    summary.pop("pbt")
    assert ant.main(["--parts", "ddpg", "--results", ""])["ddpg"]["pbt_best_run_per_seed"] is None


def test_bad_script_inputs_are_one_line_and_exit_2_before_any_work(capsys, monkeypatch):
    """What once ran the default parts for minutes before failing (ant.py --seeds 0), did
    nothing and exited 0 (ant.py --parts nope), or ended in a traceback (landers.py with a value
    the trainer refuses in --extra, lander_throughput.py --batches abc)."""
    import ant
    import lander_throughput
    import landers
    import pytest
    from common import run_script

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the inputs were checked")

    monkeypatch.setattr(ant, "adapter", no_work)
    monkeypatch.setattr(lander_throughput, "bench_gymnasium", no_work)
    cases = [
        (ant.main, ["--parts", "nope"], "ant.py", "unknown part 'nope'; choose from adapter, ppo, "
                                                  "a2c, ddpg, td3, sac, brax"),
        (ant.main, ["--seeds", "0"], "ant.py", "--seeds must be positive, got 0"),
        (landers.main, ["--seeds", "0", "--results", ""], "landers.py",
         "--seeds must be positive, got 0"),
        (landers.main, ["--quick", "--extra=--lr=-1"], "landers.py", "--lr must be > 0, got -1.0"),
        (lander_throughput.main, ["--batches", "abc"], "lander_throughput.py",
         "argument --batches: expects comma-separated integers, got 'abc'"),
    ]
    for main, argv, prog, want in cases:
        monkeypatch.setattr("sys.argv", [prog])
        with pytest.raises(SystemExit) as e:
            run_script(main, argv)
        assert e.value.code == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1] == f"{prog}: error: {want}", (argv, err)
        assert "Traceback" not in "\n".join(err)
