# Full lowering run (`make reproduce` trains 3 seeds): PiezoLegs-v0 (channels), L0 drawn
# in 0-7 N as 7 N x u**4 (load_skew 4: half the draws below 0.44 N) and observed, a
# 12.5 us control period, a discount per load (gamma_by_load: 0.99 at 0 N, linear down to
# 0.98 at 1 N and above), 12 M steps (~8 min on one core at ~26 k steps/s), then a second
# policy for the loads below 0.125 N (low_load, at the end of this file; 6 M steps).
# The drive clock runs at 2500 Hz (32 control steps per cycle at the driver's cycle-frequency
# cap, where the tuned trapezoid sits) and the observation is 'full' (leg tips and contact
# forces). The policy's exported cycles replay open loop (results/), so the learned drive
# needs no tip sensing once extracted.
# How these settings were found (ratio to the best engineered drive, seed 0, best model):
# * 25 us control period, L0 uniform in 0-6 N, 8 M steps (the earlier config): 0.94-0.95 at
#   0 N, >= 1.00 at 4-7 N. Trained at 0 N only, 25 us reached 0.968-0.979 at 0 N and
#   12.5 us 0.998 (configs/sweeps/lift_low_load.yaml): the 25 us grid of switching
#   instants, not the load weighting, held the low end back.
# * 12.5 us, uniform 0-6 N, 12 M steps: 0.92-0.93 at 0 N, 0.98-1.01 at 1-7 N; 0-2 N only:
#   0.98 at 0 N. A [256, 256] net: 0.945 at 0 N, 0.968 at 7 N, half the training speed.
# * 12.5 us, 0-7 N, load_skew 2 / 4 / 8 (configs/sweeps/load_skew.yaml; 2 outside it):
#   lifting at 0 N 0.961 / 0.989 / 0.989, lowest of 1-7 N 0.994 / 0.993 / 0.977;
#   lowering at 0 N 0.977 / 0.978 / 0.990, lowest of 1-7 N 1.001 / 0.989 / 0.969. 4 is
#   kept: more light loads buy the last percent at 0 N only by losing it at 5-7 N.
# * Observing sqrt(L0) instead of L0 (load_feature: sqrt), seed 0: lowering 0.977 at 0 N
#   and 0.972 at 7 N (gamma 0.98: 0.978 / 0.989): not kept.
# * gamma 0.98 alone (the earlier config), seeds 0 / 1 / 2: 0.978 at 0 N for each, 0.989 /
#   0.977 / 0.993 at 7 N; gamma 0.99 alone: 0.996 at 0 N, 0.94-0.98 at 7 N. gamma_by_load
#   gives each load its discount: seeds 0 / 1 / 2 at 0.988 / 0.990 / 0.989 at 0 N, 1.00 or
#   above at 1-7 N (docs/sweeps.md, "After the sweeps"). ppo.gamma stays 0.98: it sets
#   VecNormalize's return scale (0.99 there, seed 0: 0.980 at 0 N).
# * Other tables (docs/sweeps.md, "Lowering: where the discount changes"): 0.99 up to 2-3 N
#   gives 0.996-0.998 at 0 N but loses 4-7 % at 6-7 N; 0.99 up to 1 N, 0.98 from 2 N, 24 M
#   steps holds 0.996 or above at 1-7 N for every seed, but every seed ends at 0.9897 at
#   0 N. At 0 N the policies play one of two cycles, 0.9897 x or 0.9965-0.998 x the tuned
#   trapezoid, one slew step apart on the lower stacks' channels.
env_id: PiezoLegs-v0
# friction: slip, the paper's slip-velocity law, under which results/ were produced (the
# default law is now 'stiction', which also holds the load at rest).
env:
  friction: slip
  direction: lower
  load_range: [0.0, 7.0]
  load_skew: 4.0
  control_period: 1.25e-5
  observe_load: true
  observe: full
  clock_frequency: 2500.0
n_envs: 128
total_timesteps: 12000000
seed: 0
torch_threads: 1
checkpoint_freq: 2000000
ppo:
  n_steps: 256
  batch_size: 8192
  n_epochs: 5
  gamma: 0.98
  gamma_by_load: [[0.0, 0.99], [1.0, 0.98]]
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  lr_schedule: linear
  clip_range: 0.2
policy:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -1.0
normalize: {obs: true, reward: true}
eval: {freq: 1000000, n_episodes: 8}
# A second policy drives the loads below 0.125 N (agents/rl/low_load.py), trained after the
# run's own in its low_load/ directory: 6 M steps of 0-1 N alone, gamma 0.99 throughout, a
# constant 1.5e-4 (~4 min). There it finds the faster of the two 0 N cycles, 0.996-0.998 x
# the best engineered drive against 0.989-0.990 for the 0-7 N policy; the two cross between
# 0.10 and 0.15 N (docs/sweeps.md, "Lowering: a policy for the lowest loads").
low_load:
  below: 0.125
  timesteps: 6000000
  set: {env.load_range: [0.0, 1.0], ppo.gamma_by_load: [[0.0, 0.99]],
        ppo.lr_schedule: constant, ppo.learning_rate: 1.5e-4}
