# Full lifting run (`make reproduce` trains 3 seeds): PiezoLegs-v0 (channels), L0 drawn
# in 0-12 N and observed: 80 % of the draws as 7 N x Beta(1/4, 1/2) (load_beta: both ends
# of 0-7 N, 21 % below 0.1 N, 42 % in 1-7 N) and 20 % uniform in 7-12 N (load_tail: up to
# where every drive stalls), a 12.5 us control period, gamma 0.99, 32 M steps (~20 min on
# one core at ~26 k steps/s).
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
# * Observing sqrt(L0) instead of L0 (load_feature: sqrt), 3 lifting seeds: worst ratios
#   0.989 / 0.981 / 0.989 and stall loads 15.49 / 14.27 / 15.49 N (these settings: 0.989 /
#   0.993 / 0.989 and 14.95 / 15.06 / 14.21 N; tuned trapezoid 15.15 N). Better stall
#   loads for two seeds, a worse worst seed: not kept.
env_id: PiezoLegs-v0
# * gamma 0.98 (these settings otherwise, with load_skew 4 and 12 M steps: the earlier
#   shipped config), 3 seeds: 0.989 / 0.993 / 0.989 worst ratio, all at 0 N. The 0 N gap is
#   the discount's horizon: gamma 0.98 looks ~50 steps (0.6 ms, 1.5 drive cycles) ahead;
#   gamma 0.99 closes it (1.000 at 0 N) but learns the heavy loads more slowly (12 M:
#   0.925 at 7 N; 24 M: 0.980). load_skew 3 with 24 M steps restores 6-7 N: seeds 0 / 1 /
#   2 at 0.998-1.016 / 0.998-1.011 / 0.996-1.016 over 0-7 N; stall loads 14.98 / 14.44 /
#   14.40 N (tuned trapezoid 15.15 N; gamma 0.98: 14.95 / 15.06 / 14.21). docs/sweeps.md
#   has every run ("After the sweeps").
# * load_beta [0.25, 0.5] instead of load_skew 3 (configs/sweeps/lift_load_beta.yaml): as
#   many light draws, three times the heavy ones. Seeds 0 / 1 / 2 at 0.998 or above at
#   every load, stall loads 15.09 / 15.05 / 15.11 N (load_skew 3: 14.98 / 14.44 / 14.40).
#   [0.25, 0.3] (28 % of the draws above 6 N), seed 0: stall 15.63 N but 0.989 at 0 N.
# * Those stall loads were extrapolated from 6-7 N. Measured at the stall (piezo-eval's
#   stall search), the tuned trapezoid stalls at 11.57 N and the three seeds of 0-7 N at
#   11.72 / 11.67 / 11.11 N. Loads of 0-12 N (configs/sweeps/lift_load_range.yaml): every
#   seed stalls at 12.6-12.9 N, 9-11 % above the trapezoid; with 24 M steps seed 1 dips to
#   0.978 at 3 N, with 32 M seed 2 to 0.988 at 0 N (the others 0.998 or above at every
#   load).
# * The Beta over 0-12 N thins the middle (31 % of the draws in 1-7 N against 52 % over
#   0-7 N) and piles its heavy draws near 12 N, where nothing lifts (11 % in 11-12 N). The
#   0-7 N draw with a uniform 7-12 N tail of 20 % (load_tail [0.2, 7.0]; these settings,
#   configs/sweeps/lift_load_tail.yaml): seeds 0 / 1 / 2 at 0.998 or above at every load
#   (lowest 0.998, at 0 N, for each), stall loads 12.73 / 12.54 / 12.47 N (tuned trapezoid
#   11.57 N).
# friction: slip, the paper's slip-velocity law, under which results/ were produced (the
# default law is now 'stiction', which also holds the load at rest).
env:
  friction: slip
  direction: lift
  load_range: [0.0, 12.0]
  load_beta: [0.25, 0.5]
  load_tail: [0.2, 7.0]
  control_period: 1.25e-5
  observe_load: true
  observe: full
  clock_frequency: 2500.0
n_envs: 128
total_timesteps: 32000000
seed: 0
torch_threads: 1
checkpoint_freq: 2000000
ppo:
  n_steps: 256
  batch_size: 8192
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
eval: {freq: 1000000, n_episodes: 8}
