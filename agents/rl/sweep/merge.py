"""The merged result of a sweep: every trial's row (finished, unfinished or failed),
optionally evaluated at fixed loads against the best engineered open-loop drive, written
as ``sweep.csv`` and ``sweep.json`` (rows, column meanings, best trial), the figure
``sweep.png``, and the table printed at the end."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.rl.sweep.checks import _fmt
from agents.rl.sweep.spec import RESULT_FILE, Sweep, _row_metric
from agents.rl.sweep.trials import (
    _nanmax,
    _plain,
    _read_evals,
    _summary,
    _write_json,
    existing_trials,
    trial_done,
)

__all__ = ["COLUMNS", "CSV_FIRST", "EVAL_DIR", "baseline_speeds", "evaluate_run",
           "format_table", "merge", "plot", "write_csv"]

COLUMNS = {
    "trial": "trial name (its run directory under the sweep directory)",
    "status": "finished, unfinished (interrupted, continue with --resume) or error",
    "config": "base training config of the trial",
    "seed": "training seed",
    "overrides": "the trial's config overrides (key=value; fixed 'set' ones included)",
    "timesteps": "timesteps trained (unfinished: of its latest checkpoint)",
    "wall_s": "training wall time, all segments [s]",
    "evaluations": "periodic evaluations done",
    "final_eval_speed_mm_s": "mean rod speed of the last periodic evaluation [mm/s]",
    "best_eval_speed_mm_s": "best mean rod speed of the periodic evaluations [mm/s]",
    "final_eval_reward": "mean episode reward of the last periodic evaluation",
    "best_eval_reward": "best mean episode reward of the periodic evaluations",
    "node_id": "Ray node that trained the trial (last segment)",
    "run_dir": "the trial's run directory",
    "speed_<L>_mm_s": "evaluate: policy speed at load L [N], mean over seeds [mm/s]",
    "baseline_<L>_mm_s": "evaluate with baselines: best engineered drive's speed at L [mm/s]",
    "ratio_<L>": "evaluate with baselines: speed_<L>_mm_s / baseline_<L>_mm_s",
    "mean_speed_mm_s": "evaluate: mean of speed_<L>_mm_s over the loads [mm/s]",
    "mean_ratio": "evaluate with baselines: mean of ratio_<L> over the loads",
    "stall_load_n": "evaluate with stall: true, lifting: the policy's stall load, measured "
                    "at the stall by piezo-eval's stall search [N]",
    "stall_tuned_n": "evaluate with stall: true, lifting: the tuned trapezoid's stall load "
                     "measured in the same way [N]",
}


EVAL_DIR = "sweep_eval"


def evaluate_run(run: Path, ev: dict, log: Callable[..., Any] = print) -> dict:
    """The evaluation columns of a finished trial (cached in ``<run>/sweep_eval/``).

    With ``baselines``: piezo-eval's :func:`agents.evaluation.evaluate.evaluate` on the
    run's model (``ev['model']``) in its training direction, against every open-loop
    baseline (cached by their settings); the ratio at each load is to the fastest of
    them. Without: the policy's rollouts only (:func:`rollout_policy`)."""
    from agents.evaluation.evaluate import resolve_run, rollout_policy
    from agents.rl.train import env_kwargs_of, load_model

    out = Path(run) / EVAL_DIR
    stamp = out / "sweep_evaluate.json"
    key = {**ev, "model_mtime": None}
    pr = resolve_run(run, ev["model"])
    key["model_mtime"] = pr.model_path.stat().st_mtime
    if pr.low_load is not None:  # a new low-load model is a new drive too
        key["low_load_model_mtime"] = pr.low_load.model_path.stat().st_mtime
    if stamp.is_file():
        try:
            old = json.loads(stamp.read_text())
            if old.get("key") == _plain(key):
                return old["columns"]
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    out.mkdir(parents=True, exist_ok=True)
    pr.model = load_model(pr.model_path, device="cpu")
    loads = ev["loads"]
    cols: dict[str, Any] = {}
    if ev["baselines"]:
        from agents.evaluation.evaluate import evaluate
        from agents.openloop import baselines as bl

        direction = env_kwargs_of(pr.cfg).get("direction", "lift")
        budget = bl.Budget.quick() if ev["budget"] == "quick" else bl.Budget()
        log(f"{run.name}: evaluating {pr.model_path.name} against the baselines at loads "
            f"{loads}")
        stall = bool(ev.get("stall")) and direction == "lift"
        res = evaluate([pr], loads, [direction], ev["seeds"], out, budget=budget,
                       log=lambda *a: None, plots=False, stall_search=stall)
        rows = [r for r in res["rows"] if r["direction"] == direction]
        ratios = []
        for x in loads:
            at = [r for r in rows if abs(r["load_n"] - x) < 1e-9]
            sp = next(r["speed_mm_s"] for r in at if r["drive"] == pr.name)
            base = [(r["speed_mm_s"], r["drive"]) for r in at if r["drive"] in bl.BASELINES
                    and r["speed_mm_s"] is not None]
            b, name = max(base) if base else (float("nan"), "")
            k = f"{x:g}"
            cols[f"speed_{k}_mm_s"] = sp
            cols[f"baseline_{k}_mm_s"] = b
            cols[f"baseline_{k}_drive"] = name
            cols[f"ratio_{k}"] = sp / b if b and b > 0 else float("nan")
            ratios.append(cols[f"ratio_{k}"])
        cols["mean_ratio"] = float(np.nanmean(ratios)) if np.isfinite(ratios).any() \
            else float("nan")
        if stall:  # measured at the stall (piezo-eval's stall search)
            summ = res["summary"]["lift"]
            cols["stall_load_n"] = summ[pr.name]["stall_load_n"]
            cols["stall_tuned_n"] = summ["tuned"]["stall_load_n"]
    else:
        for x in loads:
            cols[f"speed_{x:g}_mm_s"] = float(rollout_policy(pr, x, ev["seeds"])
                                              ["speeds"].mean())
    cols["mean_speed_mm_s"] = float(np.mean([cols[f"speed_{x:g}_mm_s"] for x in loads]))
    _write_json(stamp, {"key": _plain(key), "columns": cols})
    return cols


def _trial_row(sweep_dir: Path, t: dict) -> dict:
    run = sweep_dir / t["name"]
    p = run / RESULT_FILE
    if p.is_file() and trial_done(run):
        return json.loads(p.read_text())
    from agents.rl.train import latest_checkpoint

    s = _summary(run) or {}
    evals = _read_evals(run)
    last = evals[-1] if evals else {}
    seed = t["overrides"].get("seed")
    steps = int(s.get("num_timesteps", 0))
    try:
        if seed is None and (run / "config.yaml").is_file():
            seed = yaml.safe_load((run / "config.yaml").read_text()).get("seed")
        ck = latest_checkpoint(run) if run.is_dir() else None
        steps = max(steps, ck[2] if ck else 0)
    except Exception:  # an unreadable run: the row says what is known
        pass
    return {"trial": t["name"], "status": "unfinished", "config": Path(t["config"]).stem,
            "seed": seed,
            "overrides": "; ".join(f"{k}={_fmt(v)}" for k, v in t["overrides"].items()),
            "params": t.get("params", {}), "timesteps": steps,
            "wall_s": s.get("wall_s"), "evaluations": len(evals),
            "final_eval_speed_mm_s": last.get("eval_speed_mm_s", float("nan")),
            "best_eval_speed_mm_s": _nanmax(r["eval_speed_mm_s"] for r in evals),
            "final_eval_reward": last.get("eval_reward", float("nan")),
            "best_eval_reward": _nanmax(r["eval_reward"] for r in evals),
            "node_id": "", "run_dir": str(run)}


def baseline_speeds(run: Path, loads: Sequence[float], budget: str = "default",
                    log: Callable[..., Any] = print) -> dict:
    """Best engineered open-loop drive's speed per load for the run's env (the baselines
    of piezo-eval, cached): {'<load>': (speed mm/s, drive name)}."""
    from piezo_env.task import PiezoLegsConfig

    from agents.openloop import baselines as bl
    from agents.rl.train import env_kwargs_of, read_run_config

    cfg = read_run_config(run)
    kw = env_kwargs_of(cfg)
    kw.update(randomize=False)
    kw.pop("load", None)
    ec = PiezoLegsConfig.from_kwargs(**kw)
    s = bl.SweepSettings(
        loads=tuple(loads), direction=ec.direction, load_range=tuple(ec.load_range),
        limits=ec.limits, duration=ec.episode_duration,
        waveform_samples=ec.waveform_samples, friction=ec.friction,
        dt=ec.dt if ec.action_mode != "waveform" else bl.DEFAULT_DT,
        budget=bl.Budget.quick() if budget == "quick" else bl.Budget())
    sweep = bl.baseline_sweep(ec.motor_params, s, log=log)
    out = {}
    for i, x in enumerate(loads):
        best = max(((sweep["baselines"][n][i]["speed_mm_s"], n) for n in bl.BASELINES),
                   key=lambda t: t[0])
        out[f"{x:g}"] = best
    return out


def merge(sw: Sweep, errors: dict | None = None, log: Callable[..., Any] = print) -> dict:
    """Collect every trial of the sweep directory (evaluated when the sweep asks for it)
    into sweep.csv, sweep.json and sweep.png."""
    sweep_dir = sw.out
    trials = {t["name"]: t for t in existing_trials(sweep_dir)}
    order = [t.name for t in sw.trials] if sw.grid is not None else list(trials)
    rows = [_trial_row(sweep_dir, trials[n]) for n in order if n in trials]
    for n in order:
        if n not in trials:
            t = next(t for t in sw.trials if t.name == n)
            rows.append({"trial": n, "status": "unfinished", "config": Path(t.config).stem,
                         "seed": t.overrides.get("seed"),
                         "overrides": "; ".join(f"{k}={_fmt(v)}"
                                                for k, v in t.overrides.items()),
                         "params": t.params, "timesteps": 0,
                         "run_dir": str(sweep_dir / n)})
    for r in rows:
        if r["status"] != "finished" and r["trial"] in (errors or {}):
            r["status"] = "error"
            r["error"] = errors[r["trial"]]
    ev = sw.evaluate
    if ev:
        for r in rows:
            if r.get("status") != "finished":
                continue
            e = evaluate_run(Path(r["run_dir"]), ev, log=log)
            r.update(e)
    for r in rows:
        for k, v in dict(r.get("params") or {}).items():
            r.setdefault(k, v)
    metric = _row_metric(sw.metric)
    fin = [r for r in rows if r.get("status") == "finished"
           and r.get(metric) is not None and math.isfinite(r[metric])]
    best = None
    if fin:
        best = (max if sw.mode == "max" else min)(fin, key=lambda r: r[metric])["trial"]
    result = {"sweep": str(sw.path.resolve()) if sw.path else None, "out": str(sweep_dir),
              "kind": "grid" if sw.grid is not None else "search",
              "metric": sw.metric, "mode": sw.mode, "best_trial": best,
              "trials": len(rows),
              "finished": sum(r.get("status") == "finished" for r in rows),
              "columns": COLUMNS, "rows": [_clean(r) for r in rows]}
    write_csv(sweep_dir / "sweep.csv", rows)
    _write_json(sweep_dir / "sweep.json", result)
    try:
        result["figure"] = str(plot(sweep_dir / "sweep.png", rows, sw.metric, sweep_dir))
    except Exception as e:  # the table matters more than the figure
        log(f"sweep.png not written: {type(e).__name__}: {e}")
    return result


def _clean(r: dict) -> dict:
    out = {}
    for k, v in r.items():
        if k in ("row_json",):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


CSV_FIRST = ["trial", "status", "config", "seed", "overrides", "timesteps", "wall_s",
             "evaluations", "final_eval_speed_mm_s", "best_eval_speed_mm_s",
             "final_eval_reward", "best_eval_reward"]


def write_csv(path: Path, rows: list[dict]) -> None:
    """sweep.csv: the CSV_FIRST columns, then the others (evaluation, swept keys), then
    node_id and run_dir."""
    skip = {"params", "speeds_mm_s", "evaluate", "direction"}
    cols = list(CSV_FIRST)
    for r in rows:
        for k in r:
            if k not in cols and k not in skip and k not in ("node_id", "run_dir"):
                cols.append(k)
    cols += ["node_id", "run_dir"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def plot(path: Path, rows: list[dict], metric: str, sweep_dir: Path) -> Path:
    """sweep.png: the metric per trial (bars; hatched: unfinished), each trial's
    evaluation speed against timesteps and, when evaluated, its speed against the load
    with the best engineered drive's (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key = _row_metric(metric)
    loads = sorted({float(k[6:-5]) for r in rows for k in r
                    if k.startswith("speed_") and k.endswith("_mm_s") and k[6:-5] != "std"})
    fig, axes = plt.subplots(1, 3 if loads else 2, figsize=(17 if loads else 12, 4.5))
    a1, a2 = axes[0], axes[1]
    names = [r["trial"] for r in rows]
    vals = [r.get(key) if r.get(key) is not None else float("nan") for r in rows]
    bars = a1.bar(range(len(rows)), np.nan_to_num(np.asarray(vals, float)), color="C0")
    for b, r in zip(bars, rows, strict=True):
        if r.get("status") != "finished":
            b.set_hatch("//")
            b.set_alpha(0.5)
    a1.set_xticks(range(len(rows)), names, rotation=60, ha="right", fontsize=7)
    a1.set_ylabel(key.replace("_mm_s", " [mm/s]"))
    a1.set_title(f"{key} per trial")
    for r in rows:
        ev = _read_evals(sweep_dir / r["trial"])
        if ev:
            a2.plot([e["timesteps"] for e in ev], [e["eval_speed_mm_s"] for e in ev],
                    marker="o", ms=3, label=r["trial"])
    a2.set_xlabel("timesteps")
    a2.set_ylabel("evaluation speed [mm/s]")
    a2.set_title("periodic evaluations")
    if len(rows) <= 12:
        a2.legend(fontsize=7)
    if loads:
        a3 = axes[2]
        for r in rows:
            ys = [r.get(f"speed_{x:g}_mm_s") for x in loads]
            if any(y is not None for y in ys):
                a3.plot(loads, [np.nan if y is None else y for y in ys], marker="o", ms=3,
                        label=r["trial"])
        base = next((r for r in rows if r.get(f"baseline_{loads[0]:g}_mm_s") is not None),
                    None)
        if base is not None:
            a3.plot(loads, [base.get(f"baseline_{x:g}_mm_s", np.nan) for x in loads], "k--",
                    label="best engineered drive")
        a3.set_xlabel("load L0 [N]")
        a3.set_ylabel("speed [mm/s]")
        a3.set_title("evaluation at fixed loads")
        if len(rows) <= 12:
            a3.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_table(result: dict) -> str:
    """The merged result as a text table (printed at the end of a sweep)."""
    cols = ["trial", "status", "timesteps", "best_eval_speed_mm_s", "final_eval_speed_mm_s"]
    if any("mean_ratio" in r for r in result["rows"]):
        cols += ["mean_speed_mm_s", "mean_ratio"]
    elif any("mean_speed_mm_s" in r for r in result["rows"]):
        cols += ["mean_speed_mm_s"]

    def f(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)

    table = [cols] + [[f(r.get(c)) for c in cols] for r in result["rows"]]
    w = [max(len(row[i]) for row in table) for i in range(len(cols))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(row)) for row in table]
    if result.get("best_trial"):
        lines.append(f"best ({result['mode']} {result['metric']}): {result['best_trial']}")
    return "\n".join(lines)
