# PPO on PiezoLegsSpeed-v0 (`make reproduce-closedloop` trains seeds 0, 1 and 2): follow a
# speed reference of 4 segments (steps and ramps, 0.05-10 mm/s either way) under a weight
# (0-6 N, Beta(1/2, 1/2) draws, observed) that steps once per episode; one microstep-rate
# action every 100 us, 1000 steps per episode. 12 M steps: ~20 min per seed on one core.
# The trials below were run before the driver's outputs were followed on a grid finer than
# the physics step (docs/drive_modes.md, "Near the cap"); their numbers are from that
# model, and the shipped runs were retrained on the current one.
# How these settings were found (held-out RMS error after changes; tuned PMD loop 0.645
# mm/s):
# * The task's defaults, 1.5 M steps (the earlier config): 0.627 mm/s (0.97 x). The eval
#   reward had levelled off by 1.25 M steps.
# * The estimate the metric uses lags the rod by its 1 ms window: a rod that follows the
#   reference exactly scores 0.46 x (agents/studies/tracking_floor.py). Observing the
#   window's per-period speeds (task option observe_window) lets the policy compensate
#   it. 4 M steps: 0.559 mm/s (0.87 x), with the eval reward 2.3 x better than before.
# * The default reward takes the error relative to |r| + 0.05 mm/s, so it weighs the slow
#   references most, where the metric counts absolute errors. error_floor 0.01 m/s makes
#   the reward close to the absolute error. 4 M steps: 0.480 (0.74 x); 12 M steps: the
#   final model 0.348 (0.54 x), while the best of 8-episode evaluations scored 0.422
#   (0.65 x). Those evaluations were too noisy to pick the model, so this config uses 32.
# * 10 epochs of 1024-sample minibatches (8 x the gradient steps per rollout, as in the
#   position config) and evaluations that replay the same 32 episodes each time
#   (eval.repeat_episodes), 3 seeds: best models 0.397 / 0.317 / 0.350 (0.355 pooled,
#   0.55 x), final models 0.338 / 0.352 / 0.327
#   (5 epochs of 4096: best 0.393 / 0.415 / 0.412, final 0.348 / 0.400 / 0.408).
# * A shorter discount, seed 0, piezo-eval's means over 8 dithered replicas per case
#   (x the tuned PMD loop's 0.657 mm/s): gamma 0.99 best 0.569, final 0.550; 0.98 best 0.548,
#   final 0.510; 0.97 best 0.517, final 0.509; 0.98 with window_weight 3 best 0.518,
#   final 0.552; a [256, 256] net at 0.99 was behind in its evaluations at 6 M steps and
#   was stopped. The metric's window is 5 ms (50 periods); gamma 0.97 (a 33-period
#   horizon) was kept.
# * The model that stands for the run (eval.model: final): the late periodic evaluations
#   are flat within their noise, so their best picks noise (for gamma 0.96 it came at
#   3.5 M steps). On the PMD tuning profiles (piezo-eval --cases tuning, a validation set
#   apart from the held-out one) the final model is better in 4 of 5 runs and within
#   0.001 mm/s in the fifth; on the held-out set in 6 of 8.
# * gamma 0.96 against 0.97, final models, 3 seeds each, chosen on the validation set by a
#   rule fixed beforehand: 0.303 against 0.318 mm/s, so 0.96. The held-out set ranks them
#   the other way (0.351 = 0.534 x the loop, against 0.331 = 0.504 x); a few volatile
#   cases decide both sets (docs/closedloop.md, "Gamma 0.96, chosen on the validation set").
# * Loads drawn U-shaped (load_beta [0.5, 0.5]: the start and the stepped-to weight each
#   Beta(1/2, 1/2) over 0-6 N, so 11 % of the load steps exceed 5 N against 3 % uniform; the
#   evaluation sets step from L to 6 N - L), 3 seeds, final models, on the validation set
#   (piezo-eval --cases validation, 56 drawn cases, 8 replicas), rule fixed beforehand
#   (the lower pooled mean is shipped): 0.199 / 0.204 / 0.204 mm/s, 0.202 pooled, against
#   0.206 / 0.207 / 0.210, 0.207 uniform (gamma 0.97: 0.208); kept.
env_id: PiezoLegsSpeed-v0
env:
  load_range: [0.0, 6.0]
  load_beta: [0.5, 0.5]
  observe_load: true
  task_options: {observe_window: true, error_floor: 0.01}
n_envs: 64
total_timesteps: 12000000
seed: 0
torch_threads: 1
checkpoint_freq: 1000000
progress_bar: false
ppo:
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.96
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  lr_schedule: linear
  clip_range: 0.2
policy:
  net_arch: [128, 128]
  activation_fn: tanh
  log_std_init: -1.0
normalize: {obs: true, reward: true}
eval: {freq: 500000, n_episodes: 32, repeat_episodes: true, model: final}
