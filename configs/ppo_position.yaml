# PPO on PiezoLegsPosition-v0 (`make reproduce-closedloop` trains 3 seeds): move the rod by
# a drawn target (1-200 um, log-uniform, both signs) under a drawn weight (0-6 N, observed)
# and hold it within +/- 10 nm; one microstep-rate action every 100 us, 800 steps per
# episode. The reward is the task's default (log10 error + in-band bonus, docs/tasks.md).
# About 2.5 M steps: ~7 min per seed on 2 cores (~6-7 k steps/s).
# What the short trials showed (1 M steps each, seed 0, eval mean reward of 8 episodes):
# * n_epochs 5, batch 4096, gamma 0.995 (the first guess): flat, -2960 -> -3200 at 0.5 M;
#   the policy learned one constant upward rate (the average hold bias under load) and
#   ignored the sign of the error.
# * the same with gae_lambda 0.99 and gSDE (sde_sample_freq 16, log_std_init -2.5): flat
#   (-2840 -> -2980 at 0.33 M).
# * this config (8x more gradient steps per rollout: n_epochs 10, batch 1024; gamma 0.99,
#   a 10 ms horizon): -2850 -> -1990 at 1 M (every held-out move ends within 0.6-3.3 um,
#   none inside 10 nm), -1180 at 2.3 M (resumed to 2.5 M): 5 of the 32 held-out moves
#   settle within 10 nm, median final error 169 nm, worst 2.4 um, worst overshoot 1.0 um
#   (tuned PMD on the same physics: 24 of 32, 40 nm, 6.0 um); still improving at 2.5 M.
# One action's effect on the error is tiny (<= 0.9 um per 100 us against moves of up to
# 200 um), so the critic has to resolve small differences: more optimisation per sample
# helped where longer horizons and correlated exploration did not.
env_id: PiezoLegsPosition-v0
env:
  load_range: [0.0, 6.0]
  observe_load: true
n_envs: 64
total_timesteps: 2500000
seed: 0
torch_threads: 1
checkpoint_freq: 1000000
progress_bar: false
ppo:
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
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
