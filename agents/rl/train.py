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
    final_model.zip, final_vecnormalize.pkl        at the end of training
    train_summary.json           timesteps, wall time, frames per second

Ctrl-C saves a checkpoint (and exits with status 130); ``--resume DIR`` loads the latest
checkpoint of DIR with its VecNormalize statistics and continues the timestep count and
the learning-rate and clip schedules up to ``total_timesteps``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from agents.rl.config import ConfigError, TrainConfig, describe, load_config, save_config

CONFIG_FILE = "config.yaml"


class TrainError(RuntimeError):
    """A run directory or model file that cannot be used."""


# --------------------------------------------------------------------------- env and model


def make_vec_env(cfg: TrainConfig, n_envs: int, seed: int | None, **overrides):
    """The SB3 VecEnv (batched physics) under VecMonitor, from the config's env kwargs."""
    from stable_baselines3.common.vec_env import VecMonitor

    import piezo_env
    from piezo_env.sb3 import make_sb3_vec_env

    kw = {**piezo_env.ENV_IDS[cfg.env_id]["kwargs"], **cfg.env_kwargs(), **overrides}
    keys = ("rod_speed_mps", "electrical_power_w", "reward_speed", "time_s")
    venv = make_sb3_vec_env(n_envs, seed=seed, info_keys=keys, **kw)
    return VecMonitor(venv)


def make_eval_env(cfg: TrainConfig, seed: int):
    """The periodic-evaluation env: one episode per sub-env, each at a fixed load spread
    evenly over the training load range (the configured fixed load, if any), so that
    successive evaluations, and the best-model choice, compare like with like."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    n = max(1, cfg.eval.n_episodes)
    kw = env_kwargs_of(cfg)
    if kw.get("load") is not None:
        loads = [float(kw["load"])] * n
    else:
        lo, hi = kw.get("load_range", (0.0, 6.0))
        loads = np.linspace(lo, hi, n).tolist()

    class FixedLoads(VecEnvWrapper):
        """Re-applies the per-sub-env loads at every reset()."""

        def reset(self):
            self.venv.set_options([{"load": x} for x in loads])
            return self.venv.reset()

        def step_wait(self):
            return self.venv.step_wait()

    return wrap_normalize(FixedLoads(make_vec_env(cfg, n, seed)), cfg, training=False)


def env_kwargs_of(cfg: TrainConfig) -> dict:
    """Resolved env keyword arguments (registration defaults of env_id, then the config)."""
    import piezo_env

    return {**piezo_env.ENV_IDS[cfg.env_id]["kwargs"], **cfg.env_kwargs()}


def wrap_normalize(venv, cfg: TrainConfig, training: bool = True):
    from stable_baselines3.common.vec_env import VecNormalize

    n = cfg.normalize
    return VecNormalize(venv, training=training, norm_obs=n.obs,
                        norm_reward=n.reward and training, clip_obs=n.clip_obs,
                        clip_reward=n.clip_reward, gamma=cfg.ppo.gamma)


def _schedule(kind: str, value: float):
    if kind == "linear":
        from stable_baselines3.common.utils import LinearSchedule

        return LinearSchedule(value, 0.0, 1.0)
    return value


def build_model(cfg: TrainConfig, venv):
    import torch
    from stable_baselines3 import PPO

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU,
           "leaky_relu": torch.nn.LeakyReLU}[cfg.policy.activation_fn]
    pk = dict(net_arch=dict(pi=list(cfg.policy.net_arch),
                            vf=list(cfg.policy.vf_arch or cfg.policy.net_arch)),
              activation_fn=act, log_std_init=cfg.policy.log_std_init,
              ortho_init=cfg.policy.ortho_init)
    p = cfg.ppo
    return PPO(
        "MlpPolicy", venv, learning_rate=_schedule(p.lr_schedule, p.learning_rate),
        n_steps=p.n_steps, batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma,
        gae_lambda=p.gae_lambda, clip_range=_schedule(p.clip_schedule, p.clip_range),
        ent_coef=p.ent_coef, vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm,
        target_kl=p.target_kl, use_sde=p.use_sde, sde_sample_freq=p.sde_sample_freq,
        normalize_advantage=p.normalize_advantage, policy_kwargs=pk, seed=cfg.seed,
        device=cfg.device, verbose=0,
    )


def logger_formats() -> list[str]:
    """CSV always; TensorBoard when it is importable (in the dev extra; not a runtime
    dependency)."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return ["csv"]
    return ["csv", "tensorboard"]


# --------------------------------------------------------------------------- callbacks


def _callbacks(cfg: TrainConfig, run: Path, eval_env, segment: str, total: int):
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )

    class SpeedLogger(BaseCallback):
        """Logs the mean rod speed along the task direction [mm/s] of each rollout."""

        def __init__(self):
            super().__init__()
            self._sum = 0.0
            self._n = 0

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                v = info.get("reward_speed")
                if v is not None:
                    self._sum += v
                    self._n += 1
            return True

        def _on_rollout_end(self) -> None:
            if self._n:
                self.logger.record("rollout/speed_mm_s", self._sum / self._n)
                bar.last_speed = self._sum / self._n
            self._sum, self._n = 0.0, 0

    class SaveNormOnBest(BaseCallback):
        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                vn.save(str(run / "best" / "vecnormalize.pkl"))
            return True

    bar = ProgressBar(total, cfg.progress_bar)
    cbs = [SpeedLogger(), bar]
    step_calls = lambda t: max(1, t // cfg.n_envs)  # noqa: E731 - callbacks count vec steps
    if cfg.checkpoint_freq > 0:
        cbs.append(CheckpointCallback(step_calls(cfg.checkpoint_freq), str(run / "checkpoints"),
                                      name_prefix="model", save_vecnormalize=True))
    if eval_env is not None and cfg.eval.freq > 0:
        cbs.append(EvalCallback(
            eval_env, callback_on_new_best=SaveNormOnBest(),
            n_eval_episodes=cfg.eval.n_episodes, eval_freq=step_calls(cfg.eval.freq),
            log_path=str(run / "eval" / segment) if segment else str(run / "eval"),
            best_model_save_path=str(run / "best"), deterministic=cfg.eval.deterministic,
            verbose=0))
    return CallbackList(cbs)


def _progress_callback_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class ProgressBar(_progress_callback_base()):
    """tqdm progress bar with frames per second, ETA and the rollout's mean speed; prints
    a line every ~10 % when tqdm is not installed or the output is not a terminal."""

    def __init__(self, total: int, enabled: bool = True):
        super().__init__()
        self.total = int(total)
        self.enabled = enabled
        self.bar = None
        self._t0 = None
        self._start = 0
        self._next_print = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.time()
        self._start = self.num_timesteps
        if not self.enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None and sys.stderr.isatty():
            self.bar = tqdm(total=self.total, initial=self.num_timesteps, unit="step",
                            unit_scale=True, dynamic_ncols=True, smoothing=0.1)
        self._next_print = self.num_timesteps

    last_speed: float | None = None
    """Mean rod speed of the last rollout [mm/s] (set by the speed logger)."""

    def _speed(self) -> str:
        v = self.last_speed
        return "" if v is None else f"rollout speed {v:.2f} mm/s"

    def _on_step(self) -> bool:
        if not self.enabled:
            return True
        n = self.num_timesteps
        if self.bar is not None:
            self.bar.n = min(n, self.total)
            if n % max(1, self.total // 200) < self.training_env.num_envs:
                self.bar.set_postfix_str(self._speed(), refresh=False)
            self.bar.refresh() if n % (self.training_env.num_envs * 16) == 0 else None
        elif n >= self._next_print:
            el = time.time() - self._t0
            fps = (n - self._start) / el if el > 0 else 0.0
            eta = (self.total - n) / fps if fps > 0 else float("nan")
            print(f"  {n:>9d}/{self.total} steps  {fps:7.0f} steps/s  ETA {eta:6.0f} s  "
                  f"{self._speed()}", flush=True)
            self._next_print = n + max(1, self.total // 10)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.n = min(self.num_timesteps, self.total)
            self.bar.close()


# --------------------------------------------------------------------------- run directory


CKPT_RE = re.compile(r"model_(\d+)_steps\.zip$")


def latest_checkpoint(run: Path) -> tuple[Path, Path | None, int] | None:
    """(model zip, VecNormalize pkl or None, timesteps) of the newest checkpoint."""
    found = []
    for p in (run / "checkpoints").glob("model_*_steps.zip"):
        m = CKPT_RE.search(p.name)
        if m:
            found.append((int(m.group(1)), p))
    if (run / "final_model.zip").exists():
        summary = run / "train_summary.json"
        n = json.loads(summary.read_text()).get("num_timesteps", 0) if summary.exists() else 0
        found.append((int(n), run / "final_model.zip"))
    if not found:
        return None
    n, p = max(found, key=lambda t: t[0])
    if p.name == "final_model.zip":
        norm = run / "final_vecnormalize.pkl"
    else:
        norm = p.with_name(f"model_vecnormalize_{n}_steps.pkl")
    return p, (norm if norm.exists() else None), n


def load_model(path: Path, env=None, device: str = "cpu"):
    """PPO.load with a clear error naming a missing or unreadable file."""
    from stable_baselines3 import PPO

    path = Path(path)
    if not path.is_file():
        raise TrainError(f"model file {path} does not exist")
    try:
        return PPO.load(str(path), env=env, device=device)
    except Exception as e:  # corrupt zip, wrong pickle, truncated file ...
        raise TrainError(f"model file {path} cannot be loaded ({type(e).__name__}: {e}); "
                         "it is corrupt or not an SB3 PPO model") from None


def load_vecnormalize(path: Path, venv):
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    if not path.is_file():
        raise TrainError(f"VecNormalize statistics file {path} does not exist")
    try:
        return VecNormalize.load(str(path), venv)
    except Exception as e:
        raise TrainError(f"VecNormalize statistics file {path} cannot be loaded "
                         f"({type(e).__name__}: {e})") from None


def read_run_config(run: Path, overrides=None) -> TrainConfig:
    path = Path(run) / CONFIG_FILE
    if not path.is_file():
        raise TrainError(f"{run} is not a training run directory: {path} does not exist")
    return load_config(path, overrides)


def _save_checkpoint(model, run: Path, tag: str | None = None) -> Path:
    n = model.num_timesteps
    d = run / "checkpoints"
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"model_{n}_steps.zip"
    model.save(str(p))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(d / f"model_vecnormalize_{n}_steps.pkl"))
    return p


# --------------------------------------------------------------------------- training


def train(cfg: TrainConfig, run: Path, resume: bool = False, log=print,
          extra_callbacks=()) -> dict:
    """Train (or continue) a run; returns the summary written to train_summary.json.
    ``extra_callbacks``: more SB3 callbacks (e.g. for tests)."""
    import torch
    from stable_baselines3.common.logger import configure

    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    segment = ""
    prev = None
    if resume:
        prev = latest_checkpoint(run)
        if prev is None:
            raise TrainError(f"{run} has no checkpoint or final model to resume from")
        k = 1
        while (run / "logs" / f"resume-{k}").exists():
            k += 1
        segment = f"resume-{k}"
        if cfg.total_timesteps <= prev[2]:
            log(f"{run}: already at {prev[2]} >= total_timesteps {cfg.total_timesteps}; "
                "nothing to do (raise it with --set total_timesteps=N)")
            return json.loads((run / "train_summary.json").read_text())
    save_config(cfg, run / CONFIG_FILE)
    # a resumed segment draws new episodes (seed + 1000 k), the model keeps its own state
    seg_k = int(segment.split("-")[1]) if segment else 0
    venv = make_vec_env(cfg, cfg.n_envs, cfg.seed + 1000 * seg_k)
    eval_env = None
    if cfg.eval.freq > 0:
        eval_env = make_eval_env(cfg, cfg.seed + 10_000)
    if resume:
        model_path, norm_path, n_prev = prev
        if norm_path is not None:
            venv = load_vecnormalize(norm_path, venv)
            venv.training = True
            venv.norm_reward = cfg.normalize.reward
        elif cfg.normalize.obs or cfg.normalize.reward:
            raise TrainError(f"{model_path}: its VecNormalize statistics file is missing")
        model = load_model(model_path, env=venv, device=cfg.device)
        log(f"resuming {run} from {model_path.name} at {model.num_timesteps} timesteps")
    else:
        if cfg.normalize.obs or cfg.normalize.reward:
            venv = wrap_normalize(venv, cfg)
        model = build_model(cfg, venv)
    log_dir = run / "logs" / segment if segment else run / "logs"
    model.set_logger(configure(str(log_dir), logger_formats()))
    remaining = cfg.total_timesteps - model.num_timesteps
    t0 = time.time()
    start_steps = model.num_timesteps
    interrupted = False
    if remaining > 0:
        cb = _callbacks(cfg, run, eval_env, segment, cfg.total_timesteps)
        cb.callbacks.extend(extra_callbacks)
        try:
            model.learn(remaining, callback=cb, reset_num_timesteps=not resume,
                        progress_bar=False)
        except KeyboardInterrupt:
            interrupted = True
            p = _save_checkpoint(model, run)
            log(f"\ninterrupted at {model.num_timesteps} timesteps: checkpoint {p}; "
                f"continue with: piezo-train --resume {run}")
    wall = time.time() - t0
    if not interrupted and remaining > 0:
        model.save(str(run / "final_model.zip"))
        vn = model.get_vec_normalize_env()
        if vn is not None:
            vn.save(str(run / "final_vecnormalize.pkl"))
        if cfg.checkpoint_freq > 0:
            _save_checkpoint(model, run)
    summary = _update_summary(run, model, wall, model.num_timesteps - start_steps,
                              interrupted)
    venv.close()
    if eval_env is not None:
        eval_env.close()
    if interrupted:
        raise KeyboardInterrupt
    return summary


def _update_summary(run: Path, model, wall: float, steps: int, interrupted: bool) -> dict:
    path = run / "train_summary.json"
    old = json.loads(path.read_text()) if path.exists() else {"segments": []}
    seg = {"timesteps": int(steps), "wall_s": round(wall, 2),
           "fps": round(steps / wall, 1) if wall > 0 else None, "interrupted": interrupted}
    old["segments"].append(seg)
    old["num_timesteps"] = int(model.num_timesteps)
    old["wall_s"] = round(sum(s["wall_s"] for s in old["segments"]), 2)
    path.write_text(json.dumps(old, indent=2) + "\n")
    return old


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="piezo-train", description="Train PPO on the PiezoLegs env from a YAML config.",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n")[2])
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
            if a.config:
                print(f"--resume: using {run / CONFIG_FILE}; --config {a.config} ignored")
        else:
            if not a.config:
                ap.error("--config is required (or --resume DIR)")
            cfg = load_config(a.config, a.overrides)
            run = Path(a.out) if a.out else Path("runs") / Path(a.config).stem
            if (run / CONFIG_FILE).exists() and latest_checkpoint(run) is not None:
                print(f"error: {run} already holds a run; use --resume {run} or another --out",
                      file=sys.stderr)
                return 2
        print(f"training {cfg.env_id} ({cfg.env_kwargs() or 'default env'}) for "
              f"{cfg.total_timesteps} timesteps on {cfg.n_envs} envs -> {run}")
        summary = train(cfg, run, resume=bool(a.resume))
    except (ConfigError, TrainError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    seg = summary["segments"][-1]
    print(f"done: {summary['num_timesteps']} timesteps, {seg['wall_s']:.1f} s "
          f"({seg['fps']} steps/s) -> {run}")
    return 0


def config_from_run(run) -> TrainConfig:
    """The resolved config of a run directory."""
    return read_run_config(Path(run))




if __name__ == "__main__":
    sys.exit(main())
