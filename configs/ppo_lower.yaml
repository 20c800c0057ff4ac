# Full lowering run (`make reproduce` trains it): PiezoLegs-v0 (channels), L0 drawn
# in 0-6 N and observed, 6 M steps (~3 min on 2 cores at ~30 k steps/s).
# The drive clock runs at 2500 Hz (16 control steps per cycle: the driver's cycle-frequency
# cap, where the tuned trapezoid sits) and the observation is 'full' (leg tips and contact
# forces): each sped learning up in short trials (lifting at 4 N, against the tuned
# trapezoid's 8.58 mm/s: 7.54 with the 925 Hz clock and sensor observation after 8 M
# steps; after 4 M steps 7.69 with the 2500 Hz clock, 7.97 adding log_std_init -1.0
# (-1.5: 7.83), 8.46 adding 'full'). The policy's exported cycles replay open
# loop (results/), so the learned drive needs no tip sensing once extracted.
# Tried and not kept: control_period 12.5 us with gamma 0.99 and 12 M (lift) / 8 M (lower)
# steps, 3 lift seeds: better at 2-7 N (1.00-1.01 x tuned), worse and seed-dependent at
# 0 N (0.89-0.95 x) and one seed's stall load below the tuned trapezoid's; lowering
# 0.96-0.99 x tuned (this config: 0.96-0.99 x).
env_id: PiezoLegs-v0
# friction: slip, the paper's slip-velocity law, under which results/ were produced (the
# default law is now 'stiction', which also holds the load at rest).
env:
  friction: slip
  direction: lower
  load_range: [0.0, 6.0]
  observe_load: true
  observe: full
  clock_frequency: 2500.0
n_envs: 128
total_timesteps: 6000000
seed: 0
torch_threads: 1
checkpoint_freq: 2000000
ppo:
  n_steps: 256
  batch_size: 8192
  n_epochs: 5
  gamma: 0.98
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
