"""piezo-train: PPO (stable-baselines3) on the batched PiezoLegs SB3 VecEnv.

    piezo-train --config configs/ppo_quick.yaml [--set key=value ...] [--out DIR]
    piezo-train --resume DIR [--set total_timesteps=N]

Run directory (``--out``, default ``runs/<config name>``)::

    config.yaml                  the resolved, validated config
    logs/progress.csv            SB3 logger (CSV; TensorBoard events too when tensorboard
                                 is installed); a resumed run logs to logs/resume-<k>/
    eval/evaluations.npz         EvalCallback results (per resumed segment: eval/resume-<k>/)
    checkpoints/model_<N>_steps.zip, model_vecnormalize_<N>_steps.pkl
    best/best_model.zip, best/vecnormalize.pkl     best periodic evaluation so far
    best/best.json               its mean reward and timesteps, and every earlier best
    final_model.zip, final_vecnormalize.pkl        at the end of training
    train_summary.json           timesteps, wall time, frames per second
    imitation.json               with ``imitate``: the behaviour cloning before PPO
    imitation_rollouts.npz       with ``imitate.keep_batches``: the rollouts it keeps using

Interrupts: Ctrl-C (SIGINT) and SIGTERM save a checkpoint and exit with status 130 and
143. A signal that arrives while a checkpoint or best model is being written is held until
the write is complete (a second Ctrl-C during the final save is ignored). ``--resume DIR``
loads the newest intact checkpoint of DIR with its VecNormalize statistics and continues
the timestep count and the learning-rate and clip schedules up to ``total_timesteps``;
``--set`` overrides of PPO hyperparameters (learning rate, n_epochs, clip range, ent_coef,
...) are applied to the loaded model, overrides that cannot be (the policy network,
use_sde, normalize.obs) are refused. Everything (the config, the checkpoint, the spaces of
the model and of the VecNormalize statistics against the env) is checked before anything
is written: a resume that fails leaves the run directory as it was.

Files are written atomically (a temporary name, fsync, rename): a checkpoint's VecNormalize
statistics first and its model zip last, so a checkpoint whose zip exists is complete;
resuming skips any checkpoint that is incomplete or does not load and falls back to the
newest intact one. The best model (best_model.zip with its vecnormalize.pkl) is replaced
only by an evaluation strictly better than the mean reward kept in best/best.json, also
across resumed segments. A fresh run refuses a directory that already holds run files
(config.yaml, models, logs, eval, checkpoints, train_summary.json): resume it or choose
another --out. Bad inputs (config keys and ranges, seeds outside 0..2**32-1, an --out that
is a file or read-only, ...) give an ``error:`` line and exit status 2 before any work.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.rl import resolve
from agents.rl.build import (
    build_model,
    env_kwargs_of,
    logger_formats,
    make_eval_env,
    make_vec_env,
    ppo_hyperparameters,
    wrap_normalize,
)
from agents.rl.callbacks import ProgressBar, make_callbacks
from agents.rl.checkpoints import (
    BEST_FILE,
    CKPT_RE,
    IMITATION_FILE,
    ROLLOUTS_FILE,
    RUN_ARTEFACTS,
    SUMMARY_FILE,
    TrainError,
    atomic_write,
    check_fresh_run_dir,
    checkpoints,
    latest_checkpoint,
    load_model,
    load_vecnormalize,
    read_best,
    read_run_config,
    read_summary,
    run_artefacts,
    save_best,
    save_checkpoint,
    save_pair,
    text_writer,
    update_summary,
)
from agents.rl.config import (
    CONFIG_FILE,
    FIXED_ON_RESUME,
    ConfigError,
    TrainConfig,
    config_text,
    describe,
    load_config,
)
from agents.rl.imitate import clone_term, imitate, load_rollouts, save_rollouts
from agents.rl.residual_env import with_baseline_gains
from agents.rl.signals import EXIT_STATUS, Interrupted, signals_held, stop_on_signals
from agents.rl.start_stage import train_staged

__all__ = [
    "FIXED_ON_RESUME",
    "check_resume_changes",
    "config_from_run",
    "main",
    "train",
    "train_staged",
    # defined in agents.rl.build, .checkpoints, .callbacks and .signals, importable from
    # here as before
    "build_model",
    "env_kwargs_of",
    "logger_formats",
    "make_eval_env",
    "make_vec_env",
    "ppo_hyperparameters",
    "wrap_normalize",
    "BEST_FILE",
    "CKPT_RE",
    "EXIT_STATUS",
    "RUN_ARTEFACTS",
    "SUMMARY_FILE",
    "Interrupted",
    "ProgressBar",
    "TrainError",
    "atomic_write",
    "check_fresh_run_dir",
    "checkpoints",
    "latest_checkpoint",
    "load_model",
    "load_vecnormalize",
    "read_best",
    "read_run_config",
    "read_summary",
    "run_artefacts",
    "save_best",
    "save_checkpoint",
]


# --------------------------------------------------------------------------- resume checks


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and k != "env":
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def check_resume_changes(old: TrainConfig, new: TrainConfig) -> None:
    """TrainError naming the first key of FIXED_ON_RESUME that differs (and reward
    normalisation switched on for a run saved without any VecNormalize statistics)."""
    a, b = _flat(old.to_dict()), _flat(new.to_dict())
    for key in FIXED_ON_RESUME:
        if a.get(key) != b.get(key):
            raise TrainError(f"--set {key}={b.get(key)!r}: cannot be applied on --resume "
                             f"(the saved model has {a.get(key)!r}; its network is fixed); "
                             "start a new run with another --out to change it")
    if new.normalize.reward and not (old.normalize.obs or old.normalize.reward):
        raise TrainError("--set normalize.reward=true: cannot be applied on --resume (the "
                         "run was trained without VecNormalize statistics); start a new "
                         "run with another --out to change it")


# --------------------------------------------------------------------------- training


@dataclass
class _Setup:
    """Everything a training segment needs, built and checked before anything is written."""

    venv: object = None
    eval_env: object = None
    model: object = None
    segment: str = ""
    resumed_from: Path | None = None
    summary: dict | None = None
    nothing_to_do: str | None = None
    notes: list = field(default_factory=list)


def _prepare(cfg: TrainConfig, run: Path, resume: bool) -> _Setup:
    """Build the envs and the model (loaded on --resume): every check, no file written."""
    setup = _Setup()
    if not resume:
        check_fresh_run_dir(run)
        venv = make_vec_env(cfg, cfg.n_envs, cfg.seed)
        if cfg.normalize.obs or cfg.normalize.reward:
            venv = wrap_normalize(venv, cfg)
        setup.venv = venv
        setup.model = build_model(cfg, venv)
    else:
        old = read_run_config(run)
        check_resume_changes(old, cfg)
        setup.summary = read_summary(run)
        need_norm = cfg.normalize.obs or cfg.normalize.reward
        cands = checkpoints(run, need_norm)
        if not cands:
            raise TrainError(f"{run} has no intact checkpoint or final model to resume from; "
                             "start a fresh run with another --out")
        n_prev = cands[0][2]
        if cfg.total_timesteps <= n_prev:
            msg = (f"{run}: already at {n_prev} >= total_timesteps {cfg.total_timesteps}; "
                   "nothing to do (raise it with --set total_timesteps=N)")
            if setup.summary is None:
                raise TrainError(msg + f", and it has no {SUMMARY_FILE} to report")
            setup.nothing_to_do = msg
            return setup
        k = 1
        while (run / "logs" / f"resume-{k}").exists() or (run / "eval" / f"resume-{k}").exists():
            k += 1
        setup.segment = f"resume-{k}"
        # a resumed segment draws new episodes (seed + 1000 k), the model keeps its state
        base = make_vec_env(cfg, cfg.n_envs, cfg.seed + 1000 * k)
        hp = ppo_hyperparameters(cfg)
        err = None
        for model_path, norm_path, _ in cands:
            try:
                venv = base
                if norm_path is not None:
                    venv = load_vecnormalize(norm_path, base)
                    venv.training = True
                    venv.norm_reward = cfg.normalize.reward
                    venv.clip_obs = cfg.normalize.clip_obs
                    venv.clip_reward = cfg.normalize.clip_reward
                    venv.gamma = cfg.ppo.gamma
                elif need_norm:  # pragma: no cover - checkpoints() skipped these
                    raise TrainError(f"{model_path}: its VecNormalize statistics are missing")
                model = load_model(model_path, env=venv, device=cfg.device, **hp)
            except TrainError as e:
                if "does not match" in str(e) or "is for observations" in str(e):
                    raise  # the env changed: every checkpoint fails alike
                err = e
                setup.notes.append(f"skipping {model_path.name}: {e}")
                continue
            setup.venv, setup.model, setup.resumed_from = venv, model, model_path
            break
        else:
            raise TrainError(f"{run}: no checkpoint can be loaded; the newest error: {err}")
    if cfg.eval.freq > 0:
        setup.eval_env = make_eval_env(cfg, cfg.seed + 10_000)
    return setup


def train(cfg: TrainConfig, run: Path, resume: bool = False,
          log: Callable[..., Any] = print, extra_callbacks: Sequence[Any] = (),
          stage: str | None = None, record: TrainConfig | None = None) -> dict:
    """Train (or continue) a run; returns the summary written to train_summary.json.
    ``extra_callbacks``: more SB3 callbacks (e.g. for tests). Raises TrainError (nothing
    written) for a directory, checkpoint or override that cannot be used, and
    :class:`Interrupted` (a KeyboardInterrupt) after saving a checkpoint on SIGINT or
    SIGTERM. A config with a first stage (``start``) is run by
    :func:`agents.rl.start_stage.train_staged`, which calls this once per stage with
    ``stage`` (the stage whose best model the evaluations compete for: 'start' or
    'main') and ``record`` (the config config.yaml records, default ``cfg``); called
    without ``stage``, such a config is refused (TrainError) rather than trained without
    its first stage."""
    import torch
    from stable_baselines3.common.logger import configure

    run = Path(run)
    if stage is None:
        if cfg.start.timesteps or cfg.start.set:
            raise TrainError("this config has a first stage (start); train it with "
                             "agents.rl.start_stage.train_staged (as piezo-train does)")
        stage = "main"
    cfg = with_baseline_gains(cfg)  # a residual or imitating run records its loop
    record = cfg if record is None else with_baseline_gains(record)
    if cfg.torch_threads > 0:  # before the model is built: its initial weights depend on it
        torch.set_num_threads(cfg.torch_threads)
    setup = _prepare(cfg, run, resume)
    for note in setup.notes:
        log(note)
    if setup.nothing_to_do:
        log(setup.nothing_to_do)
        return setup.summary
    imitation = None if resume else imitate(setup.model, setup.venv, cfg, log)  # nothing
    # written yet: a signal during the imitation leaves no run directory behind
    kept = None  # the rollouts that imitate.keep_batches keeps cloning from
    if cfg.imitate.keep_batches:
        if imitation is not None:
            kept = imitation[1]
        elif not (run / ROLLOUTS_FILE).exists():
            raise TrainError(f"{run}: imitate.keep_batches needs {ROLLOUTS_FILE}, which is "
                             "missing; start a fresh run with another --out")
        else:
            kept = load_rollouts(run / ROLLOUTS_FILE)
    # --- from here on the run directory is written
    model, venv, eval_env, segment = setup.model, setup.venv, setup.eval_env, setup.segment
    remaining = cfg.total_timesteps - model.num_timesteps
    t0 = time.time()
    start_steps = model.num_timesteps
    stopped: Interrupted | None = None
    try:
        with stop_on_signals():  # from the first file written: a signal saves a checkpoint
            with signals_held():  # the config is written whole, then a signal stops
                run.mkdir(parents=True, exist_ok=True)
                atomic_write(run / CONFIG_FILE, text_writer(config_text(record)))
                if imitation is not None:
                    atomic_write(run / IMITATION_FILE,
                                 text_writer(json.dumps(imitation[0], indent=1) + "\n"))
                    if kept is not None:
                        save_rollouts(run / ROLLOUTS_FILE, *kept)
            if resume:
                log(f"resuming {run} from {setup.resumed_from.name} at "
                    f"{model.num_timesteps} timesteps")
            log_dir = run / "logs" / segment if segment else run / "logs"
            model.set_logger(configure(str(log_dir), logger_formats()))
            cb = make_callbacks(cfg, run, eval_env, segment, cfg.total_timesteps, stage)
            if kept is not None:
                cb.callbacks.append(clone_term(cfg, *kept))
            cb.callbacks.extend(extra_callbacks)
            model.learn(remaining, callback=cb, reset_num_timesteps=not resume,
                        progress_bar=False)
    except KeyboardInterrupt as e:
        stopped = e if isinstance(e, Interrupted) else Interrupted(signal.SIGINT)
        with signals_held(reraise=False):  # a second Ctrl-C does not cut the save
            p = save_checkpoint(model, run, reraise=False)
            wall = time.time() - t0
            summary = update_summary(run, model, wall, model.num_timesteps - start_steps,
                                      True)
        log(f"\ninterrupted ({signal.Signals(stopped.signum).name}) at {model.num_timesteps} "
            f"timesteps: checkpoint {p}; continue with: piezo-train --resume {run}")
    else:
        with signals_held(reraise=False) as got:
            save_pair(model, run / "final_model.zip", run / "final_vecnormalize.pkl")
            if cfg.checkpoint_freq > 0:
                save_checkpoint(model, run, reraise=False)
            wall = time.time() - t0
            summary = update_summary(run, model, wall, model.num_timesteps - start_steps,
                                      False)
        if got:
            stopped = Interrupted(got[0])
    finally:
        venv.close()
        if eval_env is not None:
            eval_env.close()
    if stopped is not None:
        raise stopped
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    """The piezo-train command line; returns the exit status."""
    ap = argparse.ArgumentParser(
        prog="piezo-train", description="Train PPO on the PiezoLegs env from a YAML config.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(__doc__.split("\n\n")[2:]).replace("``", ""))
    ap.add_argument("--config", help="YAML config (configs/*.yaml)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="override a config key (dotted, YAML value)")
    ap.add_argument("--out", help="run directory (default runs/<config name>)")
    ap.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    ap.add_argument("--help-config", action="store_true", help="list every config key")
    a = ap.parse_args(argv)
    if a.help_config:
        print(describe())
        return 0
    try:
        if a.resume:
            run = Path(a.resume)
            cfg = read_run_config(run, a.overrides)
            resolve.check_output_dir(run, "--resume")
            if a.config:
                print(f"--resume: using {run / CONFIG_FILE}; --config {a.config} ignored")
            if a.out and Path(a.out) != run:
                print(f"--resume: continuing in {run}; --out {a.out} ignored")
        else:
            if not a.config:
                ap.error("--config is required (or --resume DIR)")
            cfg = load_config(a.config, a.overrides)
            run = Path(a.out) if a.out else Path("runs") / Path(a.config).stem
            resolve.check_output_dir(run)
            check_fresh_run_dir(run)
        print(f"training {cfg.env_id} ({cfg.env or 'default env'}) for "
              f"{cfg.total_timesteps} timesteps on {cfg.n_envs} envs -> {run}")
        summary = train_staged(cfg, run, resume=bool(a.resume))
    except (ConfigError, TrainError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        return e.exit_status if isinstance(e, Interrupted) else 130
    seg = summary["segments"][-1] if summary.get("segments") else None
    if seg is None:
        print(f"done: {summary.get('num_timesteps')} timesteps -> {run}")
    else:
        print(f"done: {summary['num_timesteps']} timesteps, {seg['wall_s']:.1f} s "
              f"({seg['fps']} steps/s) -> {run}")
    return 0


def config_from_run(run: str | Path) -> TrainConfig:
    """The resolved config of a run directory."""
    return read_run_config(Path(run))


if __name__ == "__main__":
    sys.exit(main())
