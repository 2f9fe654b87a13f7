"""`python -m jaxrl.train` as a user runs it: the default run, re-running a config, bad input."""

import json
import os
import pathlib
import re
import subprocess
import sys

import pytest

from jaxrl import checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", "jaxrl.train", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, env=env, timeout=600)


def test_default_run_solves_cartpole_and_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    p = cli("--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "greedy evaluation" in p.stdout
    for name in ("config.json", "metrics.csv", "learning_curve.png", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "ppo" and summary["env"] == "CartPole-v1"
    assert summary["compiles"] == 1
    assert summary["eval_return_mean"] >= 475, summary
    # Each greedy episode that balanced for all 500 steps ran to the limit; one that scored
    # less fell (terminated): the rate and the returns must agree.
    (at_limit,) = summary["eval_time_limit_rate_per_seed"]
    assert at_limit >= 0.5 and at_limit <= summary["eval_return_mean"] / 500
    # The training-time success report (CartPole: an episode that reaches 500 steps).
    (first,) = summary["train_first_success_episode_per_seed"]
    (ratio,) = summary["train_success_ratio_first_100_per_seed"]
    assert first is not None and first >= 1 and 0.0 <= ratio <= 1.0
    assert "training: first successful episode" in p.stdout

    # The saved config re-runs the same run, bit for bit (CPU), into another folder.
    again = tmp_path / "again"
    p2 = cli("--quiet", "--config", str(out / "config.json"), "--out", str(again))
    assert p2.returncode == 0, p2.stderr
    summary2 = json.loads((again / "summary.json").read_text())
    assert summary2["eval_return_per_seed"] == summary["eval_return_per_seed"]
    assert (again / "metrics.csv").read_text().split("\n")[1:3] != []
    rows1 = [r.split(",")[4:] for r in (out / "metrics.csv").read_text().splitlines()]
    rows2 = [r.split(",")[4:] for r in (again / "metrics.csv").read_text().splitlines()]
    assert rows1 == rows2  # identical metrics, chunk by chunk (wall-clock columns excluded)


def test_off_policy_defaults_run_from_the_command_line(tmp_path):
    # DQN's default exploration_steps is 0 ("use the fraction"): it must not be refused.
    p = cli("--quiet", "--algo", "dqn", "--total-steps", "3000", "--eval-episodes", "2",
            "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    header = (tmp_path / "r" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"train_episodes", "first_success_episode", "success_ratio_first_100"} <= set(header)
    assert "success_seq" not in header


def test_eight_seeds_compile_once(tmp_path):
    p = cli("--quiet", "--algo", "a2c", "--num-seeds", "8", "--total-steps", "20000",
            "--eval-episodes", "2", "--checkpoint-every", "0", "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["compiles"] == 1 and len(summary["eval_return_per_seed"]) == 8
    # --checkpoint-every 0: one checkpoint only, of the last chunk (written after the clock stops).
    chunks = {int(r.split(",")[0]) for r in
              (tmp_path / "r" / "metrics.csv").read_text().splitlines()[1:]}
    (ckpt,) = checkpoint.list_checkpoints(str(tmp_path / "r" / "checkpoints"))
    assert checkpoint.chunk_of(ckpt) == max(chunks) == len(chunks) - 1


def test_help_lists_the_chosen_algorithms_hyper_parameters():
    p = cli("--help")
    assert p.returncode == 0 and "--num-seeds" in p.stdout and "--clip-eps" in p.stdout
    p = cli("--algo", "reinforce", "--help")
    assert p.returncode == 0 and "--baseline" in p.stdout and "--clip-eps" not in p.stdout


BAD = [
    ["--algo", "nope"],
    ["--env", "Nope-v0"],
    ["--num-seeds", "0"],
    ["--num-seeds", "-3"],
    ["--total-steps", "0"],
    ["--num-envs", "0"],
    ["--lr", "0"],
    ["--lr", "-1e-3"],
    ["--lr", "abc"],
    ["--gamma", "1.5"],
    ["--gamma", "0"],
    ["--gae-lambda", "2"],
    ["--ent-coef", "-0.1"],
    ["--hidden", "64,0"],
    ["--hidden", "a,b"],
    ["--activation", "sigmoidish"],
    ["--num-minibatches", "5"],  # 24 envs x 128 steps (the preset) is not divisible by 5
    ["--env-param", "nonsense=1"],
    ["--env-param", "novalue"],
    ["--config", "/nonexistent/config.json"],
    ["--unknown-flag", "1"],
    ["--algo", "reinforce", "--baseline", "median"],
    ["--eval-episodes", "0"],
    ["--checkpoint-every", "-1"],
    ["--keep-best-episodes", "-1"],
    ["--algo", "a2c", "--env", "gym:CartPole-v1", "--keep-best-episodes", "4"],  # a host env
    ["--keep-checkpoints", "0"],
    ["--resume", "/nonexistent/run"],
    ["--algo", "dqn", "--env", "Pendulum-v1"],  # discrete-only algorithm, continuous env
    ["--algo", "ddpg", "--env", "CartPole-v1"],  # continuous-only algorithm, discrete env
    ["--algo", "dqn", "--batch-size", "100000"],  # larger than the buffer
    ["--algo", "a3c", "--pull-timing", "sometimes"],
    ["--algo", "ddpg", "--env", "Pendulum-v1", "--noise", "pink"],
    ["--sweep", "num_envs=4,8"],  # not a float hyper-parameter
    ["--sweep", "lr=1e-3,abc"],
    ["--sweep", "lr=1e-3,-1"],  # a member with an invalid learning rate
    ["--sweep", "lr="],
    ["--config", "tests/test_cli.py"],  # a file that is neither JSON nor YAML
    ["--total-steps", "abc"],
    ["--seed", "x"],
    ["--num-seeds", "2.5"],
    ["--num-envs", "-1"],
    ["--chunk-updates", "-2"],
    ["--gamma", "nan"],
    ["--lr", "inf"],
    ["--max-grad-norm", "0"],
    ["--algo", "dqn", "--reward-scale", "0"],
    ["--env", "MarsLander-v0", "--env-param", "sleep_ends_episode=maybe"],
    ["--clip-eps", "-0.2"],
    ["--hidden", ""],
    ["--algo", "a3c", "--num-actors", "0"],
    ["--algo", "a3c", "--optimizer", "lion"],
    ["--sweep", "lr=1e-3,1e-3"],  # duplicate members
    ["--algo", "dqn", "--eps-start", "1.5"],
    ["--algo", "dqn", "--exploration-steps", "-5"],
    ["--devices", "2"],  # this test machine's process sees one CPU device
    ["--devices", "many"],
    ["--algo", "dqn", "--eps-end", "-0.1"],
    ["--algo", "dqn", "--exploration-fraction", "2"],
    ["--algo", "dqn", "--tau", "1.5"],
    ["--algo", "dqn", "--loss", "l1"],
    ["--algo", "ddpg", "--env", "Pendulum-v1", "--actor-lr", "0"],
    ["--algo", "ddpg", "--env", "LunarLander-v3"],  # the discrete lander
    ["--algo", "dqn", "--env", "LunarLanderContinuous-v3"],
    # Inputs that once ended in a traceback, or were taken for something else:
    ["--total-steps", "100000000000000"],  # past the program's int32 counters
    ["--algo", "dqn", "--buffer-size", "3000000000"],
    ["--num-envs", "1000000000"],  # a state larger than this machine's memory
    ["--num-seeds", "100000", "--algo", "dqn", "--buffer-size", "100000"],
    ["--env", "brax-ant", "--env-param", "backend=nonesuch"],
    ["--env", "MarsLander-v0", "--algo", "dqn", "--env-param", "lookahead=-1"],
    ["--env-param", "max_steps_in_episode=0"],
    ["--env-param", "max_steps_in_episode=1.5"],
    ["--lr", "-1e-3"],  # a negative number after its flag: the value, out of range
    ["--num-seed", "2"],  # no abbreviations: --num-seed is not --num-seeds
    ["--pbt-schedule", "/nonexistent/pbt_schedule.json"],
    ["--pbt-schedule", "README.md"],  # a file, not a schedule
]


def _assert_one_line_error(code, stdout, stderr, out):
    assert code == 2, (stdout, stderr)
    lines = [x for x in stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("jaxrl.train: error:"), stderr
    assert "Traceback" not in stderr
    assert not out.exists()


@pytest.mark.parametrize("args", BAD, ids=[" ".join(a) for a in BAD])
def test_bad_input_is_a_one_line_error_and_writes_nothing(args, tmp_path, capsys):
    """Each one line, exit 2 and no run folder (the checks that need the env's shapes, such as
    the memory estimate, run before any file is written)."""
    # In this process (`main` is what `python -m jaxrl.train` runs): a fresh interpreter per
    # case cost ~2 s of imports each; the next test checks the real process on a few of them.
    from jaxrl.train import main

    out = tmp_path / "run"
    code = main([*args, "--out", str(out)])
    captured = capsys.readouterr()
    _assert_one_line_error(code, captured.out, captured.err, out)


@pytest.mark.parametrize("where", ["a file", "/proc", "/sys", "read-only"])
def test_an_out_folder_that_cannot_be_written_is_refused_before_any_work(where, tmp_path,
                                                                        capsys):
    from jaxrl.train import main

    if where == "a file":
        out = tmp_path / "taken"
        out.write_text("not a folder")
    elif where == "read-only":
        if os.geteuid() == 0:
            pytest.skip("root writes through a read-only mode")
        (tmp_path / "ro").mkdir(mode=0o500)
        out = tmp_path / "ro" / "run"
    else:
        out = pathlib.Path(where) / "jaxrl-run"
    code = main(["--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2 and captured.err.startswith("jaxrl.train: error: "), captured.err
    assert len(captured.err.strip().splitlines()) == 1
    assert not (out / "config.json").exists()


def test_a_folder_whose_run_stopped_before_its_first_checkpoint_says_how_to_start_it_again(
        tmp_path, capsys):
    """A run killed while it compiled leaves config.json and no checkpoint: --out refuses it
    and names --resume, which starts it from chunk 0; one with a checkpoint is refused as a
    run."""
    from jaxrl.train import main

    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "config.json").write_text("{}")
    assert main(["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "stopped before its first checkpoint" in err and f"--resume {out}" in err, err
    (out / "checkpoints" / "ckpt_000003.msgpack").write_bytes(b"")
    assert main(["--out", str(out)]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_a_run_larger_than_the_memory_is_refused_with_its_figure(tmp_path, capsys, monkeypatch):
    from jaxrl.train import main

    monkeypatch.setenv("JAXRL_FAKE_FREE_MEMORY", str(10_000))  # 10 kB free
    out = tmp_path / "run"
    assert main(["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxrl.train: error: the training state needs ") and "GiB" in err
    assert not out.exists()


def test_a_second_run_loads_its_programs_from_the_compile_cache(tmp_path):
    """The compiled programs of a run are cached per user: a second identical run compiles
    nothing new (the cache holds the same files after it) and ends in the same state;
    --no-compile-cache neither reads nor fills it."""
    cache = tmp_path / "cache"
    # The user's environment: without the suite's quiet C++ logging (conftest.py), which would
    # hide what a cache hit prints.
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("JAX_COMPILATION_CACHE") and k != "TF_CPP_MIN_LOG_LEVEL"}
    env.update(JAXRL_CACHE_DIR=str(cache), PYTHONPATH=ROOT)
    args = ["--quiet", "--algo", "a2c", "--total-steps", "4096", "--eval-episodes", "2"]

    def run(out, *extra):
        p = subprocess.run([sys.executable, "-m", "jaxrl.train", *args, *extra, "--out",
                            str(tmp_path / out)], env=env, capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr
        assert "Traceback" not in p.stderr, p.stderr
        chatter = re.findall(r"^[IWEF]\d{4} .{0,120}", p.stderr, re.M)  # C++ log lines
        assert not chatter, chatter
        return sorted(os.listdir(cache)) if cache.exists() else []

    assert run("nocache", "--no-compile-cache") == []
    first = run("first")
    assert any(name.startswith("jit_chunk") for name in first), first
    second = run("second")
    # Nothing compiled again: the training chunk's program is the cached one. (A small program
    # near the cache's 1 s threshold may be cached by the second run only, on a loaded CPU.)
    assert set(first) <= set(second)
    chunks = lambda names: [n for n in names if n.startswith("jit_chunk")]  # noqa: E731
    assert chunks(second) == chunks(first)
    ckpt = [checkpoint.list_checkpoints(str(tmp_path / r / "checkpoints"))[-1]
            for r in ("nocache", "first", "second")]
    data = [open(c, "rb").read() for c in ckpt]
    assert data[0] == data[1] == data[2]


def test_the_cli_says_when_it_compiles(tmp_path):
    p = cli("--algo", "a2c", "--total-steps", "2048", "--eval-episodes", "2", "--out",
            str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    assert re.search(r"compiling the training program \.\.\. done in \d+\.\d s", p.stdout), \
        p.stdout


# An argparse error, a validation error and an error found once JAX has started.
BAD_IN_A_PROCESS = [["--total-steps", "abc"], ["--gamma", "1.5"], ["--devices", "2"]]


@pytest.mark.parametrize("args", BAD_IN_A_PROCESS, ids=[" ".join(a) for a in BAD_IN_A_PROCESS])
def test_bad_input_from_the_command_line_exits_2_with_one_line(args, tmp_path):
    assert args in BAD
    out = tmp_path / "run"
    p = cli(*args, "--out", str(out))
    _assert_one_line_error(p.returncode, p.stdout, p.stderr, out)


def test_yaml_config_and_tensorboard_event_files(tmp_path):
    cfg = tmp_path / "run.yaml"
    cfg.write_text("algo: a2c\ntotal_steps: 8000\neval_episodes: 2\nalgo_config:\n  lr: 0.002\n")
    out = tmp_path / "run"
    p = cli("--quiet", "--config", str(cfg), "--tensorboard", "--out", str(out))
    assert p.returncode == 0, p.stderr
    saved = json.loads((out / "config.json").read_text())
    assert saved["algo"] == "a2c" and saved["algo_config"]["lr"] == 0.002
    events = list((out / "tensorboard").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
    from tensorboardX.proto import event_pb2  # read back: the scalars are there

    import struct

    data = events[0].read_bytes()
    tags, pos = set(), 0
    while pos < len(data):
        (length,) = struct.unpack("<Q", data[pos:pos + 8])
        event = event_pb2.Event.FromString(data[pos + 12:pos + 12 + length])
        tags.update(v.tag for v in event.summary.value)
        pos += 12 + length + 4
    assert {"train/loss", "train/episode_return", "time/wall_seconds"} <= tags


def test_a_full_disk_is_a_clear_error_before_training(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, JAXRL_FAKE_FREE_BYTES="1000")
    p = subprocess.run([sys.executable, "-m", "jaxrl.train", "--quiet", "--total-steps", "2000",
                        "--out", str(tmp_path / "r")], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=600)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "not enough disk space" in lines[0] and "Traceback" not in p.stderr
    assert not (tmp_path / "r").exists()


def test_evaluate_a_run_folder_prints_success_and_writes_a_gif(tmp_path):
    out = tmp_path / "run"
    p = cli("--quiet", "--algo", "a2c", "--total-steps", "20000", "--num-seeds", "2",
            "--eval-episodes", "2", "--keep-best", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "best policy (chunk per seed [" in p.stdout and "scored by training episodes" in p.stdout
    env = dict(os.environ, PYTHONPATH=ROOT)
    ev = subprocess.run([sys.executable, "-m", "jaxrl.evaluate", str(out), "--episodes", "4",
                         "--max-frames", "8", "--gif-episodes", "2"], capture_output=True,
                        text=True, cwd=ROOT, env=env, timeout=600)
    assert ev.returncode == 0, ev.stderr
    assert "greedy return" in ev.stdout and "success rate" in ev.stdout
    report = json.loads((out / "eval.json").read_text())
    assert len(report["return_per_seed"]) == 2 and len(report["success_rate_per_seed"]) == 2
    gif = out / "episode.gif"
    assert gif.read_bytes()[:6] == b"GIF89a"
    from PIL import Image

    with Image.open(gif) as im:
        # gymnasium's CartPole picture. Two episodes of 8 frames each (any CartPole episode is
        # longer) at 30 fps: PIL merges identical consecutive frames and sums their durations,
        # so the GIF's length, not its frame count, says more than one episode is in it.
        assert im.size == (600, 400)
        total_ms = 0
        for i in range(im.n_frames):
            im.seek(i)
            total_ms += im.info["duration"]
        assert 8 * 34 < total_ms <= 16 * 34, total_ms
    assert ev.stderr.strip() == ""  # no warnings, no SDL noise
    # --sampled plays the policy's sampled actions on the same episodes (same reset keys), into
    # its own file: eval.json keeps the greedy numbers.
    sampled = subprocess.run([sys.executable, "-m", "jaxrl.evaluate", str(out), "--episodes", "4",
                              "--sampled", "--no-gif"], capture_output=True, text=True, cwd=ROOT,
                             env=env, timeout=600)
    assert sampled.returncode == 0, sampled.stderr
    assert "sampled return" in sampled.stdout
    sampled_report = json.loads((out / "eval_sampled.json").read_text())
    assert sampled_report["actions"] == "sampled" and report["actions"] == "greedy"
    assert json.loads((out / "eval.json").read_text()) == report
    assert sampled_report["return_per_seed"] != report["return_per_seed"]
    # --best plays each seed's best policy (--keep-best), into eval_best.json.
    best = subprocess.run([sys.executable, "-m", "jaxrl.evaluate", str(out), "--episodes", "4",
                           "--best", "--no-gif"], capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=600)
    assert best.returncode == 0, best.stderr
    chunks = json.loads((out / "summary.json").read_text())["best_policy"]["chunks"]
    assert f"best_policy.msgpack (training chunk per seed {chunks})" in best.stdout
    best_report = json.loads((out / "eval_best.json").read_text())
    assert best_report["checkpoint"] == "best_policy.msgpack"
    assert best_report["best_chunk_per_seed"] == chunks
    assert len(best_report["return_per_seed"]) == 2
    assert json.loads((out / "eval.json").read_text()) == report
    bad = subprocess.run([sys.executable, "-m", "jaxrl.evaluate", str(tmp_path / "none")],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
