"""Work-arounds for the platform, applied once when envs (and so jaxrl) is imported."""

from __future__ import annotations


def avoid_cpu_deadlock() -> None:
    """Synchronous dispatch on the CPU backend (GPUs are unaffected).

    jaxlib 0.10.x deadlocks on this project's CPU workloads: seen here with 0.10.2 on a 2-core
    machine, 5 of 21 runs of a vmapped PPO chunk never finished — the main thread waiting in
    Execute / device_get, every XLA worker parked in the Eigen pool with no work — with
    asynchronous dispatch on or off and with `--xla_cpu_multi_thread_eigen=false`. jaxlib 0.9.2
    ran the same script 18 times without a hang, so pyproject.toml excludes 0.10.x. Synchronous
    dispatch removed the first form of the hang (in device_get) and costs nothing measurable for
    jitted chunks, so it stays on.
    """
    import jax

    jax.config.update("jax_cpu_enable_async_dispatch", False)
