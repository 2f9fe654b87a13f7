import os
import shutil
import sys
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(__file__))

# One XLA compile per distinct program for the whole session. A test that builds a program again
# (in a fresh closure, or in a CLI subprocess that resumes or evaluates a run an earlier process
# trained) gets the executable from the cache (~70 s of the suite). jax's persistent cache keys
# on the lowered program (and jax's version and flags), so a hit is the same executable. The
# folder is new for each session (made here, in the controller, before pytest-xdist starts its
# workers, which inherit it; subprocesses inherit it too) and removed at the end. Tracing and
# lowering still run every time, so the tests that count traces ("compiles once") are unchanged.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxrl-test-xla-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
if _OWN_CACHE:
    # A hit logs two C++ lines on stderr (the CPU features XLA tunes for, which is not an ISA
    # mismatch on this same machine): they would break the tests that a CLI prints one clean line.
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

# Before jax starts its CPU backend: see jaxrl/_platform.py.
from jaxrl._platform import avoid_cpu_deadlock  # noqa: E402

avoid_cpu_deadlock()


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):  # the controller, after every worker
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


# Seconds of work per test file in one CI run (2 cores, 2026-12-17, after the bad-input CLI cases
# moved in-process). pytest-xdist's `--dist loadfile` hands whole files to the workers in
# collection order, two ahead; alphabetical order left the two workers 1,414 s and 1,187 s. Handing
# out the longest files first (LPT scheduling) evens them. A stale or missing weight (a new file
# counts 0, so it runs last) costs only balance, never a test.
FILE_SECONDS = {
    "test_learning.py": 356, "test_lander.py": 304, "test_envs.py": 284,
    "test_lander_learning.py": 230, "test_benchmarks.py": 221, "test_mars.py": 162,
    "test_atari.py": 151, "test_brax.py": 143, "test_cli.py": 135, "test_sharding.py": 68,
    "test_resume.py": 67, "test_a3c.py": 64, "test_loop.py": 59, "test_losses.py": 51,
    "test_gym_export.py": 48, "test_obs_norm.py": 39, "test_sweep.py": 25,
    "test_classic_parity.py": 19, "test_td3.py": 17, "test_gym_import.py": 15,
    "test_explore.py": 11, "test_replay.py": 9, "test_evaluate.py": 7,
}


def pytest_collection_modifyitems(session, config, items):
    # A stable sort: each file's tests keep their order and stay together.
    items.sort(key=lambda item: -FILE_SECONDS.get(os.path.basename(str(item.fspath)), 0))
