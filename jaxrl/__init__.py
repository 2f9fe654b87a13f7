"""jaxrl: JAX-accelerated, vectorised reinforcement learning.

Agents are pure functions (`init`, `update`, `act`) vmapped over environments and seeds; one
training loop drives them all in jitted chunks.

    >>> import envs, jaxrl
    >>> env, params = envs.make("CartPole-v1")
    >>> algo = jaxrl.agents.ppo.make(env, params, jaxrl.agents.ppo.PPOConfig())
    >>> trainer = jaxrl.loop.make_train(algo, num_seeds=4, updates_per_chunk=25)
"""

import envs as _envs  # noqa: F401  (applies envs._platform's work-arounds first)

from jaxrl import agents, distributions, losses, loop, networks, rollout  # noqa: F401
from jaxrl.agents import a2c, ppo, reinforce  # noqa: F401

__version__ = "0.1.0"


# Imported on first use: the run library and the evaluation (so that `python -m jaxrl.evaluate`
# runs its module cleanly).
_LAZY = ("config", "episodes", "evaluate", "flags", "run")


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"jaxrl.{name}")
    raise AttributeError(f"module 'jaxrl' has no attribute {name!r}")
