"""jaxrl: JAX-accelerated, vectorised reinforcement learning.

Agents are pure functions (`init`, `update`, `act`) vmapped over environments and seeds; one
training loop drives them all in jitted chunks.

    >>> import envs, jaxrl
    >>> env, params = envs.make("CartPole-v1")
    >>> algo = jaxrl.agents.ppo.make(env, params, jaxrl.agents.ppo.PPOConfig())
    >>> trainer = jaxrl.loop.make_train(algo, num_seeds=4, updates_per_chunk=25)
"""

import jax as _jax

# jax 0.10's CPU client can deadlock with asynchronous dispatch on long nested scans (seen here:
# about 1 run in 3 of a PPO chunk hung in device_get, all threads asleep). Synchronous dispatch
# on the CPU costs nothing measurable for jitted chunks and never hung; GPUs are unaffected.
_jax.config.update("jax_cpu_enable_async_dispatch", False)

from jaxrl import agents, distributions, evaluate, losses, loop, networks, rollout  # noqa: F401
from jaxrl.agents import a2c, ppo, reinforce  # noqa: F401

__version__ = "0.1.0"
