"""Run one rejax algorithm with its published config, N seeds vmapped, and print one JSON line.

Runs in its own process because rejax 0.1.3 needs gymnax 0.0.9 (gymnax 1.x changed `step`'s
outputs), while our env benchmark uses gymnax 1.x: `train_throughput.py` starts it with the peer's
site folder first on PYTHONPATH. Timing: the first call compiles and runs; the second, with
other keys, is the run time. Evaluation: rejax's own, once at the end (128 episodes per seed).

    python benchmarks/peers/rejax_run.py dqn CartPole-v1 --seeds 64
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from os.path import abspath, dirname

sys.path.insert(0, dirname(dirname(abspath(__file__))))  # benchmarks/, for common

from common import stub_seaborn  # noqa: E402

# rejax's published configs (github.com/keraJLi/rejax, configs/gymnax/cartpole.yaml and
# pendulum.yaml), with in-training evaluation reduced to one at the end so that it does not
# count against rejax's steps/s.
CONFIGS = {
    ("ppo", "CartPole-v1"): dict(
        agent_kwargs={"activation": "tanh"}, num_envs=5, num_steps=100, num_epochs=5,
        num_minibatches=5, learning_rate=0.00075, max_grad_norm=0.5, total_timesteps=100_000,
        gamma=0.99, gae_lambda=0.95, clip_eps=0.2, ent_coef=0.01, vf_coef=0.5),
    ("dqn", "CartPole-v1"): dict(
        agent="DuelingQNetwork", agent_kwargs={"activation": "swish"}, num_envs=10,
        buffer_size=50_000, fill_buffer=5_000, batch_size=100, max_grad_norm=10,
        learning_rate=0.001, num_epochs=5, total_timesteps=100_000, polyak=0.98, eps_start=1,
        eps_end=0.05, exploration_fraction=0.5, gamma=0.99, ddqn=True,
        normalize_observations=False),
    ("td3", "Pendulum-v1"): dict(
        actor_kwargs={"activation": "swish"}, critic_kwargs={"activation": "swish"}, num_envs=1,
        buffer_size=10_000, fill_buffer=1000, batch_size=100, learning_rate=0.001, num_epochs=1,
        total_timesteps=10_000, gamma=0.99, polyak=0.95, max_grad_norm=100,
        exploration_noise=0.3, target_noise=0.2, target_noise_clip=0.5, policy_delay=2,
        normalize_observations=True),
}


def run(algo: str, env_id: str, seeds: int, total_steps: int | None = None) -> dict:
    warnings.filterwarnings("ignore")
    stub_seaborn()
    import jax
    import numpy as np
    import rejax

    config = dict(CONFIGS[(algo, env_id)], env=env_id)
    if total_steps:
        config["total_timesteps"] = total_steps
    total = config["total_timesteps"]
    config.update(eval_freq=total, skip_initial_evaluation=True)
    agent = rejax.get_algo(algo).create(**config)
    train = jax.jit(jax.vmap(agent.train))

    def timed(seed):
        keys = jax.random.split(jax.random.PRNGKey(seed), seeds)
        t0 = time.perf_counter()
        _, (lengths, returns) = jax.block_until_ready(train(keys))
        return time.perf_counter() - t0, np.asarray(returns)

    first_s, _ = timed(0)
    run_s, returns = timed(1)
    per_seed = returns.reshape(seeds, -1).mean(axis=1)  # the final evaluation, 128 episodes
    return {
        "peer": f"rejax {getattr(rejax, '__version__', '0.1.3')}", "algo": algo, "env": env_id,
        "seeds": seeds, "env_steps_per_seed": total, "compile_s": max(first_s - run_s, 0.0),
        "run_s": run_s, "steps_per_s": seeds * total / run_s,
        "return_mean": float(per_seed.mean()), "return_min": float(per_seed.min()),
        "return_per_seed": per_seed.tolist(), "device": jax.devices()[0].device_kind,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("algo", choices=sorted({a for a, _ in CONFIGS}))
    p.add_argument("env")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--total-steps", type=int, default=None, help="override the published budget")
    args = p.parse_args(argv)
    if (args.algo, args.env) not in CONFIGS:
        p.error(f"no published rejax config for {args.algo} on {args.env}")
    print(json.dumps(run(args.algo, args.env, args.seeds, args.total_steps)))


if __name__ == "__main__":
    sys.exit(main())
