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
  a2c:  # a starting point, not yet measured (docs/benchmarks.md has the command)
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
  ddpg:
    total_steps: 5000000
    num_envs: 128
    batch_size: 512
    buffer_size: 1000000
    learning_starts: 8192
    gradient_steps: 32
    gamma: 0.97
    actor_lr: 0.0003
    critic_lr: 0.0003
    normalize_obs: true
    hidden: [256, 256]
  td3:
    total_steps: 5000000
    num_envs: 128
    batch_size: 512
    buffer_size: 1000000
    learning_starts: 8192
    gradient_steps: 32
    gamma: 0.97
    actor_lr: 0.0003
    critic_lr: 0.0003
    normalize_obs: true
    hidden: [256, 256]
  sac:  # a starting point, not yet measured (docs/benchmarks.md has the command)
    total_steps: 5000000
    num_envs: 128
    batch_size: 512
    buffer_size: 1000000
    learning_starts: 8192
    gradient_steps: 32
    gamma: 0.97
    actor_lr: 0.0003
    critic_lr: 0.0003
    normalize_obs: true
    hidden: [256, 256]
