"""One trial of a sweep: training (or continuing) it in its run directory with a
reporter of every periodic evaluation (to Tune, and to ``sweep_evals.csv``), its row of
the merged table (``sweep_result.json``), and which trials of a sweep directory are
finished and which are still to run (:func:`plan`, also for ``--resume``)."""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.sweep.checks import SweepError, _fmt, build_config
from agents.rl.sweep.spec import EVALS_FILE, RESULT_FILE, TRIAL_FILE, Sweep, _row_metric

__all__ = ["SWEEP_FILES", "existing_trials", "plan", "run_trial", "trial_done",
           "trial_trained"]


def _nanmax(xs: Iterable[float | None]) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return max(xs) if xs else float("nan")


def _eval_callback_class() -> type:
    """The SB3 callback class reporting each periodic evaluation (SB3 imported here)."""
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class EvalReporter(BaseCallback):
        """Reports every periodic evaluation of train()'s evaluation callback: its mean
        episode reward and its mean rod speed along the task direction (``last_speed_mm_s``
        of :class:`agents.rl.callbacks.SpeedEvalCallback`; NaN when the env reports no
        speed). Runs after it (train() appends extra callbacks at the end)."""

        def __init__(self, run: Path, report: Callable[[dict], Any],
                     extra: dict | None = None):
            super().__init__()
            self.run = Path(run)
            self.report = report
            self.extra = dict(extra or {})
            self._eval = None
            self.rows = _read_evals(self.run)

        def _on_training_start(self) -> None:
            self._eval = _find(self.locals.get("callback"), EvalCallback)

        def _on_step(self) -> bool:
            ev = self._eval
            if ev is None or ev.eval_freq <= 0 or ev.n_calls % ev.eval_freq != 0:
                return True
            v = getattr(ev, "last_speed_mm_s", None)
            row = {"timesteps": int(self.num_timesteps),
                   "eval_reward": float(ev.last_mean_reward),
                   "eval_speed_mm_s": float("nan") if v is None else float(v),
                   "time": round(time.time(), 2)}
            self.rows.append(row)
            _append_eval(self.run, row)
            self.report(self.metrics())
            return True

        def metrics(self) -> dict:
            last = self.rows[-1] if self.rows else {}
            return {**self.extra,
                    "timesteps": int(last.get("timesteps", self.num_timesteps)),
                    "evaluations": len(self.rows),
                    "eval_speed_mm_s": last.get("eval_speed_mm_s", float("nan")),
                    "eval_reward": last.get("eval_reward", float("nan")),
                    "best_eval_speed_mm_s": _nanmax(r["eval_speed_mm_s"] for r in self.rows),
                    "best_eval_reward": _nanmax(r["eval_reward"] for r in self.rows)}

    return EvalReporter


def _find(cb: Any, cls: type) -> Any:
    if cb is None:
        return None
    if isinstance(cb, cls):
        return cb
    for c in getattr(cb, "callbacks", ()) or ():
        f = _find(c, cls)
        if f is not None:
            return f
    return None


def _read_evals(run: Path) -> list[dict]:
    p = Path(run) / EVALS_FILE
    if not p.is_file():
        return []
    with open(p) as f:
        return [{"timesteps": int(r["timesteps"]), "eval_reward": float(r["eval_reward"]),
                 "eval_speed_mm_s": float(r["eval_speed_mm_s"]), "time": float(r["time"])}
                for r in csv.DictReader(f)]


def _append_eval(run: Path, row: dict) -> None:
    p = Path(run) / EVALS_FILE
    new = not p.exists()
    with open(p, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def _trim_evals(run: Path, upto: int) -> None:
    """Drop the evaluations after timestep ``upto`` (those of a segment that was killed
    after its last checkpoint: the resumed run redoes them)."""
    rows = [r for r in _read_evals(run) if r["timesteps"] <= upto]
    p = Path(run) / EVALS_FILE
    if p.exists():
        p.unlink()
    for r in rows:
        _append_eval(run, r)


SWEEP_FILES = (TRIAL_FILE, EVALS_FILE, RESULT_FILE)


def _set_aside(run: Path, log: Callable[..., Any] = print) -> None:
    """A trial stopped before its first checkpoint restarts from scratch: the files of
    that attempt go to ``aborted-<k>/`` in its run directory (train() refuses to start a
    fresh run over them)."""
    left = [p for p in run.iterdir() if p.name not in SWEEP_FILES
            and not p.name.startswith("aborted-") and not p.name.endswith(".tmp")]
    if not left:
        return
    k = 1
    while (run / f"aborted-{k}").exists():
        k += 1
    dest = run / f"aborted-{k}"
    dest.mkdir()
    for p in left:
        p.rename(dest / p.name)
    log(f"{run.name}: no checkpoint to continue from; restarting (earlier files in {dest})")


def _summary(run: Path) -> dict | None:
    p = Path(run) / "train_summary.json"
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def trial_trained(run: Path) -> bool:
    """Whether the run trained its full timesteps (train_summary.json vs config.yaml), its
    low-load policy too when it has one."""
    from agents.rl.checkpoints import summary_complete
    from agents.rl.low_load import low_load_trained
    from agents.rl.train import read_run_config

    s = _summary(run)
    if s is None:
        return False
    try:
        cfg = read_run_config(run)
    except Exception:
        return False
    return summary_complete(s, cfg.total_timesteps) and low_load_trained(run, cfg)


def trial_done(run: Path) -> bool:
    """Trained its full timesteps, and its result row written."""
    p = Path(run) / RESULT_FILE
    if not trial_trained(run) or not p.is_file():
        return False
    try:
        res = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return res.get("status") == "finished"


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_jsonable) + "\n")
    tmp.replace(path)


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(type(x).__name__)


def run_trial(trial: dict, sweep_dir: str | Path,
              report: Callable[[dict], Any] | None = None, node_id: str | None = None,
              log: Callable[..., Any] = print) -> dict:
    """Train (or continue) one trial in ``sweep_dir/<name>``; returns its row of the
    merged table (also written to ``sweep_result.json``). ``report(metrics)`` is called
    at every periodic evaluation and once at the end."""
    from agents.rl.train import latest_checkpoint, read_run_config, train_staged

    report = report or (lambda m: None)
    name = trial["name"]
    run = Path(sweep_dir) / name
    run.mkdir(parents=True, exist_ok=True)
    tf = run / TRIAL_FILE
    if tf.is_file():
        old = json.loads(tf.read_text())
        if old.get("overrides") != _plain(trial["overrides"]) or \
                Path(old.get("config", "")).name != Path(trial["config"]).name:
            raise SweepError(f"{run} holds a trial with other overrides ({old.get('overrides')})"
                             "; the sweep file changed: sweep into another directory")
    else:
        _write_json(tf, _plain(trial))
    resume = (run / "config.yaml").is_file() and latest_checkpoint(run) is not None
    if not resume:
        _set_aside(run, log)
    if resume:
        cfg = read_run_config(run)
    else:
        # the config as the driver read it: the file need not exist on this node
        cfg = build_config(trial["config"], trial["overrides"], f"trial {name}",
                           data=trial.get("config_data"))
    _trim_evals(run, latest_checkpoint(run)[2] if resume else 0)
    extra = {"trial": name, "node_id": node_id or ""}
    rep = _eval_callback_class()(run, report, extra)
    if not trial_trained(run):
        log(f"{name}: {'resuming' if resume else 'training'} -> {run}")
        train_staged(cfg, run, resume=resume, log=log, extra_callbacks=[rep])
    else:
        log(f"{name}: already trained")
    summary = _summary(run) or {}
    metrics = rep.metrics()
    row = {"trial": name, "status": "finished", "config": Path(trial["config"]).stem,
           "seed": cfg.seed,
           "overrides": "; ".join(f"{k}={_fmt(v)}" for k, v in trial["overrides"].items()),
           "params": _plain(trial.get("params", {})),
           "timesteps": int(summary.get("num_timesteps", 0)),
           "wall_s": summary.get("wall_s"), "evaluations": metrics["evaluations"],
           "final_eval_speed_mm_s": metrics["eval_speed_mm_s"],
           "best_eval_speed_mm_s": metrics["best_eval_speed_mm_s"],
           "final_eval_reward": metrics["eval_reward"],
           "best_eval_reward": metrics["best_eval_reward"],
           "node_id": node_id or "", "run_dir": str(run),
           "direction": cfg.env_kwargs().get("direction", "lift")}
    _write_json(run / RESULT_FILE, row)
    report({**metrics, "finished": True, "row_json": json.dumps(row, default=_jsonable)})
    return row


def _plain(x: Any) -> Any:
    return json.loads(json.dumps(x, default=_jsonable))


def existing_trials(sweep_dir: Path) -> list[dict]:
    """The trials (sweep_trial.json) in a sweep directory, oldest first."""
    out = []
    for p in sorted(Path(sweep_dir).glob(f"*/{TRIAL_FILE}"), key=lambda p: p.stat().st_mtime):
        try:
            out.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    return out


def plan(sw: Sweep, resume: bool) -> dict:
    """What a run of the sweep does: ``todo`` (fixed trials to run or continue), ``done``
    (trial names not rerun) and, for a search, ``samples`` (new draws) and the finished
    trials' params and metric values (``evaluated``)."""
    sweep_dir = sw.out
    have = {t["name"]: t for t in existing_trials(sweep_dir)} if sweep_dir.is_dir() else {}
    if have and not resume:
        raise SweepError(f"{sweep_dir} already holds a sweep; continue it with --resume or "
                         "give another --out")
    done = [n for n in have if trial_done(sweep_dir / n)]
    if sw.grid is not None:
        todo = [t.to_dict() for t in sw.trials if t.name not in done]
        return {"todo": todo, "done": [t.name for t in sw.trials if t.name in done],
                "samples": 0, "evaluated": []}
    todo = [t for n, t in have.items() if n not in done]
    evaluated = []
    for n in done:
        res = json.loads((sweep_dir / n / RESULT_FILE).read_text())
        m = res.get(_row_metric(sw.metric))
        if m is not None and math.isfinite(m):
            evaluated.append((have[n].get("params", {}), m))
    samples = max(0, sw.search["num_samples"] - len(have))
    return {"todo": todo, "done": done, "samples": samples, "evaluated": evaluated}
