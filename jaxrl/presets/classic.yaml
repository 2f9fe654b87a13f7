# Tuned settings for the classic-control envs.
# Per env id and algorithm: env steps per seed (total_steps), hyper-parameters, env_params.
# Flags and --config override them; `python -m jaxrl.train --algo A --env E --help` shows
# the values a run will use. What each reached, with its command: docs/results.md.
CartPole-v1:
  ppo:
    total_steps: 600000
    num_envs: 24
  a2c:
    total_steps: 1000000
    lr: 0.001
    normalize_advantages: true
    normalize_rewards: true
    ent_coef: 0.003
  reinforce:
    total_steps: 500000
    lr: 0.005
  a3c:
    total_steps: 500000
    lr: 0.004  # each of the 8 actors' pushes steps lr / 8 (scale_lr)
    optimizer: adam
  dqn:
    total_steps: 80000
    gradient_steps: 4
    target_update_period: 125
    batch_size: 64
    loss: mse
    hidden: [128, 128]
    lr: 0.0005
    exploration_fraction: 0.2
    eps_end: 0.01
Acrobot-v1:
  a2c:
    total_steps: 500000
    lr: 0.001
  dqn:
    total_steps: 100000
    gradient_steps: 4
    target_update_period: 63
    hidden: [256, 256]
    lr: 0.00063
    exploration_fraction: 0.12
    eps_end: 0.1
MountainCar-v0:
  dqn:
    total_steps: 120000
    gradient_steps: 2
    buffer_size: 10000
    target_update_period: 150
    hidden: [256, 256]
    lr: 0.004
    gamma: 0.98
    exploration_fraction: 0.2
    eps_end: 0.07
Pendulum-v1:
  ddpg:
    total_steps: 20000
    n_step: 3
  td3:
    total_steps: 20000
  sac:  # a gradient step per env step (4 envs, 4 steps), as Stable-Baselines3's SAC
    total_steps: 20000
    gradient_steps: 4
    learning_starts: 1000
  ppo:
    total_steps: 200000
    num_envs: 16
    rollout_len: 256
    num_epochs: 10
    num_minibatches: 32
    gamma: 0.95
    lr: 0.001
MountainCarContinuous-v0:
  ddpg:
    total_steps: 40000
    noise: ou
    exploration_noise: 0.8
    actor_lr: 0.0003
