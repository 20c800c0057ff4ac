# The earlier lifting settings (configs/ppo_lift.yaml with loads 0-7 N and 24 M steps:
# gamma 0.99, loads drawn as 7 N x Beta(1/4, 1/2) at 12.5 us) over three training seeds.
# 3 trials, two at a time on 2 cores (about 17 min each). The load draw was chosen in
# lift_load_beta.yaml; the earlier load_skew 3 settings' seeds are in
# lift_seeds_skew3.yaml; the 0-12 N settings (32 M steps) in
# lift_load_range.yaml, the shipped ones in lift_load_tail.yaml.
#
# Result (results/sweeps/lift_seeds_7N/; the three trials were the runs behind results/
# until the load range grew to 12 N): every seed at 0.998 or above at every load;
# extrapolated stall loads 15.05-15.11 N (tuned 15.15 N), measured at the stall 11.72 /
# 11.67 / 11.11 N (tuned 11.57 N). The trials were trained with piezo-train on the same
# config; the sweep took them as already trained (as --resume does) and evaluated them.
#
#   piezo-sweep configs/sweeps/lift_seeds_7N.yaml
base: ../ppo_lift.yaml
out: runs/sweeps/lift_seeds_7N
set: {env.load_range: [0.0, 7.0], env.load_tail: null,  # (the config of the time)
      total_timesteps: 24000000}
grid:
  seed: [0, 1, 2]
resources: {cpus: 1, gpus: 0}
max_concurrent: 2
evaluate: {loads: [0, 1, 2, 3, 4, 5, 6, 7], seeds: 2, model: best, baselines: true}
