# The shipped lowering settings (configs/ppo_lower.yaml: 0-7 N drawn as 7 N x u^4, the
# discount per load, 12.5 us, 12 M steps, and a second policy for the loads below 0.125 N:
# 6 M steps on 0-1 N alone at gamma 0.99 and a constant 1.5e-4, `low_load`) over three
# training seeds. 3 trials, two at a time on 2 cores (about 12 min each).
#
# How it came up: every 0-7 N lowering policy settled on the slower of two 0 N cycles
# (0.989-0.990 x the best engineered drive), whatever the discount table; trained on 0-1 N
# alone, every seed finds the faster one (0.996-0.998), but continuing such a run over
# 0-7 N (a first stage, `start`) left one seed in three at 0.95-0.985 at 7 N. The two
# policies cross between 0.10 and 0.15 N for every seed (docs/sweeps.md, "Lowering: a
# policy for the lowest loads").
#
# Result (results/sweeps/lower_low_load/; ratio to the best engineered drive at 0-7 N):
#   seeds 0 / 1 / 2: lowest ratio 0.9979 / 0.9966 / 0.9979 (at 0 N, the low-load policy;
#   1.0008-1.0144 at 1-7 N)
# Every seed at 0.99 x or above at every load: shipped, and the three trials are the runs
# behind results/.
# The trials were trained with piezo-train on the same settings (the 0-7 N policies
# before the low-load section existed, the low-load policies added by --resume); the
# sweep took them as already trained and evaluated them.
#
#   piezo-sweep configs/sweeps/lower_low_load.yaml
base: ../ppo_lower.yaml
out: runs/sweeps/lower_low_load
grid:
  seed: [0, 1, 2]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true}
