# The earlier lifting settings (configs/ppo_lift.yaml with load_skew 3 instead of its
# load_beta: gamma 0.99, 24 M steps at 12.5 us over 0-7 N) over three training seeds: do
# they hold beyond seed 0? 3 trials, two at a time on 2 cores (about 16 min each). The
# later 0-7 N settings' seeds are in lift_seeds_7N.yaml.
#
# How the settings were found (piezo-train runs with --set on the earlier gamma 0.98,
# load_skew 4, 12 M-step config, seed 0, best model, ratio to the best engineered drive;
# every run is in docs/sweeps.md, "After the sweeps"):
#   gamma 0.99, s = 4, 12 M: 1.000 at 0 N, 0.959 / 0.925 at 6 / 7 N
#   gamma 0.99, s = 4, 24 M: 1.000 at 0 N, 0.995 / 0.980 at 6 / 7 N
#   gamma 0.99, s = 3, 24 M: 0.998-1.016 at every load (these settings)
#
# Result (results/sweeps/lift_seeds_skew3/; the three trials were the runs behind results/
# until load_beta replaced load_skew 3):
# every seed at 0.996 or above at every load; stall loads 14.4-15.0 N (tuned 15.15 N).
#
#   piezo-sweep configs/sweeps/lift_seeds_skew3.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_seeds_skew3
set: {env.load_skew: 3.0, env.load_beta: null, env.load_tail: null, env.load_range: [0.0, 7.0],
      total_timesteps: 24000000}
grid:
  seed: [0, 1, 2]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true}
