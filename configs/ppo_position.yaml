# PPO on PiezoLegsPosition-v0 (`make reproduce-closedloop` trains 3 seeds): move the rod by
# a drawn target (1-200 um, log-uniform, both signs) under a drawn weight (0-6 N, observed)
# and hold it within +/- 10 nm; one microstep-rate action every 100 us, 800 steps per
# episode. The reward is the task's default (log10 error + in-band bonus, docs/tasks.md).
# The policy is a gated residual: the env gets clip(above(obs) + 0.5 a, -0.98, 0.98),
# where `above` is agents.closedloop.FromAbove (under heavy loads: hover above the target
# near the stall rate, stop on table phase 0.9, climb back by microsteps; docs/closedloop.md)
# and a the policy's correction, zeroed where the loop takes none (residual.gate: while it
# lands its stop, holds, or hovers within 1 um of its hover height). 3 M steps: ~5 min per
# seed on one core (~10 k steps/s with the numba backend).
# On the current model and loop (validation moves, piezo-eval --cases validation
# --replicas 2, final models; the rule fixed before: the higher pooled settled fraction
# ships, the median settle time breaks a tie):
# * ungated: 98 / 99 / 100 % settled, median settle 13.3 / 13.6 / 12.8 ms, worst final
#   error 2.1 um / 13 nm / 3.7 nm, worst overshoot 2.57 / 2.68 / 2.52 um (the PMD loop:
#   85 %, 13.2 ms, 2.61 um; FromAbove alone: 100 %, 15.8 ms, 9.9 nm, 2.39 um);
# * gated also while it waits after the stop and climbs: 100 / 100 / 100 %, 16.5 / 15.8 /
#   15.4 ms (no faster than the loop alone);
# * gated as shipped: 100 / 100 / 100 %, 14.3 / 14.4 / 15.5 ms, worst final error 9.5 nm,
#   worst overshoot 2.39 um.
# Before the loop's hover-stop-climb version (it jogged past the slide-back and came down
# from above), the residual on it settled 98 / 98 / 100 % of the validation moves with
# limit 0.98 and 100 / 99 / 100 % with limit 1.0; on the held-out moves two of the three
# limit-1.0 seeds pushed the 200 um lifts under load into the collapsed gait above 0.98
# and stalled there, so limit 0.98 keeps the sum at or below the top speed's action.
# Earlier still, behaviour cloning of the PMD loop (the cloning loss kept), seed 0: 83 %;
# cloning the loop's first version then PPO: 84 / 50 / 83 % (a memoryless policy cannot
# hold the loop's phases).
# The trials below were run before the driver's outputs were followed on a grid finer than
# the physics step (docs/drive_modes.md, "Near the cap"); their numbers are from that
# model, and the shipped runs were retrained on the current one.
# What the short trials showed (1 M steps each, seed 0, eval mean reward of 8 episodes):
# * n_epochs 5, batch 4096, gamma 0.995 (the first guess): flat, -2960 -> -3200 at 0.5 M;
#   the policy learned one constant upward rate (the average hold bias under load) and
#   ignored the sign of the error.
# * the same with gae_lambda 0.99 and gSDE (sde_sample_freq 16, log_std_init -2.5): flat
#   (-2840 -> -2980 at 0.33 M).
# * this config (8x more gradient steps per rollout: n_epochs 10, batch 1024; gamma 0.99,
#   a 10 ms horizon): -2850 -> -1990 at 1 M (every held-out move ends within 0.6-3.3 um,
#   none inside 10 nm), -1180 at 2.3 M (resumed to 2.5 M): 5 of the 32 held-out moves
#   settle within 10 nm, median final error 169 nm, worst 2.4 um, worst overshoot 1.0 um
#   (tuned PMD on the same physics: 24 of 32, 40 nm, 6.0 um); still improving at 2.5 M.
# One action's effect on the error is tiny (<= 0.9 um per 100 us against moves of up to
# 200 um), so the critic has to resolve small differences: more optimisation per sample
# helped where longer horizons and correlated exploration did not.
# * adding the log-scaled error to the observation (task_options observe_log_error; the
#   linear error, normalised over 200 um moves, cannot resolve 10 nm), 2.5 M steps:
#   15 of 32 held-out moves settle (median settle 11.8 ms of those), against 3 of 32
#   before; at 0-2 N nearly every move settles, faster than the tuned PMD loop and with a
#   fifth of its overshoot; at 4-6 N the policy holds at 10-150 nm instead of 10 nm,
#   and a few 200 um moves stall. 6 M steps: 18 of 32 (median 16.3 ms).
# * with the progress term (progress_weight 1e5 / 1e6 per m, 3 M steps): 12 / 17 of 32,
#   no better within one seed's spread; not kept.
# * error_clip 20 um (the observed linear error saturated, task_options error_clip), 3 seeds,
#   3 M steps, on the validation set (piezo-eval --cases validation, 2 replicas): settled
#   0.463 pooled against 0.482 for this config; the largest moves now start (133 um: 0.44
#   settled against 0.26), but it holds even less at 3-6 N; not kept (docs/closedloop.md).
# * observe_log_velocity (the velocity estimate on a log scale), 3 seeds, 3 M steps,
#   validation set, 2 replicas: settled 0.481 pooled against 0.482; no change alone.
# * behaviour cloning of the tuned PMD loop first (imitate: 1 M steps of the loop, the
#   mean action fitted over 40 epochs), then PPO from the clone with the critic fitted
#   alone for the first 0.3 M steps (ppo.policy_warmup) and a narrow exploration
#   (log_std_init -2.5); with observe_log_velocity, which the clone needs (its mean squared
#   error near the target falls 4 x). 3 seeds, validation set, 2 replicas, best models:
#   settled 0.629 / 0.647 / 0.728, 0.668 pooled, against 0.482 for the config before
#   (the rule, fixed before: the higher pooled settled fraction ships). PPO trades away
#   the clone's hold from above on the lifts under load.
# * the config before this one: the same, with the cloning loss kept during PPO
#   (imitate: {baseline: pmd, timesteps: 1024000, epochs: 40, keep_batches: 40,
#   keep_learning_rate: 3.0e-4}): validation 0.969 / 0.978 / 0.902, 0.949 pooled (the
#   tuned loop 0.929), median settle 14.5 ms (the loop 14.6 ms).
env_id: PiezoLegsPosition-v0
env:
  load_range: [0.0, 6.0]
  observe_load: true
  task_options: {observe_log_error: true, observe_log_velocity: true}
n_envs: 64
total_timesteps: 3000000
seed: 0
torch_threads: 1
checkpoint_freq: 1000000
progress_bar: false
ppo:
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  lr_schedule: linear
  clip_range: 0.2
  policy_warmup: 300000
policy:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -2.5
residual: {baseline: above, scale: 0.5, limit: 0.98, gate: true}
normalize: {obs: true, reward: true}
eval: {freq: 250000, n_episodes: 8}
