"""Results as data: every record follows the schema, and docs/results.md is what they render."""

from __future__ import annotations

import json
import os
import sys
import types

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

import records  # noqa: E402
import report  # noqa: E402


def test_every_record_follows_the_schema():
    all_records = records.load_all()
    assert all_records, "benchmarks/results/ holds no record"
    bad = {f"{name}: {r.get('algo')} on {r.get('env')}": records.problems(r)
           for name, r in all_records if records.problems(r)}
    assert not bad, bad
    for _, r in all_records:
        if r.get("kind") != "throughput":
            assert set(records.REQUIRED) <= set(r) <= set(records.REQUIRED) | set(records.OPTIONAL)


def test_results_page_is_generated_and_current():
    with open(report.OUT) as f:
        assert f.read() == report.render(records.load_all()), \
            "docs/results.md is stale: run python benchmarks/report.py"


def test_readme_results_table_is_current():
    with open(report.README) as f:
        readme = f.read()
    assert readme == report.with_readme_table(readme, report.readme_table(records.load_all())), \
        "README.md's results table is stale: run python benchmarks/report.py"


def test_the_readme_table_shows_preset_results_only():
    base = {"algo": "a2c", "env": "CartPole-v1", "env_params": {}, "device": "cpu",
            "date": "2026-12-20", "commit": "abc", "command": "python x.py", "seeds": 8,
            "env_steps_per_seed": 100, "wall_seconds": 1.5, "compile_seconds": 0.5,
            "eval_episodes": 4, "return_per_seed": [500.0] * 8, "sampled_return_per_seed": None,
            "success_per_seed": None}
    newer = {"date": "2026-12-21", "return_per_seed": [1.0], "seeds": 1}
    rows = [("a", base),
            ("b", {**base, **newer}),  # one seed: a probe
            ("c", {**base, **newer, "seeds": 8, "return_per_seed": [2.0] * 8,
                   "pbt": {"members_per_seed": 16, "interval_chunks": 2}}),
            ("d", {**base, **newer, "seeds": 8, "return_per_seed": [3.0] * 8,
                   "config": {"lr": 0.1}})]  # a sweep member
    table = report.readme_table(rows)
    assert "500.0" in table and "| 1.0" not in table and "2.0" not in table \
        and "3.0" not in table, table
    table = report.readme_table(rows + [("e", {**base, **newer, "seeds": 4,
                                               "return_per_seed": [7.0] * 4})])
    assert "7.0" in table and "500.0" not in table, table


def test_the_schema_check_catches_what_it_should():
    good = {"algo": "dqn", "env": "CartPole-v1", "env_params": {}, "device": "cpu",
            "date": "2026-12-23", "commit": "abc", "command": "python x.py", "seeds": 2,
            "env_steps_per_seed": 100, "wall_seconds": 1.5, "compile_seconds": 0.5,
            "eval_episodes": 4, "return_per_seed": [1.0, 2.0], "sampled_return_per_seed": None,
            "success_per_seed": [0.5, 1.0]}
    assert records.problems(good) == []
    assert records.problems({**good, "return_per_seed": [1.0]})  # 1 value for 2 seeds
    assert records.problems({**good, "success_per_seed": [0.5, 2.0]})  # not a fraction
    assert records.problems({**good, "date": "23/12/2026"})
    assert records.problems({**good, "surprise": 1})  # no key outside the schema
    assert records.problems({k: v for k, v in good.items() if k != "command"})
    # A greedy return may be missing only from a record carried over from the journal.
    assert records.problems({**good, "return_per_seed": None})
    assert records.problems({**good, "return_per_seed": None, "source": "journal"}) == []


def test_training_records_one_per_sweep_member(monkeypatch):
    monkeypatch.setattr(records, "device_name", lambda: "cpu")
    monkeypatch.setattr(records, "commit", lambda: "c0ffee")
    run = types.SimpleNamespace(algo="a2c", env="CartPole-v1", env_params={"gravity": 9.81},
                                num_seeds=2)
    summary = {"env_steps_per_seed": 1024, "train_seconds": 12.34, "compile_seconds": 5.67,
               "eval_episodes_per_seed": 8, "eval_return_per_seed": [10.0, 20.0, 30.0, 40.0],
               "eval_success_rate_per_seed": [0.0, 0.25, 0.5, 1.0],
               "sweep": [{"lr": 1e-3, "eval_return_mean": 15.0}, {"lr": 3e-3}]}
    got = records.training_records(summary, run, "python benchmarks/x.py --seeds 2",
                                   sampled_return_per_seed=[1.0, 2.0, 3.0, 4.0])
    assert [r["config"] for r in got] == [{"lr": 1e-3}, {"lr": 3e-3}]  # runs are member-major
    assert [r["return_per_seed"] for r in got] == [[10.0, 20.0], [30.0, 40.0]]
    assert [r["sampled_return_per_seed"] for r in got] == [[1.0, 2.0], [3.0, 4.0]]
    assert [r["success_per_seed"] for r in got] == [[0.0, 0.25], [0.5, 1.0]]
    assert got[0]["wall_seconds"] == 12.3 and got[0]["compile_seconds"] == 5.7
    assert got[0]["env_params"] == {"gravity": 9.81} and got[0]["seeds"] == 2
    assert all(records.problems(r) == [] for r in got)


def test_append_is_atomic_and_refuses_a_bad_record(tmp_path, monkeypatch):
    path = str(tmp_path / "r.json")
    good = {"algo": "dqn", "env": "CartPole-v1", "env_params": {}, "device": "cpu",
            "date": "2026-12-23", "commit": "abc", "command": "python x.py", "seeds": 1,
            "env_steps_per_seed": 100, "wall_seconds": 1.0, "compile_seconds": 0.5,
            "eval_episodes": 4, "return_per_seed": [1.0], "sampled_return_per_seed": None,
            "success_per_seed": None}
    records.append(path, [good])
    records.append(path, [good])
    with pytest.raises(ValueError, match="invalid"):
        records.append(path, [{**good, "seeds": 2}])
    with open(path) as f:
        assert json.load(f) == [good, good]
    assert os.listdir(tmp_path) == ["r.json"]  # no temporary file left behind


def test_the_page_renders_a_row_per_record():
    row = {"algo": "ppo", "env": "CartPole-v1", "env_params": {}, "device": "cpu",
           "date": "2026-12-23", "commit": "abc", "command": "python benchmarks/x.py",
           "seeds": 3, "env_steps_per_seed": 600_000, "wall_seconds": 30.0,
           "compile_seconds": 10.0, "eval_episodes": 8, "return_per_seed": [500.0, 480.0, 20.0],
           "sampled_return_per_seed": [500.0, 500.0, 100.0], "success_per_seed": [1.0, 0.5, 0.0]}
    text = report.render([("x.json", row)])
    line = next(x for x in text.splitlines() if x.startswith("| ppo |"))
    assert "| 480.0 [20.0, 500.0] | 500.0 [100.0, 500.0] | 50% [0%, 100%] | 600k |" in line
    assert "`python benchmarks/x.py`" in text and "## Classic control" in text
