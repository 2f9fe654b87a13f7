"""Checkpoints survive a crash: a killed run resumes to the same final state, bit for bit (CPU)."""

import dataclasses
import os
import signal
import subprocess
import sys
import time

import jax
import pytest

import envs
from jaxrl import checkpoint
from jaxrl.config import preset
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
    # The config the CLI ran: CartPole's A2C preset (its reward normaliser is in the state).
    values = {k: v for k, v in preset("a2c", "CartPole-v1").items()
              if k in {f.name for f in dataclasses.fields(a2c.A2CConfig)}}
    algo = a2c.make(*envs.make("CartPole-v1"), a2c.A2CConfig(**values))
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


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The uninterrupted run every interrupted one is compared with."""
    full = str(tmp_path_factory.mktemp("full") / "run")
    subprocess.run(_cmd(*ARGS, "--out", full), check=True, env=_env(), timeout=300)
    return full


def _wait_for_checkpoints(run_dir, count, proc):
    ckpts = os.path.join(run_dir, "checkpoints")
    deadline = time.time() + 240
    while time.time() < deadline and len(checkpoint.list_checkpoints(ckpts)) < count:
        assert proc.poll() is None, "the run ended before it could be interrupted"
        time.sleep(0.005)


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path, full):
    cut = str(tmp_path / "cut")
    _check_the_best_policy_is_its_best_chunks(full)

    proc = subprocess.Popen(_cmd(*ARGS, "--out", cut), env=_env())
    ckpts = os.path.join(cut, "checkpoints")
    _wait_for_checkpoints(cut, 2, proc)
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


def test_a_crash_inside_a_checkpoint_write_resumes_from_the_previous_one(tmp_path, full):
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
    assert _final_checkpoint_bytes(run) == _final_checkpoint_bytes(full)


def test_sigint_then_sigterm_stop_at_a_chunk_boundary_and_resume_bit_for_bit(tmp_path, full):
    """Ctrl-C (SIGINT) and SIGTERM: the run finishes the chunk in flight, writes its checkpoint,
    says in one line how to continue and exits 130; resumed, it ends where an uninterrupted run
    does, bit for bit."""
    run = str(tmp_path / "run")
    for i, (sig, cmd) in enumerate([(signal.SIGINT, _cmd(*ARGS, "--out", run)),
                                    (signal.SIGTERM, _cmd("--resume", run, "--quiet"))]):
        proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        _wait_for_checkpoints(run, 3 * (i + 1), proc)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        assert "Traceback" not in err, err
        done = checkpoint.chunk_of(checkpoint.list_checkpoints(os.path.join(run, "checkpoints"))[-1])
        assert 0 < done < 79
        assert err.strip().splitlines()[-1] == (
            f"jaxrl.train: interrupted at chunk {done + 1} of 80; continue with: "
            f"python -m jaxrl.train --resume {run}"), err
        assert not os.path.exists(os.path.join(run, "summary.json"))  # no evaluation was run
    subprocess.run(_cmd("--resume", run, "--quiet"), check=True, env=_env(), timeout=300)
    assert _final_checkpoint_bytes(run) == _final_checkpoint_bytes(full)
    with open(os.path.join(run, "metrics.csv")) as f:
        assert [line.split(",")[0] for line in f.read().splitlines()[1:]] == \
            [str(i) for i in range(80)]


def _corrupt(path, how):
    data = open(path, "rb").read()
    if how == "truncated":
        data = data[: len(data) // 3]
    elif how == "empty":
        data = b""
    elif how == "random":
        data = os.urandom(len(data))
    elif how == "flipped":  # one bit inside the arrays: still parses, the checksum catches it
        data = bytearray(data)
        data[len(data) // 2] ^= 1
        data = bytes(data)
    with open(path, "wb") as f:
        f.write(data)


@pytest.mark.parametrize("how", ["truncated", "empty", "random", "flipped"])
def test_a_corrupt_newest_checkpoint_is_skipped_for_the_one_before(tmp_path, how, capsys):
    """The newest checkpoint corrupted each way: --resume names it, uses the one before and
    ends in the same state as the run that never lost it."""
    import shutil

    from jaxrl.agents import a2c
    from jaxrl.config import RunConfig
    from jaxrl.run import train

    run = RunConfig(algo="a2c", total_steps=6_400, chunk_updates=10, checkpoint_every=1,
                    keep_checkpoints=10, eval_episodes=2)
    cfg = a2c.A2CConfig()
    base = tmp_path / "base"
    os.makedirs(base)
    train(run, cfg, out_dir=str(base))  # 5 chunks, a checkpoint after each
    ckpts = checkpoint.list_checkpoints(str(base / "checkpoints"))
    assert [checkpoint.chunk_of(p) for p in ckpts] == [0, 1, 2, 3, 4]
    good = open(ckpts[-1], "rb").read()
    cut = tmp_path / "cut"
    shutil.copytree(base, cut)
    newest = checkpoint.list_checkpoints(str(cut / "checkpoints"))[-1]
    _corrupt(newest, how)
    capsys.readouterr()
    train(run, cfg, out_dir=str(cut), resume=True, quiet=False)
    captured = capsys.readouterr()
    assert f"skipping ckpt_0000004.msgpack: {newest}" in captured.err, captured.err
    assert "resuming from" in captured.out and "ckpt_0000003.msgpack (chunk 4 of 5)" in captured.out
    assert open(newest, "rb").read() == good  # chunk 4 trained again, to the same state


def test_no_usable_checkpoint_is_one_line_and_exit_2(tmp_path, capsys):
    from jaxrl.train import main

    run = str(tmp_path / "run")
    assert main(["--quiet", "--algo", "a2c", "--total-steps", "2560", "--chunk-updates", "10",
                 "--eval-episodes", "2", "--out", run]) == 0
    for path in checkpoint.list_checkpoints(os.path.join(run, "checkpoints")):
        _corrupt(path, "empty")
    capsys.readouterr()
    assert main(["--resume", run]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith(
        f"jaxrl.train: error: no usable checkpoint in {run}/checkpoints"), err
    for path in checkpoint.list_checkpoints(os.path.join(run, "checkpoints")):
        os.remove(path)  # none at all: said in a line, then the run starts from chunk 0
    assert main(["--resume", run, "--quiet"]) == 0
    assert f"jaxrl: no checkpoint in {run}/checkpoints: starting from chunk 0" in \
        capsys.readouterr().err
