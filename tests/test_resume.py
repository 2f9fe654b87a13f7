"""Checkpoints survive a crash: a killed run resumes to the same final state, bit for bit (CPU)."""

import os
import signal
import subprocess
import sys
import time

import jax

import envs
from jaxrl import checkpoint
from jaxrl.loop import make_train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARGS = ["--quiet", "--algo", "a2c", "--total-steps", "256000", "--chunk-updates", "25",
        "--checkpoint-every", "1", "--keep-checkpoints", "100", "--eval-episodes", "4",
        "--keep-best"]


def _cmd(*extra):
    return [sys.executable, "-m", "jaxrl.train", *extra]


def _env(**kw):
    return dict(os.environ, PYTHONPATH=ROOT, **kw)


def _final_checkpoint_bytes(run_dir):
    paths = checkpoint.list_checkpoints(os.path.join(run_dir, "checkpoints"))
    assert checkpoint.chunk_of(paths[-1]) == 79  # 80 chunks of 25 updates x 128 steps
    with open(paths[-1], "rb") as f:
        return f.read()


def _best_bytes(run_dir):
    with open(os.path.join(run_dir, "best_policy.msgpack"), "rb") as f:
        return f.read()


def _check_the_best_policy_is_its_best_chunks(run_dir):
    """--keep-best kept the policy params of the chunk with the best training success rate,
    then return (read back from metrics.csv), which are that chunk's checkpoint's."""
    import numpy as np

    from jaxrl.agents import a2c
    from jaxrl.best import FILE

    rows = np.genfromtxt(os.path.join(run_dir, "metrics.csv"), delimiter=",", names=True)
    rate = np.where(rows["episodes"] > 0, rows["successes"] / np.maximum(rows["episodes"], 1),
                    -np.inf)
    ret = np.where(rows["episodes"] > 0, rows["episode_return"], -np.inf)
    want = int(np.lexsort((-rows["chunk"], ret, rate))[-1])  # the first of any tie
    algo = a2c.make(*envs.make("CartPole-v1"), a2c.A2CConfig())
    template = make_train(algo, 1, 25).init(jax.random.key(0))
    saved = checkpoint.restore(os.path.join(run_dir, "checkpoints", f"ckpt_{want:07d}.msgpack"),
                               template)
    kept, extra = checkpoint.load_tree(os.path.join(run_dir, FILE),
                                       jax.tree.map(np.asarray, template.params))
    assert extra["chunks"] == [want] and extra["score_success_rate_per_seed"] == [
        round(float(rate[want]), 4)]
    for a, b in zip(jax.tree.leaves(kept), jax.tree.leaves(saved.params), strict=True):
        np.testing.assert_array_equal(a, b)
    import json

    summary = json.load(open(os.path.join(run_dir, "summary.json")))
    assert summary["best_policy"]["chunks"] == [want]
    assert len(summary["best_policy"]["eval_return_per_seed"]) == 1


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path):
    full, cut = str(tmp_path / "full"), str(tmp_path / "cut")
    subprocess.run(_cmd(*ARGS, "--out", full), check=True, env=_env(), timeout=300)
    _check_the_best_policy_is_its_best_chunks(full)

    proc = subprocess.Popen(_cmd(*ARGS, "--out", cut), env=_env())
    ckpts = os.path.join(cut, "checkpoints")
    deadline = time.time() + 240
    while time.time() < deadline and len(checkpoint.list_checkpoints(ckpts)) < 2:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = checkpoint.list_checkpoints(ckpts)
    assert 2 <= len(done) < 80, "the run must be killed part-way"

    subprocess.run(_cmd("--resume", cut, "--quiet"), check=True, env=_env(), timeout=300)
    assert _final_checkpoint_bytes(cut) == _final_checkpoint_bytes(full)
    assert _best_bytes(cut) == _best_bytes(full)  # --keep-best's file survives the kill too
    # The metrics of the replayed chunks are not duplicated.
    with open(os.path.join(cut, "metrics.csv")) as f:
        chunks = [line.split(",")[0] for line in f.read().splitlines()[1:]]
    assert chunks == [str(i) for i in range(80)]


def test_a_crash_inside_a_checkpoint_write_resumes_from_the_previous_one(tmp_path):
    run = str(tmp_path / "run")
    p = subprocess.run(_cmd(*ARGS, "--out", run), env=_env(JAXRL_CRASH_IN_CHECKPOINT="5"),
                       timeout=300)
    assert p.returncode == 3  # died while writing checkpoint 5
    paths = checkpoint.list_checkpoints(os.path.join(run, "checkpoints"))
    assert checkpoint.chunk_of(paths[-1]) == 4  # the half-written one does not count
    assert os.path.exists(os.path.join(run, "checkpoints", "ckpt_0000005.msgpack.tmp"))
    p = subprocess.run(_cmd("--resume", run), env=_env(), capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "ckpt_0000004.msgpack (chunk 5 of 80)" in p.stdout
    full = str(tmp_path / "full")
    subprocess.run(_cmd(*ARGS, "--out", full), check=True, env=_env(), timeout=300)
    assert _final_checkpoint_bytes(run) == _final_checkpoint_bytes(full)


def test_an_injected_nan_stops_the_run_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    import dataclasses

    import jax.numpy as jnp
    import pytest

    from jaxrl.agents import a2c
    from jaxrl.config import RunConfig
    from jaxrl.run import TrainingDiverged, train

    real_make = a2c.make

    def poisoned_make(*args, **kwargs):
        algo = real_make(*args, **kwargs)

        def update(state):  # from update 60 on (chunk 2 of 25-update chunks) the loss is NaN
            state, metrics = algo.update(state)
            metrics["loss"] = jnp.where(state.updates > 60, jnp.nan, metrics["loss"])
            return state, metrics

        return dataclasses.replace(algo, update=update)

    monkeypatch.setattr(a2c, "make", poisoned_make)
    run = RunConfig(algo="a2c", total_steps=25_600, chunk_updates=25, checkpoint_every=1)
    out = str(tmp_path / "run")
    os.makedirs(out)
    with pytest.raises(TrainingDiverged, match=r"chunk 2: metric loss is nan.*ckpt_0000001"):
        train(run, a2c.A2CConfig(), out_dir=out)
    paths = checkpoint.list_checkpoints(os.path.join(out, "checkpoints"))
    assert [checkpoint.chunk_of(p) for p in paths] == [0, 1]  # nothing saved after the NaN
    template = make_train(real_make(*envs.make("CartPole-v1"), a2c.A2CConfig()), 1, 25).init(
        jax.random.key(0))
    restored = checkpoint.restore(paths[-1], template)  # the last good checkpoint loads
    assert int(restored.updates[0]) == 50
