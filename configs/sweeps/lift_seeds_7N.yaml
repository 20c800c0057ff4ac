# The shipped lifting settings (configs/ppo_lift.yaml: gamma 0.99, loads 0-7 N drawn as
# 7 N x Beta(1/4, 1/2), 24 M steps at 12.5 us) over three training seeds: do they hold
# beyond seed 0? 3 trials, two at a time on 2 cores (about 17 min each). The load draw was
# chosen in lift_load_beta.yaml; the earlier load_skew 3 settings' seeds are in
# lift_seeds_skew3.yaml.
#
# Result (results/sweeps/lift_seeds/, the three trials are the runs behind results/):
# every seed at 0.998 or above at every load; stall loads 15.05-15.11 N (tuned 15.15 N;
# load_skew 3: 14.40-14.98 N). The trials were trained with piezo-train on the same
# config; the sweep took them as already trained (as --resume does) and evaluated them.
#
#   piezo-sweep configs/sweeps/lift_seeds.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_seeds
grid:
  seed: [0, 1, 2]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true}
