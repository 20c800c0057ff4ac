out: runs/sweeps/load_skew
set:
  env.control_period: 1.25e-05
  env.load_range:
  - 0.0
  - 7.0
  total_timesteps: 12000000
grid:
  config:
  - /work/main/configs/ppo_lift.yaml
  - /work/main/configs/ppo_lower.yaml
  env.load_skew:
  - 4.0
  - 8.0
resources:
  cpus: 1
  gpus: 0
max_concurrent: 2
evaluate:
  loads:
  - 0
  - 1
  - 2
  - 3
  - 4
  - 5
  - 6
  - 7
  seeds: 2
  model: best
  baselines: true
