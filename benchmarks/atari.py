"""Atari: env steps/s of ale-py's XLA path against the host paths, then DQN on Pong, Breakout
and Enduro for a wall-clock budget each, compared with the published numbers; one command.

Parts (`--parts`, comma-separated):
- `env`: random actions at `--envs` games with the same preprocessing (frame skip 4 + max-pool,
  84x84 grayscale, 4-frame stack, 30 no-ops): ours (`envs.atari.AtariVecEnv`, ale-py's XLA
  custom calls inside one jitted `lax.scan`); ale-py's `AtariVectorEnv` stepped from Python
  (numpy in, numpy out: the same C++ pool, host path); and gymnasium's `AsyncVectorEnv` over
  `ALE/<game>-v5` with `AtariPreprocessing` + `FrameStackObservation` (one process per env).
- `train`: `python -m jaxrl.train --algo dqn --env ALE/<game>-v5 --time-limit T` for each
  game, all games at once (each with its share of the CPU cores for its emulators and of the
  GPU's memory); frames trained, the mean score of the last 100 training episodes (scored to
  game over, raw reward) and of the epsilon-0.05 evaluation, against the report's DQN and the
  Nature DQN at 50M frames.

    python benchmarks/atari.py --out $OUT/atari --json $OUT/atari.json
    python benchmarks/atari.py --quick          # a CPU smoke run
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from common import run_script, write_json  # noqa: E402

# Mean episode reward: the report we build on (DQN), and Mnih et al. 2015 (Nature DQN, 50M frames).
REFERENCE = {"Pong": (7.0, 18.9), "Breakout": (35.0, 401.0), "Enduro": (160.0, 302.0)}


def bench_xla(game: str, num_envs: int, steps: int, threads: int) -> dict:
    import jax

    from envs.atari import AtariVecEnv

    env = AtariVecEnv(f"ALE/{game}-v5", num_envs, num_threads=threads)
    obs, state = jax.jit(env.reset)(jax.random.key(0))  # reset outside the timing, as the peers

    def run(state, key):
        def body(state, k):
            obs, state, reward, *_ = env.step(k, state, env.sample_actions(k))
            return state, reward

        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, rewards.sum()

    run = jax.jit(run)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(run(state, jax.random.key(1)))  # compile + a first run
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for i in range(2):
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(run(state, jax.random.key(2 + i)))
        best = min(best, time.perf_counter() - t0)
    env.close()
    return {"compile_s": compile_s, "steps_per_s": num_envs * steps / best}


def bench_ale_host(game: str, num_envs: int, steps: int, threads: int) -> dict:
    import numpy as np
    from ale_py.vector_env import AtariVectorEnv

    from envs.atari import game_name

    env = AtariVectorEnv(game_name(game), num_envs, num_threads=threads, noop_max=30)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, env.single_action_space.n, (steps, num_envs))
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    dt = time.perf_counter() - t0
    env.close()
    return {"steps_per_s": num_envs * steps / dt}


def _has_cv2() -> bool:
    try:
        import cv2  # noqa: F401
    except ImportError:
        return False
    return True


def _gym_atari(game, full: bool):
    def thunk():
        import ale_py
        import gymnasium as gym

        gym.register_envs(ale_py)
        if full:  # gymnasium's own preprocessing (needs opencv)
            env = gym.make(f"ALE/{game}-v5", frameskip=1, repeat_action_probability=0.0)
            env = gym.wrappers.AtariPreprocessing(env, noop_max=30, frame_skip=4, screen_size=84)
        else:  # ALE's frame skip and grayscale only: less work than ours (no max-pool, resize)
            env = gym.make(f"ALE/{game}-v5", frameskip=4, repeat_action_probability=0.0,
                           obs_type="grayscale")
        return gym.wrappers.FrameStackObservation(env, 4)

    return thunk


def bench_gymnasium(game: str, num_envs: int, steps: int) -> dict:
    """gymnasium's AsyncVectorEnv (one process per env). Without opencv, gymnasium's
    AtariPreprocessing cannot run: the peer then skips the 84x84 resize and the max-pool, so it
    does less work per step than ours and the ratio is a lower bound ("preprocessing" says)."""
    import gymnasium as gym
    import numpy as np

    full = _has_cv2()
    env = gym.vector.AsyncVectorEnv([_gym_atari(game, full)] * num_envs, context="spawn")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.integers(0, env.single_action_space.n, num_envs))
    dt = time.perf_counter() - t0
    env.close()
    return {"steps_per_s": num_envs * steps / dt,
            "preprocessing": "AtariPreprocessing 84x84" if full else
            "frameskip 4 + grayscale 210x160 (no opencv: no resize, no max-pool)"}


def env_part(games, num_envs, steps, gym_envs, gym_steps, threads) -> list[dict]:
    rows = []
    print(f"{'game':<10}{'envs':>6}{'ours (XLA)':>14}{'ale-py host':>14}{'ratio':>7}"
          f"{'gymnasium async':>17}{'ratio':>7}", flush=True)
    for game in games:
        ours = bench_xla(game, num_envs, steps, threads)
        host = bench_ale_host(game, num_envs, steps, threads)
        gym_row = bench_gymnasium(game, gym_envs, gym_steps) if gym_envs else None
        row = {"game": game, "num_envs": num_envs, "ours": ours, "ale_host": host,
               "gymnasium_async": gym_row, "gymnasium_envs": gym_envs,
               "ratio_vs_host": ours["steps_per_s"] / host["steps_per_s"],
               "ratio_vs_gymnasium": ours["steps_per_s"] / gym_row["steps_per_s"]
               if gym_row else None}
        rows.append(row)
        print(f"{game:<10}{num_envs:>6}{ours['steps_per_s']:>14.3e}{host['steps_per_s']:>14.3e}"
              f"{row['ratio_vs_host']:>7.2f}"
              + (f"{gym_row['steps_per_s']:>17.3e}{row['ratio_vs_gymnasium']:>7.1f}"
                 if gym_row else f"{'-':>17}{'-':>7}"), flush=True)
    if rows and rows[0]["gymnasium_async"]:
        print(f"gymnasium peer: {rows[0]['gymnasium_envs']} processes, "
              f"{rows[0]['gymnasium_async']['preprocessing']}")
    return rows


def last_episodes_mean(metrics_csv: str, episodes: int = 100) -> float | None:
    """Mean score of (about) the last `episodes` finished training episodes, from the run's
    per-chunk metrics (episodes and their mean return per chunk), newest chunks first."""
    with open(metrics_csv) as f:
        rows = [r for r in csv.DictReader(f)]
    total, weight = 0.0, 0.0
    for r in reversed(rows):
        n = float(r.get("episodes") or 0)
        if n > 0 and r.get("episode_return") not in ("", "nan", None):
            total += n * float(r["episode_return"])
            weight += n
        if weight >= episodes:
            break
    return total / weight if weight else None


def train_part(games, out, time_limit, threads, extra, mem_fraction) -> list[dict]:
    procs = {}
    for game in games:
        run_dir = os.path.join(out, game.lower())
        cmd = [sys.executable, "-m", "jaxrl.train", "--algo", "dqn", "--env", f"ALE/{game}-v5",
               "--time-limit", str(time_limit), "--out", run_dir, "--quiet",
               "--env-param", f"num_threads={threads}", *extra]
        env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               "XLA_PYTHON_CLIENT_MEM_FRACTION": str(mem_fraction)}
        log = open(os.path.join(out, f"{game.lower()}.log"), "w")
        procs[game] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env),
                       run_dir, log)
    rows = []
    for game, (proc, run_dir, log) in procs.items():
        rc = proc.wait()
        log.close()
        summary_path = os.path.join(run_dir, "summary.json")
        if rc != 0 or not os.path.exists(summary_path):
            with open(log.name) as f:
                tail = f.read().strip().splitlines()[-1:] or ["(no output)"]
            print(f"  {game}: failed (exit {rc}): {tail[0]}")
            rows.append({"game": game, "failed": tail[0]})
            continue
        with open(summary_path) as f:
            s = json.load(f)
        report, nature = REFERENCE.get(game, (None, None))
        rows.append({"game": game, "frames": 4 * s["env_steps_per_seed"],
                     "train_seconds": s["train_seconds"], "compile_seconds": s["compile_seconds"],
                     "steps_per_second": s["steps_per_second"],
                     "train_score_last100": last_episodes_mean(os.path.join(run_dir,
                                                                            "metrics.csv")),
                     "eval_score": s["eval_return_mean"],
                     "eval_episodes": s["eval_episodes_per_seed"],
                     "report_dqn": report, "nature_dqn_50M": nature})
    print(f"{'game':<10}{'frames':>12}{'wall s':>8}{'steps/s':>9}{'train (last 100)':>18}"
          f"{'eval (eps .05)':>16}{'report':>8}{'Nature':>8}")
    for r in rows:
        if "failed" in r:
            continue
        tr = r["train_score_last100"]
        print(f"{r['game']:<10}{r['frames']:>12,}{r['train_seconds']:>8.0f}"
              f"{r['steps_per_second']:>9,}{tr if tr is not None else float('nan'):>18.1f}"
              f"{r['eval_score']:>16.1f}{r['report_dqn'] or float('nan'):>8.1f}"
              f"{r['nature_dqn_50M'] or float('nan'):>8.1f}")
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default="env,train")
    p.add_argument("--games", default="Pong,Breakout,Enduro")
    p.add_argument("--envs", type=int, default=64, help="games per pool (env part)")
    p.add_argument("--steps", type=int, default=500, help="scan length (env part)")
    p.add_argument("--gym-envs", type=int, default=16, help="gymnasium async envs (0: skip)")
    p.add_argument("--gym-steps", type=int, default=200)
    p.add_argument("--threads", type=int, default=0,
                   help="emulator threads per pool (0: ale-py's default, all cores)")
    p.add_argument("--time-limit", type=float, default=540.0, help="seconds per training run")
    p.add_argument("--train-threads", type=int, default=5, help="emulator threads per run")
    p.add_argument("--mem-fraction", type=float, default=0.3, help="GPU memory share per run")
    p.add_argument("--extra", default="", help="extra flags for the training runs")
    p.add_argument("--out", default=None, help="folder of the training runs")
    p.add_argument("--json", default=None)
    p.add_argument("--quick", action="store_true", help="a seconds-long CPU smoke run")
    args = p.parse_args(argv)
    extra = args.extra.split()
    if args.quick:
        args.games, args.envs, args.steps, args.gym_envs, args.gym_steps = "Pong", 4, 20, 2, 10
        args.time_limit, args.train_threads = 0.0, 2
        extra = ["--total-steps", "1024", "--num-envs", "4", "--buffer-size", "512",
                 "--learning-starts", "4096", "--batch-size", "4", "--eval-episodes", "1",
                 "--env-param", "max_episode_frames=400", *extra]
    parts = args.parts.split(",")
    unknown = set(parts) - {"env", "train"}
    if unknown:
        p.error(f"unknown part {sorted(unknown)[0]!r}; choose env, train")
    games = args.games.split(",")
    import jax

    device = jax.devices()[0].device_kind
    results = {"device": device, "date": time.strftime("%Y-%m-%d"), "jax": jax.__version__,
               "cpu_cores": os.cpu_count(), "args": vars(args)}
    print(f"device: {device}, {os.cpu_count()} CPU cores")
    if "env" in parts:
        results["env"] = env_part(games, args.envs, args.steps, args.gym_envs, args.gym_steps,
                                  args.threads)
        write_json(args.json, results)
    if "train" in parts:
        import tempfile

        out = args.out or tempfile.mkdtemp(prefix="jaxrl_atari_")
        os.makedirs(out, exist_ok=True)
        results["train"] = train_part(games, out, args.time_limit, args.train_threads, extra,
                                      args.mem_fraction)
        write_json(args.json, results)
    return results


if __name__ == "__main__":
    run_script(main)
