import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402

# See jaxrl/__init__.py: synchronous CPU dispatch avoids a jax 0.10 CPU deadlock.
jax.config.update("jax_cpu_enable_async_dispatch", False)
