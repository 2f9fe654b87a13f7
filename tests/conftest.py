import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(__file__))

# Before jax starts its CPU backend: see jaxrl/_platform.py.
from jaxrl._platform import avoid_cpu_deadlock  # noqa: E402

avoid_cpu_deadlock()
