# Tuned settings for the Brax robots.
# Per env id and algorithm: env steps per seed (total_steps), hyper-parameters, env_params.
# Flags and --config override them; `python -m jaxrl.train --algo A --env E --help` shows
# the values a run will use. What each reached, with its command: docs/results.md.
brax-ant:
  ppo:
    total_steps: 50000000
    num_envs: 4096
    rollout_len: 80
    num_minibatches: 32
    num_epochs: 4
    gamma: 0.97
    lr: 0.0003
    ent_coef: 0.01
    reward_scale: 10.0
    normalize_obs: true
    clip_eps: 0.3
    gae_lambda: 0.95
    max_grad_norm: 1.0
    grad_clip: global  # as measured (7,138 greedy)
    hidden: [256, 256]
    activation: silu
  # A starting point: on an H200 (2026-12-24, 4 seeds, 7 programs sharing the GPU) its training
  # return rose to 1,240 at 28.7M steps, then collapsed (greedy -1,361 median at 62M, 421 s).
  a2c:
    total_steps: 100000000
    num_envs: 2048
    rollout_len: 16
    num_minibatches: 8
    gamma: 0.97
    lr: 0.0003
    opt_eps: 1.0e-8
    ent_coef: 0.001
    normalize_obs: true
    normalize_rewards: true
    squash: true
    init_log_std: -0.5
    gae_lambda: 0.95
    normalize_advantages: true
    max_grad_norm: 1.0
    hidden: [256, 256]
    activation: silu
  # The off-policy scale recipe (FastTD3's structure, Seo et al. 2025): 1,024 envs into one
  # 2.1M-transition buffer on the device (0.55 GB a seed), minibatches of 8,192, 2 gradient
  # steps per step of all envs, wide LayerNorm critics over 101 atoms (C51), 3-step targets,
  # per-env noise std in [0.001, 0.4]. Measured (4 seeds, greedy median [min, max], wall-clock
  # with compile): SAC alone on an H100, 7,024 [5,681, 7,780] at 18.0M steps a seed in 466 s
  # (1.78e5 steps/s); DDPG alone on an H200, 6,219 [3,972, 7,106] at 17.4M in 297 s (3.16e5
  # steps/s); TD3 alone on an H200, 7,162 [2,675, 7,738] at 26.0M in 469 s (2.61e5 steps/s).
  # SAC and TD3 were still rising at their limits (docs/results.md); DDPG falls later (5,129
  # [4,150, 6,093] at 31.9M in 468 s), so its preset stops where its best record did.
  ddpg:
    total_steps: 17408000
    num_envs: 1024
    buffer_size: 2097152
    batch_size: 8192
    learning_starts: 16384
    gradient_steps: 2
    gamma: 0.97
    n_step: 3
    tau: 0.1
    actor_lr: 0.0003
    critic_lr: 0.0003
    hidden: [512, 256, 128]
    critic_hidden: [1024, 512, 256]
    layer_norm: true
    num_atoms: 101
    v_min: -50.0
    v_max: 300.0
    per_env_noise: true
    exploration_noise: 0.4
    exploration_noise_min: 0.001
    normalize_obs: true
  td3:
    total_steps: 50000000
    num_envs: 1024
    buffer_size: 2097152
    batch_size: 8192
    learning_starts: 16384
    gradient_steps: 2
    gamma: 0.97
    n_step: 3
    tau: 0.1
    actor_lr: 0.0003
    critic_lr: 0.0003
    hidden: [512, 256, 128]
    critic_hidden: [1024, 512, 256]
    layer_norm: true
    num_atoms: 101
    v_min: -50.0
    v_max: 300.0
    per_env_noise: true
    exploration_noise: 0.4
    exploration_noise_min: 0.001
    target_noise: 0.001
    normalize_obs: true
  sac:
    total_steps: 50000000
    num_envs: 1024
    buffer_size: 2097152
    batch_size: 8192
    learning_starts: 16384
    gradient_steps: 2
    gamma: 0.97
    n_step: 3
    tau: 0.1
    actor_lr: 0.0003
    critic_lr: 0.0003
    alpha_lr: 0.0003
    init_alpha: 0.01
    hidden: [512, 256, 128]
    critic_hidden: [1024, 512, 256]
    layer_norm: true
    num_atoms: 101
    v_min: -50.0
    v_max: 300.0
    normalize_obs: true
