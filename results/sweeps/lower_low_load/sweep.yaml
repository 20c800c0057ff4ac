base: /work/main/configs/ppo_lower.yaml
out: runs/sweeps/lower_low_load
grid:
  seed:
  - 0
  - 1
  - 2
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
set: {}
