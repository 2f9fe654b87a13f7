"""Typed run configuration: the algorithm registry, tuned presets, validation with one-line errors.

A run is described by a `RunConfig` (what to train, for how long, where to write) plus the
algorithm's own config dataclass (its hyper-parameters). Both are plain dataclasses, written to
`config.json` in the run folder, from which `--config` re-creates the same run.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

import envs
from envs.core import Box, Discrete

# name -> (module, config class, action spaces it supports, one-line description)
ALGORITHMS: dict[str, tuple[str, str, tuple[str, ...], str]] = {
    "ppo": ("jaxrl.agents.ppo", "PPOConfig", ("discrete", "continuous"),
            "proximal policy optimisation (clipped surrogate)"),
    "a2c": ("jaxrl.agents.a2c", "A2CConfig", ("discrete", "continuous"),
            "synchronous advantage actor-critic"),
    "reinforce": ("jaxrl.agents.reinforce", "ReinforceConfig", ("discrete", "continuous"),
                  "Monte-Carlo policy gradient with a baseline"),
    "a3c": ("jaxrl.agents.a3c", "A3CConfig", ("discrete", "continuous"),
            "asynchronous advantage actor-critic, emulated with real staleness"),
    "dqn": ("jaxrl.agents.dqn", "DQNConfig", ("discrete",), "deep Q-network, double / dueling"),
    "ddpg": ("jaxrl.agents.ddpg", "DDPGConfig", ("continuous",),
             "deep deterministic policy gradient"),
    "td3": ("jaxrl.agents.td3", "TD3Config", ("continuous",),
            "twin delayed DDPG (twin critics, target smoothing, delayed actor)"),
}

DEFAULT_ALGO = "ppo"
DEFAULT_ENV = "CartPole-v1"

# Tuned settings per (algo, env): total env steps per seed, config overrides and (under
# "env_params") env params. Flags and config files override these.
PRESETS: dict[tuple[str, str], dict[str, Any]] = {
    # 24 envs x 128 steps per update, 4 epochs of 4 minibatches: three times the samples of the
    # default per gradient step, so that the learner costs less per env step. CPU, 64 seeds, 8
    # greedy episodes each: every seed at 500 (as were 16 envs / 400k; 32 envs / 1M left one
    # seed at 239).
    ("ppo", "CartPole-v1"): {"total_steps": 600_000, "num_envs": 24},
    # Standardised advantages: 8 of 8 seeds at 500 (without: 2 of 4 at jax 0.9.2 / flax 0.12.6).
    # A small entropy bonus and 1M steps: 32 seeds, greedy mean 489.7 and 491.7 (worst 299, 366)
    # in two samples, against 450.3 (worst 81, 64 seeds) for 500k steps at ent_coef 0.01.
    ("a2c", "CartPole-v1"): {"total_steps": 1_000_000, "lr": 1e-3, "normalize_advantages": True,
                             "ent_coef": 0.003},
    ("reinforce", "CartPole-v1"): {"total_steps": 500_000, "lr": 5e-3},
    ("a2c", "Acrobot-v1"): {"total_steps": 500_000, "lr": 1e-3},
    ("a3c", "CartPole-v1"): {"total_steps": 500_000, "lr": 5e-4, "optimizer": "adam"},
    ("dqn", "CartPole-v1"): {"total_steps": 80_000, "gradient_steps": 4, "target_update_period": 125,
                             "batch_size": 64, "loss": "mse", "hidden": (128, 128),
                             "lr": 5e-4, "exploration_fraction": 0.2, "eps_end": 0.01},
    # rl-zoo's settings, with its env-step periods turned into updates of num_envs steps.
    ("dqn", "Acrobot-v1"): {"total_steps": 100_000, "gradient_steps": 4, "target_update_period": 63,
                            "hidden": (256, 256), "lr": 6.3e-4, "exploration_fraction": 0.12,
                            "eps_end": 0.1},
    ("dqn", "MountainCar-v0"): {"total_steps": 120_000, "gradient_steps": 2, "buffer_size": 10_000,
                                "target_update_period": 150, "hidden": (256, 256), "lr": 4e-3,
                                "gamma": 0.98, "exploration_fraction": 0.2, "eps_end": 0.07},
    # rl-zoo's DQN settings (lr, net, exploration, a 256-env-step target period) with 16 envs
    # and 4 TD steps of batch 256 per update. H100, 8 seeds: greedy median 247, 111 s with
    # compile (benchmarks/RESULTS.md).
    ("dqn", "LunarLander-v3"): {"total_steps": 300_000, "num_envs": 16, "gradient_steps": 4,
                                "batch_size": 256, "target_update_period": 16, "lr": 6.3e-4,
                                "hidden": (256, 256), "exploration_fraction": 0.12,
                                "eps_end": 0.1},
    # The other landers' agents, set for a GPU run of 5 minutes (LunarLander) or 10 (Mars) at 8
    # seeds, where one env step of the full solver costs a few milliseconds whatever the batch:
    # on-policy agents take many envs per seed, so that each sequential step carries a large
    # batch. Starting points, not tuned values: benchmarks/RESULTS.md records what they reached.
    # A2C: GAE(0.95) over 8-step rollouts of 256 envs, standardised advantages, lr 1e-3 decayed
    # to 0 over 10M steps. H200, 8 seeds, 5 minutes: greedy median 90.0, sampled 145.4, 4 of 8
    # seeds' training average at 200; at lr 4e-4, 35.4 and 22.2; the old preset (64 envs x 16
    # steps, 4e-4, H100) -44.1 and 83.2 (benchmarks/RESULTS.md, stop 41). H100, this preset, all
    # 10M steps in 258 s: 88.6 and 104.7; 512 envs (17M in 229 s): 25.8 and 69.8, a late fall
    # (stop 44). CPU, the old preset at 5M: at lr 1e-3, 4 of 4 seeds peaked at 150-166 by ~2M
    # steps and fell to -97 to -142.
    ("a2c", "LunarLander-v3"): {"total_steps": 10_000_000, "num_envs": 256, "rollout_len": 8,
                                "gae_lambda": 0.95, "normalize_advantages": True, "lr": 1e-3,
                                "anneal_lr": True, "ent_coef": 0.01},
    # A3C: 16 actor-learners of 4 envs, each pushing a 16-step GAE gradient into shared Adam.
    # CPU, 2 seeds: it peaks at 98-148 by 0.7M steps and falls back; decaying the rate
    # (anneal_lr, from 5e-4 down to 5e-5) did not keep it up (benchmarks/RESULTS.md). H200, 8
    # seeds, 5 minutes: greedy median 4.4 at 16 envs per actor, -67.2 here (H100; stops 40, 41).
    ("a3c", "LunarLander-v3"): {"total_steps": 5_000_000, "num_actors": 16, "envs_per_actor": 4,
                                "t_max": 16, "gae_lambda": 0.95, "normalize_advantages": True,
                                "optimizer": "adam", "lr": 5e-4},
    # REINFORCE: 500-step windows of 256 envs (a landing takes 200-400 steps), a value baseline,
    # lr 1e-2. H200, 8 seeds, 5 minutes with compile: greedy median 226.5 (13.3M steps) and, 8
    # other seeds in a sweep, 235.2; at lr 3e-3 -45.8. 64 envs at 3e-3 (CPU, 5M): sampled 73-103
    # and, at 1e-2 and 8 envs, a collapse (benchmarks/RESULTS.md, stops 38 and 41).
    ("reinforce", "LunarLander-v3"): {"total_steps": 12_000_000, "num_envs": 256,
                                      "rollout_len": 500, "lr": 1e-2, "ent_coef": 0.0},
    # rl-zoo's DDPG settings (noise 0.1, 400x300 nets, 10k warm-up, 300k steps) with 16 envs and
    # 8 steps of batch 256 per update (0.5 gradient steps per env step).
    ("ddpg", "LunarLanderContinuous-v3"): {"total_steps": 300_000, "num_envs": 16,
                                           "gradient_steps": 8, "batch_size": 256,
                                           "buffer_size": 300_000, "learning_starts": 10_000,
                                           "hidden": (400, 300), "exploration_noise": 0.1},
    # 3-step targets: CPU, 8 seeds x 1000 greedy episodes, greedy success 69.8% (worst seed 68%)
    # against 67.4% (53%) one-step, first success at episode 26.5 against 54.5, for the same
    # time; any policy's bound is ~74% (benchmarks/pendulum_optimum.py).
    ("ddpg", "Pendulum-v1"): {"total_steps": 20_000, "n_step": 3},
    ("td3", "Pendulum-v1"): {"total_steps": 20_000},
    # Temporally correlated, large exploration and a slower actor: a 2x2 sweep over noise
    # (0.5, 0.8) x actor lr (1e-3, 3e-4), 2 seeds each, CPU: 0.8 / 3e-4 greedy 93.3 (min 92.3).
    ("ddpg", "MountainCarContinuous-v0"): {"total_steps": 40_000, "noise": "ou",
                                           "exploration_noise": 0.8, "actor_lr": 3e-4},
    ("ppo", "Pendulum-v1"): {"total_steps": 200_000, "num_envs": 16, "rollout_len": 256,
                             "num_epochs": 10, "num_minibatches": 32, "gamma": 0.95, "lr": 1e-3},
}
# The Mars lander: each LunarLander preset with the 10-minute budget. DQN explores down to 2%
# (a landing needs 0.5 s at rest, Box2D's sleep rule, which one random engine firing breaks).
# Mars A2C: LunarLander's wide batch (256 envs x 8 steps, lr 1e-3 decayed) for 16M steps, what a
# GPU runs in the 10 minutes. H100, 8 seeds, 414 s with compile: landed 0, 1, 1, 2, 0, 7, 1, 2 of
# 50 (median 1), no seed landing over 7% of its training episodes; the old 64 x 16 at 4e-4 (10M,
# ~13 minutes of sequential steps on a GPU) landed 0 and 1 of 32 on the CPU (RESULTS, stop 46).
for _algo, _lunar, _mars, _steps in (
        ("dqn", "LunarLander-v3", "MarsLander-v0", 1_000_000),
        ("a2c", "LunarLander-v3", "MarsLander-v0", 16_000_000),
        ("a3c", "LunarLander-v3", "MarsLander-v0", 10_000_000),
        ("reinforce", "LunarLander-v3", "MarsLander-v0", 10_000_000),
        ("ddpg", "LunarLanderContinuous-v3", "MarsLanderContinuous-v0", 1_000_000)):
    PRESETS[(_algo, _mars)] = {**PRESETS[(_algo, _lunar)], "total_steps": _steps}
PRESETS[("dqn", "MarsLander-v0")].update(eps_end=0.02, exploration_fraction=0.1)
# LayerNorm in the Q-network and the sleep timer in the observation (an env param: the landing
# rule's 0.5 s at rest, which the spec's 8 numbers hide). CPU, 1M steps, 2 seeds, 50 greedy
# episodes: landed 39 and 41 (gamma 0.99), against 21 and 30 without either (gamma 0.98) and
# the report's 30. 300k x 4 seeds: 82 of 128 against 40 (benchmarks/RESULTS.md).
PRESETS[("dqn", "MarsLander-v0")].update(layer_norm=True, env_params={"observe_rest": True})
# REINFORCE on Mars: episodic batches (every env reset at the start of each rollout; the episodes
# that start by step rollout_len - 1,000 count). 32 envs x 2,000 steps at lr 1.2e-2 (CPU, 10.3M
# steps, 4 seeds, 50 greedy episodes: landed 24, 0, 0, 9) runs 312k sequential steps, ~26 minutes
# on an H100 at ~5 ms a lander step; a step costs about the same for 8 x 256 envs, so the preset
# takes 256 envs x 1,000 steps (each env's first episode) at twice the rate, 20M steps, which fit
# the 10 minutes. H100, 8 seeds, 17.4M steps in 464 s with compile: landed 0, 8, 0, 23, 19, 0,
# 0, 11 of 50 (median 4), 3 seeds landing in training; four seeds' training episodes hover on the
# flag (return ~500, the +0.5 a step on it). A sweep of 8 other seeds a rate (19.7M steps): 1
# of 8 seeds landed in training at 1.2e-2, 6 of 8 at 2.4e-2 (benchmarks/RESULTS.md, stops 35-37
# and 45).
PRESETS[("reinforce", "MarsLander-v0")].update(num_envs=256, rollout_len=1000, episodic=True,
                                               lr=2.4e-2, total_steps=20_000_000)
# The Ant: Brax PPO's published settings (4096 envs; 2048 x 32 sequences of 5 steps per batch =
# 4096 envs x 80 steps; 4 epochs of 32 minibatches; discount 0.97; lr 3e-4; entropy 1e-2; reward
# scaling 10; normalised observations; clip 0.3), with one 80-step rollout per env.
_ANT_PPO = {"total_steps": 50_000_000, "num_envs": 4096, "rollout_len": 80, "num_minibatches": 32,
            "num_epochs": 4, "gamma": 0.97, "lr": 3e-4, "ent_coef": 1e-2, "reward_scale": 10.0,
            "normalize_obs": True, "clip_eps": 0.3, "gae_lambda": 0.95, "max_grad_norm": 1.0,
            "hidden": (256, 256), "activation": "silu"}
PRESETS[("ppo", "brax-ant")] = _ANT_PPO
PRESETS[("a2c", "brax-ant")] = {"total_steps": 50_000_000, "num_envs": 4096, "rollout_len": 5,
                                "gamma": 0.97, "lr": 3e-4, "ent_coef": 1e-2, "reward_scale": 10.0,
                                "normalize_obs": True, "gae_lambda": 0.95,
                                "normalize_advantages": True, "max_grad_norm": 1.0,
                                "hidden": (256, 256), "activation": "silu"}
# DDPG / TD3 on the Ant, at the scale of Brax's SAC: 128 envs, batch 512, a 1M replay started
# at 8,192 transitions, discount 0.97, lr 3e-4, normalised observations; 32 gradient steps per
# 128 env steps. Not yet measured on a GPU (benchmarks/ant.py --parts ddpg,td3).
_ANT_OFF_POLICY = {"total_steps": 5_000_000, "num_envs": 128, "batch_size": 512,
                   "buffer_size": 1_000_000, "learning_starts": 8_192, "gradient_steps": 32,
                   "gamma": 0.97, "actor_lr": 3e-4, "critic_lr": 3e-4, "normalize_obs": True,
                   "hidden": (256, 256)}
PRESETS[("ddpg", "brax-ant")] = _ANT_OFF_POLICY
PRESETS[("td3", "brax-ant")] = _ANT_OFF_POLICY
# Atari (every ALE/ game): the Nature DQN's network and replay ratio (8 sampled transitions per
# env step: its 32 every 4 steps), here 4 TD steps of batch 128 per update of 64 games; the
# target copied every 150 updates (9,600 env steps; Nature: 10k); Huber loss; epsilon decayed
# over 1M env steps to 0.01 (Dopamine / CleanRL); Adam at 1e-4; double DQN.
PRESETS[("dqn", "ALE/*")] = {"total_steps": 10_000_000, "num_envs": 64, "buffer_size": 100_000,
                             "batch_size": 128, "learning_starts": 20_000, "gradient_steps": 4,
                             "target_update_period": 150, "lr": 1e-4, "loss": "huber",
                             "double": True, "eps_end": 0.01, "exploration_steps": 1_000_000,
                             "max_grad_norm": 10.0}
# A2C on Atari: Mnih et al. 2016's synchronous setting (16 games, 5-step returns, RMSProp 7e-4,
# entropy 0.01, gradient clip 0.5), as OpenAI baselines runs it. REINFORCE: 128-step windows, only
# the steps whose life (the learning episode) ends inside the window count.
PRESETS[("a2c", "ALE/*")] = {"total_steps": 10_000_000, "num_envs": 16, "rollout_len": 5,
                             "optimizer": "rmsprop", "lr": 7e-4, "ent_coef": 0.01,
                             "vf_coef": 0.5, "max_grad_norm": 0.5}
PRESETS[("reinforce", "ALE/*")] = {"total_steps": 10_000_000, "num_envs": 16, "rollout_len": 128,
                                   "lr": 1e-4, "ent_coef": 0.01, "max_grad_norm": 0.5}
DEFAULT_TOTAL_STEPS = 500_000


class ConfigError(ValueError):
    """A bad configuration; its message is one line meant for the user."""


@dataclasses.dataclass
class RunConfig:
    algo: str = DEFAULT_ALGO
    env: str = DEFAULT_ENV
    env_params: dict = dataclasses.field(default_factory=dict)
    num_seeds: int = 1
    total_steps: int | None = None  # per seed; None = the preset's
    seed: int = 0
    chunk_updates: int = 0  # updates per jitted chunk; 0 = about 20 chunks per run
    scan_unroll: int = 1  # updates per iteration of the chunk's loop (lax.scan's unroll)
    eval_episodes: int = 32
    checkpoint_every: int = 5  # chunks between checkpoints (and always after the last chunk)
    keep_checkpoints: int = 3
    sweep: dict = dataclasses.field(default_factory=dict)  # {float hyper-parameter: [values]}
    devices: str = "1"  # "all" or N: shard runs (or one run's envs) over N devices
    time_limit: float = 0.0  # seconds of wall-clock (compile included); 0 = none
    keep_best: bool = False  # keep each seed's best policy so far (jaxrl.best)
    # > 0: score each chunk's policy by this many greedy episodes of its own (implies
    # keep_best); 0: by the chunk's training episodes
    keep_best_episodes: int = 0
    out: str | None = None


def algo_module(name: str):
    if name not in ALGORITHMS:
        raise ConfigError(f"unknown algo {name!r}; choose one of: {', '.join(ALGORITHMS)}")
    return importlib.import_module(ALGORITHMS[name][0])


def algo_config_class(name: str):
    return getattr(algo_module(name), ALGORITHMS[name][1])


def preset(algo: str, env_id: str) -> dict[str, Any]:
    if env_id.startswith("ALE/") and (algo, env_id) not in PRESETS:
        return dict(PRESETS.get((algo, "ALE/*"), {}))
    return dict(PRESETS.get((algo, env_id), {}))


def make_env(run: RunConfig, num_envs: int | None = None):
    """(env, params) of a run. Batch-level envs need the agent's `num_envs`: an Atari id
    ('ALE/...') builds ale-py's pool of emulators (envs.atari), a 'gym:<id>' one a gymnasium
    vector env stepped by host callbacks (envs.gym_import)."""
    from envs import atari, gym_import

    try:
        if atari.is_atari(run.env):
            return atari.make(run.env, num_envs or 1, **run.env_params)
        if gym_import.is_gym_import(run.env):
            return gym_import.make(run.env, num_envs or 1, **run.env_params)
        return envs.make(run.env, **run.env_params)
    except (ValueError, ImportError) as e:
        raise ConfigError(str(e).splitlines()[0]) from None


# Algorithms that train on Atari (a batch-level env: one seed per process, no vmap over seeds).
ATARI_ALGOS = ("dqn", "a2c", "reinforce")


def _validate_batch_env(run: RunConfig, atari: bool) -> None:
    if atari and run.algo not in ATARI_ALGOS:
        raise ConfigError(f"{run.algo} does not train on Atari yet; use --algo "
                          f"{' or '.join(ATARI_ALGOS)}")
    if run.algo == "a3c":
        raise ConfigError("a3c steps its own envs per actor; it needs a JAX env")
    if run.num_seeds != 1 or run.sweep or run.devices != "1":
        kind = "Atari" if atari else "a gymnasium env"
        raise ConfigError(f"{kind} runs one seed per process (its envs are host state): "
                          "--num-seeds 1, no --sweep, --devices 1")


# Integer hyper-parameters whose 0 means "not set, use the other option" (see their --help).
ZERO_MEANS_UNSET = ("exploration_steps",)


def validate(run: RunConfig, algo_cfg) -> None:
    """Raise ConfigError (one line) for anything that cannot run."""
    algo_module(run.algo)
    from envs import atari, gym_import

    if atari.is_atari(run.env) or gym_import.is_gym_import(run.env):
        _validate_batch_env(run, atari.is_atari(run.env))
    env, env_params = make_env(run, getattr(algo_cfg, "num_envs", None))
    try:
        _validate(run, algo_cfg, env, env_params)
    finally:
        if hasattr(env, "close"):  # an Atari pool: the run builds its own
            env.close()


def _validate(run: RunConfig, algo_cfg, env, env_params) -> None:
    for name in ("num_seeds", "eval_episodes", "keep_checkpoints"):
        if getattr(run, name) <= 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be positive, got {getattr(run, name)}")
    if run.total_steps is not None and run.total_steps <= 0:
        raise ConfigError(f"--total-steps must be positive, got {run.total_steps}")
    from jaxrl import sharding

    try:
        n_devices = len(sharding.devices(run.devices))
    except sharding.ShardingError as e:
        raise ConfigError(str(e)) from None
    runs = run.num_seeds
    for values in run.sweep.values():
        runs *= max(len(values), 1)
    if n_devices > 1 and runs > 1 and runs % n_devices:
        raise ConfigError(f"--devices {run.devices}: {runs} runs do not split evenly over "
                          f"{n_devices} devices")
    if n_devices > 1 and runs == 1 and getattr(algo_cfg, "num_envs", n_devices) % n_devices:
        raise ConfigError(f"--devices {run.devices}: one run's {algo_cfg.num_envs} envs do not "
                          f"split evenly over {n_devices} devices")
    if not run.time_limit >= 0:
        raise ConfigError(f"--time-limit must be >= 0 seconds (0: none), got {run.time_limit}")
    if run.scan_unroll < 1:
        raise ConfigError(f"--scan-unroll must be >= 1, got {run.scan_unroll}")
    if run.keep_best_episodes and getattr(env, "is_batch_env", False):
        raise ConfigError(f"--keep-best-episodes plays JAX envs; {run.env} is a batch-level env "
                          "(use --keep-best alone: its training episodes score it)")
    for name in ("chunk_updates", "checkpoint_every", "keep_best_episodes"):
        if getattr(run, name) < 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(run, name)}")
    space = env.action_space if getattr(env, "is_batch_env", False) else \
        env.action_space(env_params)
    kind = "discrete" if isinstance(space, Discrete) else "continuous"
    if isinstance(space, Box) and len(space.shape) != 1:
        raise ConfigError(f"{run.env} has a {space.shape}-shaped action space; only vectors work")
    obs_space = env.observation_space if getattr(env, "is_batch_env", False) else \
        env.observation_space(env_params)
    if getattr(algo_cfg, "stacked_forward", False) and len(obs_space.shape) == 3:
        raise ConfigError("--stacked-forward works with MLP nets only; image observations use "
                          "the Nature CNN")
    if kind not in ALGORITHMS[run.algo][2]:
        other = "continuous" if kind == "discrete" else "discrete"
        raise ConfigError(
            f"{run.algo} needs a {other} action space but {run.env} has a {kind} one"
        )
    zero_means_unset = ZERO_MEANS_UNSET + getattr(algo_cfg, "zero_means_unset", ())
    for f in dataclasses.fields(algo_cfg):
        value = getattr(algo_cfg, f.name)
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            continue
        if isinstance(value, int) and f.name in zero_means_unset and value < 0:
            raise ConfigError(f"{flag} must be >= 0 (0: unset), got {value}")
        if isinstance(value, int) and f.name not in zero_means_unset and value <= 0:
            raise ConfigError(f"{flag} must be positive, got {value}")
        if isinstance(value, float):
            if value != value or value in (float("inf"), float("-inf")):
                raise ConfigError(f"{flag} must be finite, got {value}")
            if f.name in ("lr", "actor_lr", "critic_lr", "max_grad_norm", "reward_scale") \
                    and value <= 0:
                raise ConfigError(f"{flag} must be > 0, got {value}")
            if f.name == "gamma" and not 0.0 < value <= 1.0:
                raise ConfigError(f"{flag} must be in (0, 1], got {value}")
            if f.name in ("gae_lambda", "tau") and not 0.0 <= value <= 1.0:
                raise ConfigError(f"{flag} must be in [0, 1], got {value}")
            if value < 0 and f.name.endswith(("_coef", "_eps", "_noise", "epsilon")):
                raise ConfigError(f"{flag} must be >= 0, got {value}")
            if f.name in ("eps_start", "eps_end", "exploration_fraction") and not 0.0 <= value <= 1.0:
                raise ConfigError(f"{flag} must be in [0, 1], got {value}")
        if isinstance(value, tuple) and (not value or any(w <= 0 for w in value)):
            raise ConfigError(f"{flag} needs positive layer widths, got {value}")
    if hasattr(algo_cfg, "activation"):
        from jaxrl.networks import ACTIVATIONS

        if algo_cfg.activation not in ACTIVATIONS:
            raise ConfigError(
                f"--activation must be one of {', '.join(ACTIVATIONS)}, got {algo_cfg.activation!r}"
            )
    if hasattr(algo_cfg, "optimizer"):
        from jaxrl.agents.common import OPTIMIZERS

        if algo_cfg.optimizer not in OPTIMIZERS:
            raise ConfigError(
                f"--optimizer must be one of {', '.join(OPTIMIZERS)}, got {algo_cfg.optimizer!r}")
    from jaxrl.agents.common import hyperparams

    floats = set(hyperparams(algo_cfg))
    for name, values in run.sweep.items():
        if name not in floats:
            raise ConfigError(f"--sweep {name}: only float hyper-parameters of {run.algo} can be "
                              f"swept: {', '.join(sorted(floats))}")
        if len(values) < 1 or len(set(values)) != len(values):
            raise ConfigError(f"--sweep {name} needs distinct values, got {values}")
    if run.sweep:
        import itertools

        for combo in itertools.product(*run.sweep.values()):
            member = dataclasses.replace(algo_cfg, **dict(zip(run.sweep, combo)))
            validate(dataclasses.replace(run, sweep={}), member)
    # Algorithm-specific checks live in each agent's `make`; surface them as ConfigError.
    try:
        algo_module(run.algo).make(env, env_params, algo_cfg, total_steps=run.total_steps)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e).splitlines()[0]) from None
