"""piezo-sweep: many piezo-train runs (a grid, or an Optuna search) on Ray Tune.

    piezo-sweep SWEEP.yaml [--out DIR] [--set key=value ...] [--address auto|ray://host:port]
                [--resume] [--dry-run] [--num-cpus N]
    piezo-sweep SWEEP_DIR --resume

A sweep file::

    base: ../ppo_lift.yaml            # training config (relative to this file, else cwd)
    out: runs/sweeps/lift_grid        # the sweep directory (--out overrides it)
    set: {total_timesteps: 4000000}   # fixed overrides of every trial (optional)
    grid:                             # every combination is one trial ...
      seed: [0, 1, 2]
      ppo.learning_rate: [1.0e-4, 3.0e-4]
      # config: [../ppo_lift.yaml, ../ppo_waveform.yaml]   # several base configs
    # search:                         # ... or an Optuna search (instead of grid)
    #   space:
    #     ppo.learning_rate: {type: loguniform, low: 1.0e-5, high: 1.0e-3}
    #     ppo.n_epochs: {type: randint, low: 3, high: 11}      # high excluded
    #     ppo.ent_coef: {type: uniform, low: 0.0, high: 0.01}
    #     policy.activation_fn: {type: choice, values: [tanh, relu]}
    #   num_samples: 16
    #   metric: best_eval_speed_mm_s
    #   mode: max
    #   seed: 0                       # sampler seed
    resources: {cpus: 1, gpus: 0}     # per trial
    max_concurrent: null              # trials at once (null: as many as fit)
    max_failures: 0                   # retries of a failed trial (it resumes its run)
    evaluate: {loads: [0, 2, 4, 6], seeds: 1, model: best, baselines: true, stall: false}

Each trial is an ordinary training run (:func:`agents.rl.train.train`) in its own run
directory ``<sweep dir>/<trial name>`` (config.yaml, checkpoints/, best/, eval/, logs/,
train_summary.json: ``piezo-eval`` and ``piezo-train --resume`` work on it), plus
``sweep_trial.json`` (its overrides), ``sweep_evals.csv`` (every periodic evaluation) and
``sweep_result.json`` (its row of the merged table). Every periodic evaluation is reported
to Tune: ``eval_speed_mm_s`` (mean rod speed along the task direction over the evaluation
episodes), ``eval_reward`` (mean evaluation episode reward), their best values so far
``best_eval_speed_mm_s`` / ``best_eval_reward``, ``timesteps`` and ``node_id``.

With ``evaluate``, each trial's model (``best`` by default) runs one deterministic episode
per load and seed at fixed loads (piezo-eval's rollout, domain randomisation off), and,
with ``baselines: true``, the sweep compares those speeds with the best engineered
open-loop drive at each load (:func:`agents.openloop.baselines.baseline_sweep`, cached);
with ``stall: true`` a lifting trial's table row also has its stall load and the tuned
trapezoid's, both measured at the stall (piezo-eval's stall search).

The finished sweep writes ``sweep.csv``, ``sweep.json`` (rows, column meanings, best
trial) and ``sweep.png`` (the metric per trial; evaluation speed against timesteps).

Ray runs locally by default (``ray.init`` with every CPU, nothing to start); ``--address
auto`` (or ``ray://host:port``) joins a running cluster, whose nodes then need the sweep
directory on a shared filesystem at the same path. ``--resume`` continues an interrupted
sweep: finished trials are not rerun, unfinished ones continue from their latest
checkpoint (``piezo-train --resume``), and a search draws only the remaining samples.
A bad sweep file fails with ``error: ...`` (exit status 2) before Ray starts.

The modules: :mod:`~agents.rl.sweep.spec` (the sweep file, its trials, file names),
:mod:`~agents.rl.sweep.space` (grid and search space), :mod:`~agents.rl.sweep.checks`
(shared checks, the trial's config), :mod:`~agents.rl.sweep.trials` (one trial in its run
directory, its evaluation reporter, planning a resume), :mod:`~agents.rl.sweep.tune`
(Ray and Tune), :mod:`~agents.rl.sweep.merge` (the merged table, the evaluation against
the baselines, the figure) and :mod:`~agents.rl.sweep.cli` (:func:`main`).
"""

from __future__ import annotations

from agents.rl.sweep.checks import SweepError, build_config
from agents.rl.sweep.cli import main
from agents.rl.sweep.merge import (
    COLUMNS,
    CSV_FIRST,
    EVAL_DIR,
    baseline_speeds,
    evaluate_run,
    format_table,
    merge,
    plot,
    write_csv,
)
from agents.rl.sweep.space import DISTRIBUTIONS, METRICS, SEARCH_KEYS, trial_name
from agents.rl.sweep.spec import (
    EVALS_FILE,
    EVALUATE_KEYS,
    RESOURCE_KEYS,
    RESULT_FILE,
    SWEEP_FILE,
    TOP_KEYS,
    TRIAL_FILE,
    Sweep,
    Trial,
    grid_trials,
    load_sweep,
    parse_sweep,
    resolved_sweep,
)
from agents.rl.sweep.trials import (
    SWEEP_FILES,
    existing_trials,
    plan,
    run_trial,
    trial_done,
    trial_trained,
)
from agents.rl.sweep.tune import init_ray, run_sweep

__all__ = [
    "COLUMNS", "CSV_FIRST", "DISTRIBUTIONS", "EVALS_FILE", "EVALUATE_KEYS", "EVAL_DIR",
    "METRICS", "RESOURCE_KEYS", "RESULT_FILE", "SEARCH_KEYS", "SWEEP_FILE", "SWEEP_FILES",
    "TOP_KEYS", "TRIAL_FILE", "Sweep", "SweepError", "Trial", "baseline_speeds",
    "build_config", "evaluate_run", "existing_trials", "format_table", "grid_trials",
    "init_ray", "load_sweep", "main", "merge", "parse_sweep", "plan", "plot",
    "resolved_sweep", "run_sweep", "run_trial", "trial_done", "trial_name",
    "trial_trained", "write_csv",
]
