# PPO on PiezoLegsSpeed-v0 (`make reproduce-closedloop` trains seed 0): follow a speed
# reference of 4 segments (steps and ramps, 0.05-10 mm/s either way) under a weight (0-6 N,
# observed) that steps once per episode; one microstep-rate action every 100 us, 1000 steps
# per episode. The reward is the task's default (log relative speed error, docs/tasks.md).
# About 1.5 M steps: ~5 min on 2 cores.
# What the short trial showed (0.5 M steps, seed 0): the eval mean reward rose steadily,
# -1560 -> -667; on the held-out profiles the RMS error after changes was 0.87 mm/s (the
# tuned PMD speed loop: 0.51) with less ripple (0.048 against 0.080 mm/s), the largest
# shortfall after the load step. Unlike the position task, an action shows in the speed
# estimate (and the reward) within the 1 ms estimate window, and gamma 0.99 (10 ms) with
# the default PPO optimisation learned from the start.
env_id: PiezoLegsSpeed-v0
env:
  load_range: [0.0, 6.0]
  observe_load: true
n_envs: 64
total_timesteps: 1500000
seed: 0
torch_threads: 1
checkpoint_freq: 1000000
progress_bar: false
ppo:
  n_steps: 256
  batch_size: 4096
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  lr_schedule: linear
  clip_range: 0.2
policy:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -1.0
normalize: {obs: true, reward: true}
eval: {freq: 250000, n_episodes: 8}
