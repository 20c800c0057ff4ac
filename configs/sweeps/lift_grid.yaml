# Seeds x learning rates of the full lifting run (configs/ppo_lift.yaml, 12 M steps each):
# 3 seeds x 2 learning rates = 6 ordinary piezo-train runs under runs/sweeps/lift_grid/,
# one CPU each (the config trains with one torch thread on the batched env), each then
# evaluated at four loads against the open-loop baselines (piezo-eval's machinery).
#
#   piezo-sweep configs/sweeps/lift_grid.yaml                  # local Ray, every CPU
#   piezo-sweep configs/sweeps/lift_grid.yaml --address auto   # a running Ray cluster
#   piezo-sweep runs/sweeps/lift_grid --resume                 # after an interruption
base: ../ppo_lift.yaml
out: runs/sweeps/lift_grid
grid:
  seed: [0, 1, 2]
  ppo.learning_rate: [1.0e-4, 3.0e-4]
resources: {cpus: 1, gpus: 0}
evaluate: {loads: [0, 2, 4, 6], seeds: 2, model: best, baselines: true}
