# Optuna search (Ray Tune's OptunaSearch, TPE sampler) over PPO hyperparameters of the
# lifting run (configs/ppo_lift.yaml), each trial shortened to 4 M steps: 16 trials,
# maximising the best periodic evaluation speed (eval.freq 1 M: four reports per trial).
# Every finished trial is then evaluated at four loads against the open-loop baselines.
#
#   piezo-sweep configs/sweeps/lift_search.yaml [--address auto]
#   piezo-sweep runs/sweeps/lift_search --resume   # keeps the finished trials, tells them
#                                                  # to the sampler, draws the rest
base: ../ppo_lift.yaml
out: runs/sweeps/lift_search
set: {total_timesteps: 4000000}
search:
  space:
    ppo.learning_rate: {type: loguniform, low: 5.0e-5, high: 1.0e-3}
    ppo.gamma: {type: uniform, low: 0.95, high: 0.995}
    ppo.n_epochs: {type: randint, low: 3, high: 11}        # 3..10 (high excluded)
    policy.log_std_init: {type: uniform, low: -2.0, high: 0.0}
    policy.activation_fn: {type: choice, values: [tanh, relu]}
  num_samples: 16
  metric: best_eval_speed_mm_s
  mode: max
  seed: 0
resources: {cpus: 1, gpus: 0}
max_concurrent: null
evaluate: {loads: [0, 2, 4, 6], seeds: 2, model: best, baselines: true}
