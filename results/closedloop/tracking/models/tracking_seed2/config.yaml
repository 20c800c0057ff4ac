env_id: PiezoLegsSpeed-v0
env:
  load_range:
  - 0.0
  - 6.0
  load_beta:
  - 0.5
  - 0.5
  observe_load: true
  task_options:
    observe_window: true
    error_floor: 0.01
n_envs: 64
total_timesteps: 12000000
seed: 2
device: cpu
torch_threads: 1
checkpoint_freq: 1000000
progress_bar: false
ppo:
  learning_rate: 0.0003
  lr_schedule: linear
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.96
  gae_lambda: 0.95
  clip_range: 0.2
  clip_schedule: constant
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  use_sde: false
  sde_sample_freq: -1
  normalize_advantage: true
  gamma_by_load: null
  gamma_reward_scale: false
  policy_warmup: 0
policy:
  net_arch:
  - 128
  - 128
  vf_arch: null
  activation_fn: tanh
  log_std_init: -1.0
  ortho_init: true
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
  clip_reward: 10.0
eval:
  freq: 500000
  n_episodes: 32
  deterministic: true
  repeat_episodes: true
  model: final
residual:
  baseline: none
  scale: 0.5
  limit: 1.0
  gate: false
  gains: {}
imitate:
  baseline: none
  gains: {}
  timesteps: 1000000
  epochs: 40
  batch_size: 4096
  learning_rate: 0.001
  keep_batches: 0
  keep_learning_rate: 0.0003
start:
  timesteps: 0
  set: {}
low_load:
  below: 0.0
  timesteps: 0
  set: {}
