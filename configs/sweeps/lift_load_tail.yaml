# The shipped lifting settings (configs/ppo_lift.yaml: gamma 0.99, 12.5 us, 32 M steps,
# loads of 0-12 N drawn as 80 % 7 N x Beta(1/4, 1/2) and a 20 % uniform tail on 7-12 N)
# over three training seeds. 3 trials, two at a time on 2 cores (about 25 min each);
# evaluated at 0-7 N with the stall measured at the stall.
#
# How it came up: the Beta over all of 0-12 N (lift_load_range.yaml) trains every seed to
# a stall load 9-11 % above the tuned trapezoid's, but it thins the middle loads (31 % of
# the draws in 1-7 N against 52 % over 0-7 N) and piles its heavy draws near 12 N, where
# nothing lifts; one seed in three dipped below 0.99 x the best engineered drive at one
# load. The tail keeps the 0-7 N shape and reaches the stall with a flat share.
#
# Result (results/sweeps/lift_load_tail/; ratio to the best engineered drive at 0-7 N,
# stall load measured at the stall, tuned trapezoid 11.57 N):
#   seeds 0 / 1 / 2: lowest ratio 0.998 / 0.998 / 0.998 (at 0 N; 1.000-1.019 above),
#   stall 12.73 / 12.54 / 12.47 N
# Every seed at 0.99 x or above at every load and above the trapezoid's stall load (8-10 %):
# shipped, and the three trials are the runs behind results/. The trials were trained with
# piezo-train on the same settings; the sweep took them as already trained and evaluated
# them.
#
#   piezo-sweep configs/sweeps/lift_load_tail.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_load_tail
grid:
  seed: [0, 1, 2]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true,
           stall: true}
