"""Training steps/s and the return reached, ours against rejax, side by side in one command.

For each case it trains ours (through `jaxrl.train`, as the CLI does) and, where rejax is
importable, rejax's algorithm with its published config (in a subprocess: rejax needs
gymnax 0.0.9), for 1 and 64 seeds vmapped. Ours runs twice where that is fair: at rejax's config
(same envs, buffer, batch, updates per step, budget) and at our preset. Steps/s are env steps of
all seeds per second after compile; the return is the mean greedy return over each seed's final
evaluation (128 episodes, as rejax evaluates). The last column is how much the learner costs:
our training steps/s over our raw env steps/s at the same batch (seeds x envs), random actions.

    python benchmarks/train_throughput.py --json train.json
    python benchmarks/train_throughput.py --peer-path /tmp/site_rejax   # where rejax lives
    python benchmarks/train_throughput.py --quick                       # seconds on a CPU
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from common import run_script, write_json  # noqa: E402

# This process and rejax's each take a share of the GPU's memory: JAX's default (75% each,
# preallocated) would leave the second one short.
os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", "0.45")
import jax  # noqa: E402

# (name, our algo, env, our config at rejax's settings, rejax algo). Our DQN at rejax's DQN
# config: 10 envs, 50k buffer, 5k warm-up, batch 100, 5 gradient steps per 10 env steps, Polyak
# 0.98 (our tau 0.02), dueling double DQN with swish (silu). DDPG against rejax's TD3 config:
# 1 env, 10k buffer, batch 100, tau 0.05, noise 0.3, swish, 10k steps.
# One-step targets, as rejax's, whatever our presets take (flags go on top of the preset).
REJAX_DQN = dict(
    num_envs=10, buffer_size=50_000, learning_starts=5_000, batch_size=100, gradient_steps=5,
    tau=0.02, lr=1e-3, dueling=True, double=True, activation="silu", eps_end=0.05,
    exploration_fraction=0.5, max_grad_norm=10.0, hidden=(64, 64), total_steps=100_000, n_step=1)
REJAX_TD3 = dict(
    num_envs=1, buffer_size=10_000, learning_starts=1_000, batch_size=100, tau=0.05,
    actor_lr=1e-3, critic_lr=1e-3, exploration_noise=0.3, activation="silu",
    hidden=(64, 64), max_grad_norm=100.0, total_steps=10_000, n_step=1)
CASES = [
    ("ppo", "ppo", "CartPole-v1", None, "ppo"),
    ("a2c", "a2c", "CartPole-v1", None, "ppo"),
    ("dqn at rejax's config", "dqn", "CartPole-v1", REJAX_DQN, "dqn"),
    # The same with every Q-value of a TD step in one vmapped pass over stacked parameters.
    ("dqn stacked at rejax's config", "dqn", "CartPole-v1",
     dict(REJAX_DQN, stacked_forward=True), "dqn"),
    # The same with the target's Q-values of all 5 TD steps in one pass before them: 2 forward
    # passes per TD step instead of 3, the same arithmetic.
    ("dqn fused at rejax's config", "dqn", "CartPole-v1",
     dict(REJAX_DQN, fused_forward=True), "dqn"),
    # The same with the 5 TD steps written out (no inner loop) and 4 updates per iteration of
    # the chunk's loop: the same arithmetic in fewer loop iterations (kernel launches on a GPU).
    ("dqn unrolled at rejax's config", "dqn", "CartPole-v1",
     dict(REJAX_DQN, unroll_gradient_steps=True, scan_unroll=4), "dqn"),
    # Our own config for rejax's return: 4x the envs, budget, buffer and warm-up for the same
    # 10,000 updates of 5 TD steps, so a quarter of the learner's work per env step. CPU, 8
    # seeds, 128 greedy episodes each: 443.2 (worst 178.3) at 4.2x the steps/s of ours at
    # rejax's config, 415.2 (152.0); with the 50k buffer, 417.7 (134.8).
    ("dqn 40 envs", "dqn", "CartPole-v1",
     dict(REJAX_DQN, num_envs=40, total_steps=400_000, buffer_size=200_000,
          learning_starts=20_000), "dqn"),
    ("dqn preset", "dqn", "CartPole-v1", None, "dqn"),
    ("ddpg at rejax's td3 config", "ddpg", "Pendulum-v1", REJAX_TD3, "td3"),
    # 4 updates per iteration of the chunk's loop (one gradient step an update: nothing to
    # unroll inside it).
    ("ddpg unrolled at rejax's td3 config", "ddpg", "Pendulum-v1",
     dict(REJAX_TD3, scan_unroll=4), "td3"),
    ("ddpg preset", "ddpg", "Pendulum-v1", None, "td3"),
    # Four times the preset's envs for the same 5,000 updates: the learner's work per env step
    # falls 4x. CPU, 8 seeds: greedy -169.9 (worst -283) against the preset's -229.1 (-482),
    # both measured with one-step targets, before the preset took 3-step ones. Not the preset
    # because the 2021 report counts training episodes, which 16 envs spend 4x faster.
    ("ddpg 16 envs", "ddpg", "Pendulum-v1", dict(num_envs=16, total_steps=80_000), "td3"),
]
EVAL_EPISODES = 128


def _flag(name):
    return "--" + name.replace("_", "-")


def run_ours(algo, env_id, overrides, seeds, total_steps=None):
    from jaxrl.flags import parse_args
    from jaxrl.run import train

    argv = ["--algo", algo, "--env", env_id, "--num-seeds", str(seeds),
            "--eval-episodes", str(EVAL_EPISODES)]
    for k, v in (overrides or {}).items():
        if k == "total_steps" and total_steps:
            continue
        if isinstance(v, bool):
            argv.append(_flag(k) if v else _flag("no_" + k))
        else:
            argv += [_flag(k), ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    if total_steps:
        argv += ["--total-steps", str(total_steps)]
    run, cfg, _ = parse_args(argv)
    summary = train(run, cfg, quiet=True)
    per_seed = summary["eval_return_per_seed"]
    num_envs = getattr(cfg, "num_envs", 1) * getattr(cfg, "num_actors", 1)
    return {"seeds": seeds, "env_steps_per_seed": summary["env_steps_per_seed"],
            "compile_s": summary["compile_seconds"],
            "run_s": summary["train_seconds"] - summary["compile_seconds"],
            "steps_per_s": summary["steps_per_second"],
            "return_mean": float(sum(per_seed) / len(per_seed)), "return_min": min(per_seed),
            "batch": seeds * num_envs}


def raw_env_steps_per_s(env_id, batch, steps=1000):
    from env_throughput import bench_ours

    return bench_ours(env_id, batch, steps)["steps_per_s"]


def run_rejax(algo, env_id, seeds, peer_path, total_steps=None, timeout=900):
    """rejax in a subprocess; None (with the reason printed) where it is not installed."""
    env = dict(os.environ)
    if peer_path:
        env["PYTHONPATH"] = os.pathsep.join([peer_path, env.get("PYTHONPATH", "")])
    cmd = [sys.executable, os.path.join(HERE, "peers", "rejax_run.py"), algo, env_id,
           "--seeds", str(seeds)]
    if total_steps:
        cmd += ["--total-steps", str(total_steps)]
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        print(f"  rejax {algo} timed out after {timeout} s")
        return None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        print(f"  rejax {algo} skipped: {last}")
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _g(x, fmt=".3g"):
    return "-" if x is None else format(x, fmt)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1,64", help="comma-separated seed counts")
    p.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    p.add_argument("--peer-path", default=os.environ.get("REJAX_PATH"),
                   help="a folder to put first on the peer's PYTHONPATH (rejax + gymnax 0.0.9)")
    p.add_argument("--no-peer", action="store_true", help="skip rejax")
    p.add_argument("--json", default=None)
    p.add_argument("--quick", action="store_true", help="1 and 2 seeds, 3000 steps, no peer")
    args = p.parse_args(argv)
    seeds_list = [int(s) for s in args.seeds.split(",")]
    total = None
    if args.quick:
        seeds_list, total, args.no_peer = [1, 2], 3000, True
    names = [c[0] for c in CASES]
    wanted = args.cases.split(",") if args.cases else names
    unknown = [w for w in wanted if w not in names]
    if unknown:
        p.error(f"unknown case {unknown[0]!r}; choose from: {', '.join(names)}")
    cases = [c for c in CASES if c[0] in wanted]
    device = jax.devices()[0].device_kind
    print(f"device: {device}; jax {jax.__version__}; returns: greedy, {EVAL_EPISODES} episodes "
          "per seed, mean over seeds (min)")
    print(f"{'case':<32}{'seeds':>6}{'ours steps/s':>14}{'return':>16}{'rejax steps/s':>15}"
          f"{'return':>16}{'ratio':>8}{'train/raw env':>15}")
    rows, peers = [], {}
    for name, algo, env_id, overrides, peer_algo in cases:
        for seeds in seeds_list:
            ours = run_ours(algo, env_id, overrides, seeds, total)
            ours["raw_env_steps_per_s"] = raw_env_steps_per_s(env_id, ours["batch"])
            key = (peer_algo, env_id, seeds)
            if key not in peers and not args.no_peer:
                peers[key] = run_rejax(peer_algo, env_id, seeds, args.peer_path, total)
            peer = peers.get(key)
            ratio = ours["steps_per_s"] / peer["steps_per_s"] if peer else None
            rows.append({"case": name, "algo": algo, "env": env_id, "seeds": seeds,
                         "ours": ours, "peer_algo": peer_algo, "rejax": peer, "ratio": ratio})
            print(f"{name:<32}{seeds:>6}{ours['steps_per_s']:>14.3g}"
                  f"{ours['return_mean']:>9.1f} ({ours['return_min']:>5.0f})"
                  f"{_g(peer and peer['steps_per_s']):>15}"
                  f"{_g(peer and peer['return_mean'], '9.1f'):>9}"
                  f"{' (' + format(peer['return_min'], '5.0f') + ')' if peer else '':>7}"
                  f"{_g(ratio, '.2f'):>8}"
                  f"{ours['steps_per_s'] / ours['raw_env_steps_per_s']:>15.2e}", flush=True)
            results = {"device": device, "date": time.strftime("%Y-%m-%d"),
                       "jax": jax.__version__, "args": vars(args), "rows": rows}
            write_json(args.json, results)  # after every row: a run cut short keeps its rows
    return results


if __name__ == "__main__":
    run_script(main)
