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
import contextlib
import json
import math
import os
import pickle
import re
import signal
import sys
import threading
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.rl import resolve
from agents.rl.config import (
    CONFIG_FILE,
    ConfigError,
    TrainConfig,
    config_text,
    describe,
    load_config,
)

SUMMARY_FILE = "train_summary.json"
BEST_FILE = "best.json"
RUN_ARTEFACTS = (CONFIG_FILE, SUMMARY_FILE, "final_model.zip", "final_vecnormalize.pkl",
                 "logs", "eval", "checkpoints", "best")
"""Files and folders of a run directory; a fresh run refuses a folder holding any."""
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


class TrainError(RuntimeError):
    """A run directory or model file that cannot be used."""


class Interrupted(KeyboardInterrupt):
    """Training stopped by a signal (SIGINT or SIGTERM); ``signum`` says which."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        return EXIT_STATUS.get(self.signum, 128 + self.signum)


# --------------------------------------------------------------------------- env and model


def env_kwargs_of(cfg: TrainConfig) -> dict:
    """Resolved env keyword arguments (registration defaults of env_id, then the config);
    see :func:`agents.rl.resolve.env_kwargs`."""
    return resolve.env_kwargs(cfg)


def make_vec_env(cfg: TrainConfig, n_envs: int, seed: int | None, **overrides):
    """The SB3 VecEnv (batched physics) under VecMonitor, from the config's env kwargs."""
    from stable_baselines3.common.vec_env import VecMonitor

    from piezo_env.sb3 import make_sb3_vec_env

    kw = resolve.env_kwargs(cfg, **overrides)
    keys = ("rod_speed_mps", "electrical_power_w", "reward_speed", "time_s")
    venv = make_sb3_vec_env(n_envs, seed=seed, info_keys=keys, **kw)
    return VecMonitor(venv)


def make_eval_env(cfg: TrainConfig, seed: int):
    """The periodic-evaluation env: one episode per sub-env, each at a fixed load spread
    evenly over the training load range (the configured fixed load, if any), so that
    successive evaluations, and the best-model choice, compare like with like."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    n = max(1, cfg.eval.n_episodes)
    ec = resolve.env_config(cfg)
    if ec.load is not None:
        loads = [float(ec.load)] * n
    else:
        lo, hi = ec.load_range
        loads = np.linspace(lo, hi, n).tolist()

    class FixedLoads(VecEnvWrapper):
        """Re-applies the per-sub-env loads at every reset()."""

        def reset(self):
            self.venv.set_options([{"load": x} for x in loads])
            return self.venv.reset()

        def step_wait(self):
            return self.venv.step_wait()

    return wrap_normalize(FixedLoads(make_vec_env(cfg, n, seed)), cfg, training=False)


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


def ppo_hyperparameters(cfg: TrainConfig) -> dict:
    """The PPO arguments of the config that a loaded model takes over on --resume (all
    but the policy network and use_sde, which the saved weights fix)."""
    p = cfg.ppo
    return dict(learning_rate=_schedule(p.lr_schedule, p.learning_rate), n_steps=p.n_steps,
                batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma,
                gae_lambda=p.gae_lambda, clip_range=_schedule(p.clip_schedule, p.clip_range),
                ent_coef=p.ent_coef, vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm,
                target_kl=p.target_kl, sde_sample_freq=p.sde_sample_freq,
                normalize_advantage=p.normalize_advantage)


def build_model(cfg: TrainConfig, venv):
    import torch
    from stable_baselines3 import PPO

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU,
           "leaky_relu": torch.nn.LeakyReLU}[cfg.policy.activation_fn]
    pk = dict(net_arch=dict(pi=list(cfg.policy.net_arch),
                            vf=list(cfg.policy.vf_arch or cfg.policy.net_arch)),
              activation_fn=act, log_std_init=cfg.policy.log_std_init,
              ortho_init=cfg.policy.ortho_init)
    return PPO("MlpPolicy", venv, use_sde=cfg.ppo.use_sde, policy_kwargs=pk, seed=cfg.seed,
               device=cfg.device, verbose=0, **ppo_hyperparameters(cfg))


def logger_formats() -> list[str]:
    """CSV always; TensorBoard when it is importable (in the dev extra; not a runtime
    dependency)."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return ["csv"]
    return ["csv", "tensorboard"]


# --------------------------------------------------------------------------- signals


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def _stop_on_signals():
    """SIGINT and SIGTERM raise :class:`Interrupted` (main thread only)."""
    if not _in_main_thread():
        yield
        return

    def stop(signum, frame):
        raise Interrupted(signum)

    old = {s: signal.signal(s, stop) for s in EXIT_STATUS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def _signals_held(reraise: bool = True):
    """SIGINT and SIGTERM are recorded, not acted on, inside the block (a file being
    written is finished); with ``reraise`` the first one raises :class:`Interrupted` once
    the block is done. Yields the list of the signals received."""
    got: list[int] = []
    if not _in_main_thread():
        yield got
        return
    old = {s: signal.signal(s, lambda n, f: got.append(n)) for s in EXIT_STATUS}
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
    if got and reraise:
        raise Interrupted(got[0])


# --------------------------------------------------------------------------- atomic files


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, write) -> Path:
    """Write ``path`` via ``write(binary file)`` to a temporary name in the same folder,
    fsync it and rename it into place: ``path`` is either the old file or complete."""
    path = Path(path)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)
    return path


def _write_model(model, f) -> None:
    model.save(f)


def _write_vecnormalize(vn, f) -> None:
    pickle.dump(vn, f)  # what VecNormalize.save writes


def _write_text(text: str):
    return lambda f: f.write(text.encode("utf-8"))


def _save_pair(model, zip_path: Path, pkl_path: Path | None) -> None:
    """The VecNormalize statistics first, the model zip last (both atomic)."""
    vn = model.get_vec_normalize_env()
    if vn is not None and pkl_path is not None:
        atomic_write(pkl_path, lambda f: _write_vecnormalize(vn, f))
    atomic_write(zip_path, lambda f: _write_model(model, f))


# --------------------------------------------------------------------------- callbacks


def read_best(run: Path) -> float:
    """Mean reward of the run's best model so far (-inf without one): best/best.json, or
    for runs without it the best of their evaluations.npz files."""
    run = Path(run)
    path = run / "best" / BEST_FILE
    if path.is_file():
        try:
            v = float(json.loads(path.read_text())["mean_reward"])
            if not math.isnan(v):
                return v
        except (ValueError, KeyError, TypeError, OSError):
            pass
    if not (run / "best" / "best_model.zip").exists():
        return -math.inf
    best = -math.inf
    for npz in (run / "eval").rglob("evaluations.npz") if (run / "eval").is_dir() else ():
        try:
            with np.load(npz) as d:
                r = np.asarray(d["results"], float)
            if r.size:
                best = max(best, float(np.nanmax(r.mean(axis=1))))
        except Exception:  # an unreadable evaluation file does not stop training
            continue
    return best


def _callbacks(cfg: TrainConfig, run: Path, eval_env, segment: str, total: int):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback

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

    class Checkpoint(BaseCallback):
        """Atomic checkpoint (model + VecNormalize statistics) every ``every`` calls."""

        def __init__(self, every: int):
            super().__init__()
            self.every = every

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                save_checkpoint(self.model, run)
            return True

    class SaveBest(BaseCallback):
        """On a new best evaluation: best_model.zip and vecnormalize.pkl, replaced only
        when strictly better than best.json's mean reward."""

        def __init__(self, best: float):
            super().__init__()
            self.best = best

        def _on_step(self) -> bool:
            reward = float(self.parent.best_mean_reward)
            if not reward > self.best:
                return True
            save_best(self.model, run, reward, self.best)
            self.best = reward
            return True

    bar = ProgressBar(total, cfg.progress_bar)
    cbs = [SpeedLogger(), bar]
    step_calls = lambda t: max(1, t // cfg.n_envs)  # noqa: E731 - callbacks count vec steps
    if cfg.checkpoint_freq > 0:
        cbs.append(Checkpoint(step_calls(cfg.checkpoint_freq)))
    if eval_env is not None and cfg.eval.freq > 0:
        best = read_best(run)
        ev = EvalCallback(
            eval_env, callback_on_new_best=SaveBest(best),
            n_eval_episodes=cfg.eval.n_episodes, eval_freq=step_calls(cfg.eval.freq),
            log_path=str(run / "eval" / segment) if segment else str(run / "eval"),
            best_model_save_path=None, deterministic=cfg.eval.deterministic, verbose=0)
        ev.best_mean_reward = best  # only a strictly better evaluation is a new best
        cbs.append(ev)
    return CallbackList(cbs)


def save_best(model, run: Path, reward: float, previous: float = -math.inf) -> None:
    """Write best/vecnormalize.pkl, best/best_model.zip and best/best.json (atomically,
    in this order; signals held until done)."""
    d = Path(run) / "best"
    d.mkdir(parents=True, exist_ok=True)
    with _signals_held():
        path = d / BEST_FILE
        history = []
        if path.is_file():
            with contextlib.suppress(ValueError, OSError, AttributeError):
                history = list(json.loads(path.read_text()).get("history", []))
        _save_pair(model, d / "best_model.zip", d / "vecnormalize.pkl")
        entry = {"mean_reward": reward, "num_timesteps": int(model.num_timesteps)}
        history.append(entry)
        data = {**entry, "previous_mean_reward": previous if math.isfinite(previous)
                else None, "history": history}
        atomic_write(path, _write_text(json.dumps(data, indent=2) + "\n"))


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


def run_artefacts(run: Path) -> list[str]:
    """The run files and folders in ``run`` (what a fresh run must not overwrite)."""
    run = Path(run)
    if not run.is_dir():
        return []
    found = [n for n in RUN_ARTEFACTS if (run / n).exists()]
    found += sorted(p.name for p in run.glob("*.zip") if p.name not in found)
    return found


def check_fresh_run_dir(run: Path) -> None:
    """TrainError if ``run`` already holds run files (a fresh run would overwrite them)."""
    found = run_artefacts(run)
    if found:
        raise TrainError(f"{run} already holds a training run ({', '.join(found)}); "
                         f"continue it with --resume {run} or choose a new --out")


def read_summary(run: Path) -> dict | None:
    """train_summary.json of a run (None when absent); TrainError when it is corrupt."""
    path = Path(run) / SUMMARY_FILE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("segments", []), list):
            raise ValueError("not a mapping with a 'segments' list")
    except (ValueError, OSError) as e:
        raise TrainError(f"{path} is corrupt ({type(e).__name__}: {e}); repair it or move "
                         "it away to continue this run") from None
    data.setdefault("segments", [])
    return data


def _zip_timesteps(path: Path) -> int | None:
    """num_timesteps stored in a model zip; None when the zip is incomplete or corrupt."""
    try:
        with zipfile.ZipFile(path) as z:
            if "data" not in z.namelist() or "policy.pth" not in z.namelist():
                return None
            if z.testzip() is not None:
                return None
            return int(json.loads(z.read("data"))["num_timesteps"])
    except Exception:
        return None


def _pickle_ok(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            pickle.load(f)
        return True
    except Exception:
        return False


def _needs_norm(run: Path) -> bool:
    try:
        cfg = load_config(Path(run) / CONFIG_FILE)
    except (ConfigError, OSError):
        return False
    return cfg.normalize.obs or cfg.normalize.reward


def checkpoints(run: Path, need_norm: bool | None = None) -> list[tuple[Path, Path | None, int]]:
    """Every intact (model zip, VecNormalize pkl or None, timesteps) of the run, newest
    first: the checkpoints and the final model. A zip that is incomplete or corrupt, or
    whose statistics are missing or unreadable while ``need_norm`` (default: the run's
    config normalises), is skipped."""
    run = Path(run)
    if need_norm is None:
        need_norm = _needs_norm(run)
    found = []
    for p in (run / "checkpoints").glob("model_*_steps.zip"):
        m = CKPT_RE.fullmatch(p.name)
        if m:
            n = int(m.group(1))
            found.append((n, 1, p, p.with_name(f"model_vecnormalize_{n}_steps.pkl")))
    final = run / "final_model.zip"
    if final.exists():
        n = _zip_timesteps(final)
        if n is not None:
            found.append((n, 0, final, run / "final_vecnormalize.pkl"))
    out = []
    for n, _, p, norm in sorted(found, key=lambda t: (t[0], t[1]), reverse=True):
        if _zip_timesteps(p) is None:
            continue
        if norm.exists() and not _pickle_ok(norm):
            norm = None
            if need_norm:
                continue
        elif not norm.exists():
            if need_norm:
                continue
            norm = None
        out.append((p, norm, n))
    return out


def latest_checkpoint(run: Path, need_norm: bool | None = None
                      ) -> tuple[Path, Path | None, int] | None:
    """(model zip, VecNormalize pkl or None, timesteps) of the newest intact checkpoint
    (see :func:`checkpoints`)."""
    found = checkpoints(run, need_norm)
    return found[0] if found else None


def load_model(path: Path, env=None, device: str = "cpu", **hyperparameters):
    """PPO.load with a clear error naming a missing or unreadable file (``env``: checked
    against the model's spaces; ``hyperparameters``: attributes set before the model's
    schedules and rollout buffer are built, e.g. learning_rate, n_epochs)."""
    from stable_baselines3 import PPO

    path = Path(path)
    if not path.is_file():
        raise TrainError(f"model file {path} does not exist")
    try:
        return PPO.load(str(path), env=env, device=device, **hyperparameters)
    except ValueError as e:
        if "spaces do not match" in str(e):
            raise TrainError(f"model file {path}: the env does not match the model ({e}); "
                             "keys that change the observation or action (env_id, "
                             "env.observe, env.observe_load, env.action_mode, "
                             "env.waveform_samples) cannot change on --resume") from None
        raise TrainError(f"model file {path} cannot be loaded ({type(e).__name__}: {e}); "
                         "it is corrupt or not an SB3 PPO model") from None
    except Exception as e:  # corrupt zip, wrong pickle, truncated file ...
        raise TrainError(f"model file {path} cannot be loaded ({type(e).__name__}: {e}); "
                         "it is corrupt or not an SB3 PPO model") from None


def load_vecnormalize(path: Path, venv):
    """VecNormalize statistics around ``venv``; TrainError when the file is missing,
    unreadable or its observation shape differs from the env's."""
    path = Path(path)
    if not path.is_file():
        raise TrainError(f"VecNormalize statistics file {path} does not exist")
    try:
        with open(path, "rb") as f:
            vn = pickle.load(f)
    except Exception as e:
        raise TrainError(f"VecNormalize statistics file {path} cannot be loaded "
                         f"({type(e).__name__}: {e})") from None
    want = getattr(getattr(vn, "observation_space", None), "shape", None)
    have = venv.observation_space.shape
    if want != have:
        raise TrainError(f"VecNormalize statistics file {path} is for observations of shape "
                         f"{want}, the env gives {have}: keys that change the observation "
                         "(env.observe, env.observe_load, env.action_mode, env_id) cannot "
                         "change on --resume")
    try:
        vn.set_venv(venv)
    except Exception as e:
        raise TrainError(f"VecNormalize statistics file {path} cannot be used "
                         f"({type(e).__name__}: {e})") from None
    return vn


def read_run_config(run: Path, overrides=None) -> TrainConfig:
    path = Path(run) / CONFIG_FILE
    if not path.is_file():
        raise TrainError(f"{run} is not a training run directory: {path} does not exist")
    return load_config(path, overrides)


def save_checkpoint(model, run: Path, reraise: bool = True) -> Path:
    """checkpoints/model_<N>_steps.zip with its VecNormalize statistics, atomically (the
    statistics first, the zip last); signals held until both are written."""
    n = model.num_timesteps
    d = Path(run) / "checkpoints"
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"model_{n}_steps.zip"
    with _signals_held(reraise):
        _save_pair(model, p, d / f"model_vecnormalize_{n}_steps.pkl")
    return p


_save_checkpoint = save_checkpoint

FIXED_ON_RESUME = ("policy.net_arch", "policy.vf_arch", "policy.activation_fn",
                   "policy.log_std_init", "policy.ortho_init", "ppo.use_sde", "normalize.obs")
"""Keys a resume cannot apply: the saved network and its inputs fix them."""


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


def train(cfg: TrainConfig, run: Path, resume: bool = False, log=print,
          extra_callbacks=()) -> dict:
    """Train (or continue) a run; returns the summary written to train_summary.json.
    ``extra_callbacks``: more SB3 callbacks (e.g. for tests). Raises TrainError (nothing
    written) for a directory, checkpoint or override that cannot be used, and
    :class:`Interrupted` (a KeyboardInterrupt) after saving a checkpoint on SIGINT or
    SIGTERM."""
    import torch
    from stable_baselines3.common.logger import configure

    run = Path(run)
    setup = _prepare(cfg, run, resume)
    for note in setup.notes:
        log(note)
    if setup.nothing_to_do:
        log(setup.nothing_to_do)
        return setup.summary
    # --- from here on the run directory is written
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    model, venv, eval_env, segment = setup.model, setup.venv, setup.eval_env, setup.segment
    remaining = cfg.total_timesteps - model.num_timesteps
    t0 = time.time()
    start_steps = model.num_timesteps
    stopped: Interrupted | None = None
    try:
        with _stop_on_signals():  # from the first file written: a signal saves a checkpoint
            with _signals_held():  # the config is written whole, then a signal stops
                run.mkdir(parents=True, exist_ok=True)
                atomic_write(run / CONFIG_FILE, _write_text(config_text(cfg)))
            if resume:
                log(f"resuming {run} from {setup.resumed_from.name} at "
                    f"{model.num_timesteps} timesteps")
            log_dir = run / "logs" / segment if segment else run / "logs"
            model.set_logger(configure(str(log_dir), logger_formats()))
            cb = _callbacks(cfg, run, eval_env, segment, cfg.total_timesteps)
            cb.callbacks.extend(extra_callbacks)
            model.learn(remaining, callback=cb, reset_num_timesteps=not resume,
                        progress_bar=False)
    except KeyboardInterrupt as e:
        stopped = e if isinstance(e, Interrupted) else Interrupted(signal.SIGINT)
        with _signals_held(reraise=False):  # a second Ctrl-C does not cut the save
            p = save_checkpoint(model, run, reraise=False)
            wall = time.time() - t0
            summary = _update_summary(run, model, wall, model.num_timesteps - start_steps,
                                      True)
        log(f"\ninterrupted ({signal.Signals(stopped.signum).name}) at {model.num_timesteps} "
            f"timesteps: checkpoint {p}; continue with: piezo-train --resume {run}")
    else:
        with _signals_held(reraise=False) as got:
            _save_pair(model, run / "final_model.zip", run / "final_vecnormalize.pkl")
            if cfg.checkpoint_freq > 0:
                save_checkpoint(model, run, reraise=False)
            wall = time.time() - t0
            summary = _update_summary(run, model, wall, model.num_timesteps - start_steps,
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


def _update_summary(run: Path, model, wall: float, steps: int, interrupted: bool) -> dict:
    path = run / SUMMARY_FILE
    try:
        old = read_summary(run) or {"segments": []}
    except TrainError:  # checked before training; never lose the segment just trained
        old = {"segments": []}
        with contextlib.suppress(OSError):
            os.replace(path, path.with_name(SUMMARY_FILE + ".corrupt"))
    seg = {"timesteps": int(steps), "wall_s": round(wall, 2),
           "fps": round(steps / wall, 1) if wall > 0 else None, "interrupted": interrupted}
    old["segments"].append(seg)
    old["num_timesteps"] = int(model.num_timesteps)
    old["wall_s"] = round(sum(s["wall_s"] for s in old["segments"]), 2)
    atomic_write(path, _write_text(json.dumps(old, indent=2) + "\n"))
    return old


def main(argv=None) -> int:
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
        summary = train(cfg, run, resume=bool(a.resume))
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


def config_from_run(run) -> TrainConfig:
    """The resolved config of a run directory."""
    return read_run_config(Path(run))


if __name__ == "__main__":
    sys.exit(main())
