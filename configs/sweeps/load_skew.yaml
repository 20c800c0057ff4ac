# Light loads drawn more often: the learned drive at 12.5 us over 0-7 N, lifting and
# lowering, with the load drawn as L0 = 7 N x u**load_skew (u uniform; 1: uniform).
# 4 trials of 12 M steps, two at a time on 2 cores.
#
# Before this sweep (same settings, seed 0, best model, ratio to the best engineered drive
# at 0..7 N; piezo-train runs outside the sweep):
#   uniform over 0-6 N (last session): lift 0.924-0.928 at 0 N, 0.98-1.01 at 1-7 N
#   load_skew 2: lift  0.961 0.996 0.994 1.000 1.002 1.009 1.006 1.007
#                lower 0.977 1.015 1.016 1.009 1.006 1.009 1.009 1.001
#
# Result (results/sweeps/load_skew/, ratio to the best engineered drive at 0..7 N):
#   lift  load_skew 4: 0.989 0.997 1.004 1.005 1.000 1.001 0.996 0.993
#   lift  load_skew 8: 0.989 1.001 1.009 1.008 1.002 0.998 0.989 0.977
#   lower load_skew 4: 0.978 1.015 1.015 1.014 1.005 1.006 1.003 0.989
#   lower load_skew 8: 0.990 1.014 1.013 1.012 1.003 0.988 0.985 0.969
# So drawing light loads more often lifts 0 N from 0.92-0.96 to 0.98-0.99, but past
# load_skew 4 it costs the heavy end as much as it gains at 0 N. configs/ppo_lift.yaml and
# ppo_lower.yaml ship load_skew 4.
#
#   piezo-sweep configs/sweeps/load_skew.yaml
out: runs/sweeps/load_skew
set:  # (pinned to the configs of the time: gamma 0.98, power-law draws, 12 M steps)
  env.control_period: 1.25e-5
  env.load_range: [0.0, 7.0]
  env.load_beta: null
  env.load_tail: null
  ppo.gamma: 0.98
  total_timesteps: 12000000
grid:
  config: [../ppo_lift.yaml, ../ppo_lower.yaml]
  env.load_skew: [4.0, 8.0]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true}
