"""jaxrl: JAX-accelerated, vectorised reinforcement learning.

Agents are pure functions (`init`, `update`, `act`) vmapped over environments and seeds; one
training loop drives them all in jitted chunks.

    >>> import envs, jaxrl
    >>> env, params = envs.make("CartPole-v1")
    >>> algo = jaxrl.agents.ppo.make(env, params, jaxrl.agents.ppo.PPOConfig())
    >>> trainer = jaxrl.loop.make_train(algo, num_seeds=4, updates_per_chunk=25)
"""

from jaxrl._platform import avoid_cpu_deadlock as _avoid_cpu_deadlock

_avoid_cpu_deadlock()

from jaxrl import agents, distributions, losses, loop, networks, rollout  # noqa: F401
from jaxrl.agents import a2c, ppo, reinforce  # noqa: F401

__version__ = "0.1.0"


def __getattr__(name):
    # `jaxrl.evaluate` is imported on first use, so `python -m jaxrl.evaluate` runs it cleanly.
    if name == "evaluate":
        import importlib

        return importlib.import_module("jaxrl.evaluate")
    raise AttributeError(f"module 'jaxrl' has no attribute {name!r}")
