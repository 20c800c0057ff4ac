# Why the learned lifting drive falls short at low load (0.94-0.95 x the tuned trapezoid at
# 0 N with configs/ppo_lift.yaml, against >= 1.00 x at 4-7 N): policies trained at 0 N
# only (load_range [0, 0]), so that the load range's weighting is out of the question,
# at the 25 us and the 12.5 us control period and two initial exploration noises.
# 4 trials of 8 M steps, two at a time on 2 cores (~15 min). Before this sweep, at 0 N
# only and 25 us: log_std_init -1.0 reached 12.27 mm/s (0.968 x tuned, 12.67),
# -2.0 only 10.94 (0.863 x).
#
# Result (results/sweeps/lift_low_load/, speed at 0 N / tuned trapezoid, best model):
#   25 us:   log_std_init -1.0: 0.968, -0.5: 0.979
#   12.5 us: log_std_init -1.0: 0.998, -0.5: 0.998
# So at 0 N the 25 us control period, not the load range's weighting, holds the learned
# drive back: its switching instants fall on a 25 us grid (1/16 of the 2500 Hz cycle),
# where the tuned trapezoid's edges fall anywhere. (Trained at 0 N only, the policies are
# slower than the tuned trapezoid at 2 N: 0.90-0.97, as expected.)
#
#   piezo-sweep configs/sweeps/lift_low_load.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_low_load
set:  # (pinned to the lifting config of the time: gamma 0.98, 8 M steps; its 25 us period
      # is in the grid)
  env.load_range: [0.0, 0.0]
  env.load_beta: null
  env.load_tail: null
  ppo.gamma: 0.98
  total_timesteps: 8000000
grid:
  env.control_period: [2.5e-5, 1.25e-5]
  policy.log_std_init: [-1.0, -0.5]
resources: {cpus: 1, gpus: 0}
evaluate: {loads: [0, 2], seeds: 2, model: best, baselines: true}
