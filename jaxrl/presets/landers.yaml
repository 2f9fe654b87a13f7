# Tuned settings for the landers (set for a GPU run of 5 minutes on LunarLander, 10 on Mars, 8 seeds).
# Per env id and algorithm: env steps per seed (total_steps), hyper-parameters, env_params.
# Flags and --config override them; `python -m jaxrl.train --algo A --env E --help` shows
# the values a run will use. What each reached, with its command: docs/results.md.
LunarLander-v3:
  dqn:
    total_steps: 300000
    num_envs: 16
    gradient_steps: 4
    batch_size: 256
    target_update_period: 16
    lr: 0.00063
    hidden: [256, 256]
    exploration_fraction: 0.12
    eps_end: 0.1
  # Measured on an H200 (8 seeds, 10.0M steps a seed in 274 s): greedy 150 [-131, 242]
  # (docs/results.md).
  a2c:
    total_steps: 6000000
    num_envs: 256
    rollout_len: 16
    num_minibatches: 4
    gamma: 0.999
    gae_lambda: 0.95
    normalize_advantages: true
    normalize_rewards: true
    lr: 0.0005
    anneal_lr: true
    ent_coef: 0.01
  # A starting point: a --sweep of lr 1e-3 and 3e-3 on a shared H200 stayed below 0 at 0.86M
  # steps a seed (docs/results.md).
  a3c:
    total_steps: 6000000
    num_actors: 16
    envs_per_actor: 16
    t_max: 16
    gamma: 0.999
    gae_lambda: 0.95
    normalize_rewards: true
    optimizer: adam
    lr: 0.001
    anneal_lr: true
  reinforce:
    total_steps: 12000000
    num_envs: 256
    rollout_len: 500
    lr: 0.01
    ent_coef: 0.0
LunarLanderContinuous-v3:
  ddpg:
    total_steps: 300000
    num_envs: 16
    gradient_steps: 8
    batch_size: 256
    buffer_size: 300000
    learning_starts: 10000
    hidden: [400, 300]
    exploration_noise: 0.1
  # rl-zoo's replay ratio (each transition drawn ~256 times) with a GPU's batch: 32 envs, a
  # minibatch of 1,024 and 8 gradient steps per update (rl-zoo's 16 steps of 256 per update of
  # 16 envs did not end within 350 s on an H200). Measured on an H100 (8 seeds, 286k steps a
  # seed in 264 s with compile, 21 ms an update): greedy 170.5 [74.6, 260.0], still rising
  # (docs/results.md).
  sac:
    total_steps: 600000
    num_envs: 32
    gradient_steps: 8
    batch_size: 1024
    buffer_size: 600000
    learning_starts: 10000
    hidden: [400, 300]
    actor_lr: 0.00073
    critic_lr: 0.00073
    alpha_lr: 0.00073
    tau: 0.01
MarsLander-v0:
  # Alone on an H200 under a 430-s limit (8 seeds, final policy): 36.5 of 50 landings [33, 40]
  # at 400k steps a seed in 404 s; 128 envs at the same replay ratio took 3M steps and landed
  # no more (34.5).
  dqn:
    total_steps: 1000000
    num_envs: 16
    gradient_steps: 4
    batch_size: 256
    target_update_period: 16
    lr: 0.00063
    hidden: [256, 256]
    exploration_fraction: 0.1
    eps_end: 0.02
    layer_norm: true
    env_params: {observe_rest: true}
  a2c:
    total_steps: 16000000
    num_envs: 256
    rollout_len: 8
    gae_lambda: 0.95
    normalize_advantages: true
    lr: 0.001
    anneal_lr: true
    ent_coef: 0.01
  # A starting point: a --sweep of lr 1e-3 and 3e-3 on a shared H200 reached 74 and -268 at 1.9M
  # steps a seed, no landing (docs/results.md).
  a3c:
    total_steps: 20000000
    num_actors: 16
    envs_per_actor: 16
    t_max: 16
    gamma: 0.99
    gae_lambda: 0.95
    normalize_obs: true
    normalize_rewards: true
    optimizer: adam
    lr: 0.001
    env_params: {observe_rest: true}
  reinforce:  # a starting point, not yet measured (docs/benchmarks.md has the command)
    total_steps: 30000000
    num_envs: 256
    rollout_len: 500
    normalize_obs: true
    lr: 0.01
    gamma: 0.99
    ent_coef: 0.0
    env_params: {observe_rest: true}
MarsLanderContinuous-v0:
  ddpg:
    total_steps: 1000000
    num_envs: 16
    gradient_steps: 8
    batch_size: 256
    buffer_size: 300000
    learning_starts: 10000
    hidden: [400, 300]
    exploration_noise: 0.1
