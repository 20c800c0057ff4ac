# The lifting load draw: Beta-shaped draws over 0-7 N (load_beta [a, b]: L0 = 7 N x X,
# X ~ Beta(a, b)), which gather at both ends of the range, against the power law of
# load_skew 3 (Beta(1/3, 1), configs/sweeps/lift_seeds_skew3.yaml). Seed 0, the shipped
# lifting settings otherwise (gamma 0.99, 24 M steps at 12.5 us); 3 trials, two at a time
# on 2 cores (about 17 min each).
#
#   [a, b]        share below 0.1 N / in 6-7 N    (load_skew 3: 24 % / 5 %)
#   [0.25, 0.5]   26 % / 15 %
#   [0.25, 0.3]   21 % / 28 %
#   [0.2, 0.35]   30 % / 21 %
#
# Result (results/sweeps/lift_load_beta/, ratio to the best engineered drive, stall load
# extrapolated from 6-7 N; tuned trapezoid 15.15 N): [0.25, 0.5] 0.998-1.016 over 0-7 N,
# 15.09 N; [0.25, 0.3] 0.989 at 0 N, 15.63 N; [0.2, 0.35] 0.993 at 7 N, 14.64 N. Measured
# at the stall (tuned 11.57 N): 11.72 / 11.99 / 11.57 N. The first shape is shipped
# (configs/ppo_lift.yaml, now over 0-12 N: lift_load_range.yaml), its three seeds over
# 0-7 N in lift_seeds_7N.yaml. The trials are the piezo-train runs of these settings (the
# sweep took them as already trained, as --resume does).
#
#   piezo-sweep configs/sweeps/lift_load_beta.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_load_beta
set: {env.load_range: [0.0, 7.0], env.load_tail: null,  # (the config of the time)
      total_timesteps: 24000000}
grid:
  env.load_beta: [[0.25, 0.5], [0.25, 0.3], [0.2, 0.35]]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true}
