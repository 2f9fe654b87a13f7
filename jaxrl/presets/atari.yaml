# Tuned settings for Atari (every ALE/ game; an exact id overrides the ALE/* pattern).
# Per env id and algorithm: env steps per seed (total_steps), hyper-parameters, env_params.
# Flags and --config override them; `python -m jaxrl.train --algo A --env E --help` shows
# the values a run will use. What each reached, with its command: docs/results.md.
"ALE/*":
  dqn:
    total_steps: 10000000
    num_envs: 64
    buffer_size: 100000
    batch_size: 128
    learning_starts: 20000
    gradient_steps: 4
    target_update_period: 150
    lr: 0.0001
    loss: huber
    double: true
    eps_end: 0.01
    exploration_steps: 1000000
    max_grad_norm: 10.0
  a2c:
    total_steps: 10000000
    num_envs: 16
    rollout_len: 5
    optimizer: rmsprop
    lr: 0.0007
    ent_coef: 0.01
    vf_coef: 0.5
    max_grad_norm: 0.5
  reinforce:
    total_steps: 10000000
    num_envs: 16
    rollout_len: 128
    lr: 0.0001
    ent_coef: 0.01
    max_grad_norm: 0.5
