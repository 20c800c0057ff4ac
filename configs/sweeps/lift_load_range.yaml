# The lifting load range up to the stall, and the training length it needs: the shipped
# lifting config (gamma 0.99, loads drawn as L_max x Beta(1/4, 1/2) at 12.5 us) with
# loads of 0-12 N, where every drive stalls (the tuned trapezoid at about 11.6 N), for 24 M
# and 32 M steps, over three seeds. 6 trials, two at a time on 2 cores (about 17 / 22 min
# each); evaluated at 0-7 N with the stall measured at the stall.
#
# How it came up: measured at the stall, the policies trained on 0-7 N stall at 11.11-
# 11.72 N (tuned 11.57 N): at 8-12 N they act outside their training range, and one seed
# in three stops below the trapezoid (lift_seeds_7N.yaml).
#
# Result (results/sweeps/lift_load_range/; ratio to the best engineered drive at 0-7 N,
# stall load measured at the stall, tuned trapezoid 11.57 N):
#   24 M, seeds 0 / 1 / 2: lowest ratio 0.997 / 0.978 (3 N) / 0.995, stall 12.62 / 12.84 /
#   12.66 N
#   32 M, seeds 0 / 1 / 2: lowest ratio 0.998 / 0.998 / 0.988 (0 N), stall 12.78 / 12.87 /
#   12.70 N
# Every stall load is 9-11 % above the trapezoid's (0-7 N: two seeds of three above it, one
# 4 % below), but in each length one seed in three dips below 0.99 at one load. 32 M is
# shipped; its three trials are the runs behind results/. The trials were trained with
# piezo-train on the same settings; the sweep took them as already trained and evaluated
# them.
#
#   piezo-sweep configs/sweeps/lift_load_range.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_load_range
set: {env.load_range: [0.0, 12.0], env.load_tail: null}  # (the config of the time)
grid:
  total_timesteps: [24000000, 32000000]
  seed: [0, 1, 2]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true,
           stall: true}
