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

# Before jax starts its CPU backend: see envs/_platform.py.
from envs._platform import avoid_cpu_deadlock  # noqa: E402

avoid_cpu_deadlock()


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):  # the controller, after every worker
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
