"""Run-directory files of piezo-train: atomic writes, checkpoints (save, list, validate,
the newest intact one), the best model and best/best.json, train_summary.json, the run
config, and loading a PPO model or its VecNormalize statistics with clear errors.

Files are written atomically (a temporary name, fsync, rename): a checkpoint's VecNormalize
statistics first and its model zip last, so a checkpoint whose zip exists is complete.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pickle
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from agents.rl.config import CONFIG_FILE, ConfigError, TrainConfig, load_config
from agents.rl.signals import signals_held

__all__ = [
    "BEST_FILE",
    "CKPT_RE",
    "RUN_ARTEFACTS",
    "SUMMARY_FILE",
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
    "save_pair",
    "stats_path",
    "summary_complete",
    "text_writer",
    "update_summary",
]

SUMMARY_FILE = "train_summary.json"
BEST_FILE = "best.json"
IMITATION_FILE = "imitation.json"
"""What the behaviour cloning before PPO did (``imitate``): samples, losses, seconds."""
ROLLOUTS_FILE = "imitation_rollouts.npz"
"""The baseline's rollouts (raw observations, actions) that ``imitate.keep_batches``
keeps cloning from, kept for a resume."""
RUN_ARTEFACTS = (CONFIG_FILE, SUMMARY_FILE, IMITATION_FILE, ROLLOUTS_FILE, "final_model.zip",
                 "final_vecnormalize.pkl", "logs", "eval", "checkpoints", "best", "low_load")
"""Files and folders of a run directory; a fresh run refuses a folder holding any."""


class TrainError(RuntimeError):
    """A run directory or model file that cannot be used."""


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


def atomic_write(path: Path, write: Callable[[IO[bytes]], Any]) -> Path:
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


def _write_model(model: Any, f: IO[bytes]) -> None:
    model.save(f)


def _write_vecnormalize(vn: Any, f: IO[bytes]) -> None:
    pickle.dump(vn, f)  # what VecNormalize.save writes


def text_writer(text: str) -> Callable[[IO[bytes]], Any]:
    """A writer for :func:`atomic_write` of ``text`` (UTF-8)."""
    return lambda f: f.write(text.encode("utf-8"))


def save_pair(model: Any, zip_path: Path, pkl_path: Path | None) -> None:
    """The VecNormalize statistics first, the model zip last (both atomic)."""
    vn = model.get_vec_normalize_env()
    if vn is not None and pkl_path is not None:
        atomic_write(pkl_path, lambda f: _write_vecnormalize(vn, f))
    atomic_write(zip_path, lambda f: _write_model(model, f))


# --------------------------------------------------------------------------- best model


def read_best(run: Path, stage: str = "main") -> float:
    """Mean reward of the run's best model so far (-inf without one): best/best.json, or
    for runs without it the best of their evaluations.npz files. -inf when best.json's
    best is of another training stage (its ``stage``, "main" when absent; see
    :mod:`agents.rl.start_stage`)."""
    run = Path(run)
    path = run / "best" / BEST_FILE
    if path.is_file():
        try:
            data = json.loads(path.read_text())
            if data.get("stage", "main") != stage:
                return -math.inf
            v = float(data["mean_reward"])
            if not math.isnan(v):
                return v
        except (ValueError, KeyError, TypeError, OSError, AttributeError):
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


def save_best(model: Any, run: Path, reward: float, previous: float = -math.inf,
              stage: str = "main") -> None:
    """Write best/vecnormalize.pkl, best/best_model.zip and best/best.json (atomically,
    in this order; signals held until done). ``stage``: the training stage of this best,
    recorded when it is not "main" (a first stage's, :mod:`agents.rl.start_stage`)."""
    d = Path(run) / "best"
    d.mkdir(parents=True, exist_ok=True)
    with signals_held():
        path = d / BEST_FILE
        history = []
        if path.is_file():
            with contextlib.suppress(ValueError, OSError, AttributeError):
                history = list(json.loads(path.read_text()).get("history", []))
        save_pair(model, d / "best_model.zip", d / "vecnormalize.pkl")
        entry = {"mean_reward": reward, "num_timesteps": int(model.num_timesteps)}
        if stage != "main":
            entry["stage"] = stage
        history.append(entry)
        data = {**entry, "previous_mean_reward": previous if math.isfinite(previous)
                else None, "history": history}
        atomic_write(path, text_writer(json.dumps(data, indent=2) + "\n"))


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


def summary_complete(summary: dict | None, total_timesteps: int) -> bool:
    """Whether a run's train_summary.json (``summary``; None: absent) says it trained
    ``total_timesteps`` and its last segment was not interrupted."""
    return summary is not None and int(summary.get("num_timesteps", 0)) >= total_timesteps \
        and not (summary.get("segments") or [{}])[-1].get("interrupted", False)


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


def stats_path(model_path: Path) -> Path:
    """Where the VecNormalize statistics saved with a model zip lie: model_N_steps.zip ->
    model_vecnormalize_N_steps.pkl, final_model.zip -> final_vecnormalize.pkl, any other
    zip (best/best_model.zip, an exported model) -> vecnormalize.pkl beside it."""
    model_path = Path(model_path)
    m = CKPT_RE.fullmatch(model_path.name)
    if m:
        return model_path.with_name(f"model_vecnormalize_{m.group(1)}_steps.pkl")
    if model_path.name == "final_model.zip":
        return model_path.with_name("final_vecnormalize.pkl")
    return model_path.with_name("vecnormalize.pkl")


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
            found.append((n, 1, p, stats_path(p)))
    final = run / "final_model.zip"
    if final.exists():
        n = _zip_timesteps(final)
        if n is not None:
            found.append((n, 0, final, stats_path(final)))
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


def load_model(path: Path, env: Any = None, device: str = "cpu", **hyperparameters: Any) -> Any:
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


def load_vecnormalize(path: Path, venv: Any) -> Any:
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


def read_run_config(run: Path, overrides: list[str] | None = None) -> TrainConfig:
    """The config.yaml of a run directory (with ``--set`` style ``overrides``); TrainError
    when ``run`` holds none."""
    path = Path(run) / CONFIG_FILE
    if not path.is_file():
        raise TrainError(f"{run} is not a training run directory: {path} does not exist")
    return load_config(path, overrides)


def save_checkpoint(model: Any, run: Path, reraise: bool = True) -> Path:
    """checkpoints/model_<N>_steps.zip with its VecNormalize statistics, atomically (the
    statistics first, the zip last); signals held until both are written."""
    n = model.num_timesteps
    d = Path(run) / "checkpoints"
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"model_{n}_steps.zip"
    with signals_held(reraise):
        save_pair(model, p, d / f"model_vecnormalize_{n}_steps.pkl")
    return p


def update_summary(run: Path, model: Any, wall: float, steps: int, interrupted: bool
                   ) -> dict:
    """Append a training segment (its timesteps, wall time, frames per second, whether it
    was interrupted) to train_summary.json, atomically; returns the new summary."""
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
    atomic_write(path, text_writer(json.dumps(old, indent=2) + "\n"))
    return old
