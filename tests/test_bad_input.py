"""Property test of the CLIs' input handling (hypothesis): generated argument lists over every
flag and env param end either in a normal start or in exactly one "error:" line with exit 2, no
traceback, and nothing written.

A normal start is a run that passed every check and whose training state was traced and found
to fit the device's memory: the test stops it there, before anything compiles, so that 300
lists take a fraction of a second each rather than a compile each (a lander's is tens of
seconds); `test_cli` and `test_learning` run such starts to the end, and `test_cli` the check of
the compiled program's memory."""

import contextlib
import io
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxrl.config import ALGORITHMS


ENVS = ["CartPole-v1", "Acrobot-v1", "MountainCar-v0", "Pendulum-v1",
        "MountainCarContinuous-v0", "LunarLander-v3", "MarsLander-v0", "no-such-env-v0"]
# Multi-host flags start jax.distributed (a network wait); --help and --list-envs print and exit 0.
LEFT_OUT = {"--help", "-h", "--coordinator", "--num-processes", "--process-id", "--list-envs",
            "--config", "--tensorboard"}
INTS = st.one_of(st.integers(1, 64), st.sampled_from([0, -1, -7, 2**31, 2**40, 10**12]),
                 st.sampled_from(["1.5", "abc", "", "1e3", "nan"]))
FLOATS = st.one_of(st.floats(1e-6, 1.0), st.sampled_from([0.0, -1e-3, 1.5, 1e30]),
                   st.sampled_from(["nan", "inf", "-inf", "x", "", "1e-3e"]))
WORDS = st.sampled_from(["adam", "rmsprop", "global", "per_network", "tanh", "relu", "huber",
                         "value", "after_push", "gaussian", "ou", "nonsense", "", "ADAM"])


class Started(Exception):
    """Raised once the training state is found to fit: the run started normally."""


def _flag_values(action):
    """A strategy of the values one argparse action takes (None: a switch)."""
    if action.nargs == 0:
        return st.none()
    if action.type is int:
        return INTS
    if action.type is float:
        return FLOATS
    name = action.option_strings[0]
    if name == "--hidden":
        return st.sampled_from(["64,64", "32", "0", "-4,8", "a,b", ""])
    if name == "--sweep":
        return st.sampled_from(["lr=1e-3,3e-4", "gamma=0.9", "lr=", "nope=1,2", "lr=1,1",
                                "hidden=1,2"])
    if name == "--devices":
        return st.sampled_from(["1", "0", "all", "9999", "cpu"])
    if name == "--resume":
        return st.sampled_from(["/nonexistent/run"])
    if name == "--out":
        return st.sampled_from(["/proc/jaxrl", "/sys/jaxrl", "FILE", "RUN"])
    return WORDS


def _env_params(env_id):
    import dataclasses

    import envs

    try:
        _, params = envs.make(env_id)
    except Exception:  # an unknown env: any name will do, the env is the error
        return st.sampled_from(["max_steps_in_episode=10"])
    names = [f.name for f in dataclasses.fields(params)] + ["no_such_param"]
    values = st.sampled_from(["1", "0", "-1", "1.5", "200", "0.5", "true", "abc", "1e40", ""])
    return st.builds(lambda k, v: f"{k}={v}", st.sampled_from(names), values)


@st.composite
def train_argv(draw):
    from jaxrl.flags import build_parser

    algo = draw(st.sampled_from(sorted(ALGORITHMS)))
    env = draw(st.sampled_from(ENVS))
    actions = [a for a in build_parser(algo, "CartPole-v1")._actions
               if a.option_strings and not set(a.option_strings) & LEFT_OUT
               and a.option_strings[0] not in ("--algo", "--env")]
    argv = ["--algo", algo, "--env", env]
    for action in draw(st.lists(st.sampled_from(actions), max_size=4, unique_by=id)):
        flag = draw(st.sampled_from(action.option_strings))
        value = draw(_flag_values(action))
        argv += [flag] if value is None else [flag, str(value)]
    for _ in range(draw(st.integers(0, 2))):
        argv += ["--env-param", draw(_env_params(env))]
    return argv


def _listing(root):
    out = []
    for base, dirs, files in os.walk(root):
        out += [os.path.join(base, f) for f in files] + [os.path.join(base, d) for d in dirs]
    return sorted(out)


def _run(main, argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except Started:
            rc = "started"
        except SystemExit as e:  # argparse's own exits (only --help, left out above)
            rc = e.code
    return rc, err.getvalue(), out.getvalue()


def _check_error(rc, err, prog, argv):
    assert rc == 2, (argv, rc, err)
    assert "Traceback" not in err, (argv, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), (argv, err)


@pytest.fixture
def stop_at_compile(monkeypatch):
    from jaxrl import run

    check_fits = run.check_fits

    def checked_then_started(need, what):
        check_fits(need, what)  # a state too big still ends in its one error line
        if what == "the training state":
            raise Started

    monkeypatch.setattr(run, "check_fits", checked_then_started)


@settings(max_examples=int(os.environ.get("JAXRL_ARGV_EXAMPLES", 320)), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(argv=train_argv())
def test_generated_train_argv_start_or_give_one_error_line(argv, tmp_path_factory,
                                                          stop_at_compile):
    from jaxrl.train import main

    root = str(tmp_path_factory.mktemp("argv"))
    existing_file = os.path.join(root, "a_file")
    open(existing_file, "w").close()
    run_dir = os.path.join(root, "run")
    argv = [{"FILE": existing_file, "RUN": run_dir}.get(a, a) for a in argv]
    if "--out" not in argv:
        argv += ["--out", run_dir]
    before = _listing(root)
    rc, err, _ = _run(main, ["--quiet", "--total-steps", "4096", *argv])
    if rc == "started":
        assert "Traceback" not in err, (argv, err)
        return
    _check_error(rc, err, "jaxrl.train", argv)
    assert _listing(root) == before, (argv, "wrote files")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    from jaxrl.train import main

    run = str(tmp_path_factory.mktemp("eval") / "run")
    assert main(["--quiet", "--total-steps", "2560", "--chunk-updates", "10",
                 "--eval-episodes", "2", "--out", run]) == 0
    return run


EVAL_INTS = st.one_of(st.integers(1, 8), st.sampled_from([0, -1, 10**9, 2**40]),
                      st.sampled_from(["1.5", "x", ""]))


@st.composite
def evaluate_argv(draw):
    argv = [draw(st.sampled_from(["RUN", "RUN", "RUN", "/nonexistent/run", "FILE"]))]
    flags = {"--episodes": EVAL_INTS, "--seed-index": EVAL_INTS, "--fps": EVAL_INTS,
             "--max-frames": EVAL_INTS, "--gif-episodes": EVAL_INTS, "--gif": st.sampled_from(
                 ["/proc/x.gif", "GIF", "RUN"]), "--no-gif": st.none(), "--sampled": st.none(),
             "--best": st.none(), "--no-compile-cache": st.none(),
             "--bogus": st.none(), "--episode": EVAL_INTS}
    for flag in draw(st.lists(st.sampled_from(sorted(flags)), max_size=4, unique=True)):
        value = draw(flags[flag])
        argv += [flag] if value is None else [flag, str(value)]
    return argv


@settings(max_examples=int(os.environ.get("JAXRL_ARGV_EXAMPLES", 300)), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(argv=evaluate_argv())
def test_generated_evaluate_argv_start_or_give_one_error_line(argv, run_folder,
                                                             tmp_path_factory, monkeypatch):
    from jaxrl import evaluate, run

    def started(*args, **kwargs):
        raise Started

    monkeypatch.setattr(run, "evaluate_policy", started)  # evaluate.main imports it per call
    root = str(tmp_path_factory.mktemp("evalargv"))
    existing_file = os.path.join(root, "a_file")
    open(existing_file, "w").close()
    argv = [{"RUN": run_folder, "FILE": existing_file,
             "GIF": os.path.join(root, "x.gif")}.get(a, a) for a in argv]
    before, before_run = _listing(root), _listing(run_folder)
    rc, err, _ = _run(evaluate.main, argv)
    if rc == "started":
        assert "Traceback" not in err, (argv, err)
        return
    _check_error(rc, err, "jaxrl.evaluate", argv)
    assert _listing(root) == before and _listing(run_folder) == before_run, (argv, "wrote")


def test_a_gif_path_that_cannot_be_written_is_refused_before_any_episode(run_folder, capsys,
                                                                          monkeypatch):
    """Once a traceback after the evaluation's episodes (the GIF's temporary file beside it)."""
    from jaxrl import evaluate, run

    def started(*args, **kwargs):
        raise AssertionError("the episodes ran before the --gif path was checked")

    monkeypatch.setattr(run, "evaluate_policy", started)
    for gif, want in [("/proc/x.gif", "cannot write to /proc/x.gif: /proc is on a virtual "
                                      "filesystem"),
                      (run_folder, f"--gif {run_folder} is a folder; give the GIF's file path "
                                   f"(such as {os.path.join(run_folder, 'episode.gif')})")]:
        assert evaluate.main([run_folder, "--gif", gif]) == 2
        assert capsys.readouterr().err == f"jaxrl.evaluate: error: {want}\n"
