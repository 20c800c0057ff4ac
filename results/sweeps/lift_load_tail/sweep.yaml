base: /work/main/configs/ppo_lift.yaml
out: runs/sweeps/lift_load_tail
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
  stall: true
set: {}
