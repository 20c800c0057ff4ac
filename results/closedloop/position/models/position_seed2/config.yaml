env_id: PiezoLegsPosition-v0
env:
  load_range:
  - 0.0
  - 6.0
  observe_load: true
  task_options:
    observe_log_error: true
    observe_log_velocity: true
n_envs: 64
total_timesteps: 3000000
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
  gamma: 0.99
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
  policy_warmup: 300000
policy:
  net_arch:
  - 128
  - 128
  vf_arch: null
  activation_fn: tanh
  log_std_init: -2.5
  ortho_init: true
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
  clip_reward: 10.0
eval:
  freq: 250000
  n_episodes: 8
  deterministic: true
  repeat_episodes: false
  model: best
residual:
  baseline: above
  scale: 0.5
  limit: 0.98
  gate: true
  gains:
    step_length: 3.018e-06
    pair_compliance: 6.146e-07
    heavy_load: 2.455
    stall_rate_slope: 1705000.0
    stall_rate_load: 1.747
    margin: 2.5e-07
    rate_gain: 3.0e-10
    tau_hover: 0.001
    hover_damping: 0.0005
    hover_floor: 0.5
    hover_band: 1.5e-07
    hover_speed: 0.0005
    stop_phase: 0.9
    wait: 0.002
    climb_microstep: 5.8e-10
    climb_rate: 409600.0
    lock_window: 1.0e-06
    drop: 2.0e-07
    tau: 0.001
    tau_up: 0.0015
    min_rate: 10000.0
    stop: 6.0e-09
    tolerance: 1.0e-08
    jog_rate: 19270000.0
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
