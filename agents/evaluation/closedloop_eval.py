"""piezo-eval for the closed-loop tasks: learned policies against the PMD-style baselines.

    piezo-eval RUN_DIR [RUN_DIR ...] [--out DIR] [--model best|final|latest]
               [--loads 0,2,4,6] [--direction lift|lower|both] [--no-plots]
               [--replicas K] [--dither D]

When the runs were trained on ``PiezoLegsPosition-v0`` (task ``position``) or
``PiezoLegsSpeed-v0`` (task ``tracking``), piezo-eval hands over to this module. Every
controller runs the SAME fixed held-out set (:func:`agents.closedloop.evaluate.held_out_cases`)
through the same batched code path (:func:`agents.closedloop.evaluate.run_cases`), one
episode per case on the nominal motor (domain randomisation off):

* each learned policy, deterministic, with the VecNormalize statistics it was trained with
  (the run's model: ``--model best`` by default);
* the tuned PMD baseline of the task (``pmd``: :class:`~agents.closedloop.PMDController`
  or :class:`~agents.closedloop.PMDSpeedController` with the gains in
  ``configs/closedloop/``);
* the task's other baselines in :data:`agents.closedloop.BASELINES` whose observation
  entries the runs' env has (position: ``jog``, ``above`` when the load is observed).

Position set: moves of 1, 10, 100 and 200 um, lifting (+) and lowering (-), under 0, 2, 4
and 6 N (``--loads`` replaces the loads, ``--direction`` keeps one direction). Tracking
set: profiles A and B under the same loads, the load stepping to 6 N - L at 60 % of the
episode (to 0 N above 6 N). The baselines run on the env of the task's first run (its env
keywords, load and randomisation aside), so a run's encoder noise or latency applies to
them too. ``--seeds`` does not apply (each case is one deterministic episode); instead
``--replicas K`` runs every case K times, replica 0 as it is and replicas 1 .. K-1 with
every action dithered by +/- ``--dither`` (default 1e-6 action units;
:mod:`agents.closedloop.replicas`), and pools the summaries over the replicas: under
stick-slip one deterministic episode per case is one draw of what a controller does there.

Writes to ``--out``: ``results.csv`` (one row per controller and case, the columns of
:data:`COLUMNS`), ``results.json`` (the rows, the column meanings, the summary per
controller, the per-load summaries and the ratios learned / baseline) and the figures
``step_response_<case>.png`` (rod position and log10 |error| against time, baselines and
learned policies on the same axes, a few representative moves) and
``speed_tracking_<case>.png`` (reference, baseline and learned speed estimates); prints the
summary table. The summaries and their tables are in
:mod:`agents.evaluation.closedloop_summary`.
"""

from __future__ import annotations

import csv
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.closedloop import case_sets
from agents.closedloop.baselines import labels as baseline_labels
from agents.closedloop.case_sets import CASE_SETS
from agents.closedloop.evaluate import (
    HELD_OUT_MOVES,
    HELD_OUT_PROFILES,
    POSITION_METRICS,
    TRACKING_METRICS,
    observation_names,
    summarize,
)
from agents.closedloop.replicas import DEFAULT_DITHER, check_replicas, run_replicas
from agents.evaluation.closedloop_summary import format_summary, ratios_of, summary_of
from agents.evaluation.policy import EvalError, PolicyRun, deterministic_rows
from agents.evaluation.tables import json_value
from agents.rl import resolve

__all__ = [
    "CLOSED_LOOP_TASKS",
    "COLUMNS",
    "BASELINE_LABELS",
    "closed_loop_task",
    "is_closed_loop",
    "CASE_SETS",
    "cases_for",
    "learned_policy",
    "summary_of",
    "ratios_of",
    "format_summary",
    "evaluate",
]

CLOSED_LOOP_TASKS = {"PiezoLegsPosition-v0": "position", "PiezoLegsSpeed-v0": "tracking"}
"""The closed-loop env ids and their task."""

BASELINE_LABELS = {task: baseline_labels(task) for task in ("position", "tracking")}
"""The baselines of each task (:data:`agents.closedloop.baselines.BASELINES`): controller
name -> label."""

COLUMNS = {
    "controller": "'ppo' (or 'ppo:<run>' for several runs), or a baseline: 'pmd' (the tuned "
                  "PMD loop), 'jog' (jog + microstep), 'above' (FromAbove: hover above, "
                  "stop, climb)",
    "label": "readable controller name",
    "task": "'position' or 'tracking'",
    "case": "the held-out case, e.g. 'lift 200 um, 6 N' or 'A, 2 N'",
    "replica": "0: the controller's own actions; 1 .. K-1 (--replicas K): every action "
               "dithered uniformly by +/- the dither",
    "direction": "position: 'lift' (a positive move, the weight goes up) or 'lower'",
    "move_m": "position: the target displacement d [m] (> 0 lifts)",
    "load_n": "hanging weight at the start [N]",
    "profile": "tracking: the reference profile (A, B)",
    "load_to_n": "tracking: the weight after the load step [N]",
    "settle_time_s": "position: start of the run of samples inside +/- tolerance that lasts "
                     "to the episode's end [s]; inf when not inside at the end",
    "overshoot_m": "position: largest excursion past the target in the move's direction [m]",
    "final_error_m": "position: |d - x| at the episode's end [m]",
    "hold_rms_error_m": "position: RMS error from the settle time on [m]; inf if not settled",
    "settled": "position: a finite settle time and the final error within the tolerance",
    "in_band_last_quarter": "position: fraction of the episode's last quarter spent within "
                            "the tolerance",
    "rms_error_after_change_mps": "tracking: RMS speed error over the window after each "
                                  "reference change and load step, mean over changes [m/s]",
    "velocity_ripple_mps": "tracking: pooled std of the speed estimate within "
                           "constant-reference stretches [m/s]",
    "electrical_energy_j": "electrical energy over the episode [J]",
    "terminated": "the rod left its travel (episode ended early)",
}
"""Every column of results.csv and the rows of results.json, with its meaning."""

_POSITION_COLUMNS = ("controller", "label", "task", "case", "replica", "direction", "move_m",
                     "load_n", *POSITION_METRICS, "settled", "in_band_last_quarter", "terminated")
_TRACKING_COLUMNS = ("controller", "label", "task", "case", "replica", "profile", "load_n",
                     "load_to_n", *TRACKING_METRICS, "terminated")


# --------------------------------------------------------------------------- runs


def closed_loop_task(cfg) -> str | None:
    """The closed-loop task of a training config ('position', 'tracking'), or None."""
    return CLOSED_LOOP_TASKS.get(getattr(cfg, "env_id", None))


def is_closed_loop(runs: Sequence[PolicyRun]) -> bool:
    """True when the runs are closed-loop runs (every one of them); EvalError for a mix of
    closed-loop runs and runs of the top-speed task."""
    tasks = [closed_loop_task(p.cfg) for p in runs]
    if not any(tasks):
        return False
    if not all(tasks):
        odd = [p.name for p, t in zip(runs, tasks, strict=True) if t is None]
        raise EvalError("the runs mix closed-loop tasks (PiezoLegsPosition-v0, "
                        f"PiezoLegsSpeed-v0) with the top-speed task ({', '.join(odd)}): "
                        "evaluate them in separate piezo-eval calls")
    return True


def _env_kwargs(pr: PolicyRun) -> dict:
    """The run's env keywords for the evaluation: its own env, the nominal motor (no
    randomisation), no fixed load (each case sets its load)."""
    return resolve.env_kwargs(pr.cfg, randomize=False, load=None)


def learned_policy(pr: PolicyRun):
    """obs (N, D) -> deterministic actions (N, 1) of the run's model, with its VecNormalize
    statistics applied to the observations (EvalError when the run normalised its
    observations and the statistics are missing). A residual run gives its
    :class:`~agents.closedloop.residual.Residual` (the baseline plus the model's
    corrections), which the evaluation binds to its env like any controller."""
    from agents.rl.checkpoints import load_model, load_vecnormalize
    from piezo_env.sb3 import make_sb3_vec_env

    if pr.cfg.torch_threads > 0:  # as in training: a small net gains nothing from more
        import torch

        torch.set_num_threads(pr.cfg.torch_threads)
    if pr.model is None:
        pr.model = load_model(pr.model_path, device="cpu")
    model = pr.model
    norm = None
    if pr.norm_path is not None:
        probe = make_sb3_vec_env(1, seed=0, info_keys=(), **_env_kwargs(pr))
        try:
            norm = load_vecnormalize(pr.norm_path, probe)
        finally:
            probe.close()
    elif pr.cfg.normalize.obs:
        raise EvalError(f"{pr.model_path}: the VecNormalize statistics the policy needs are "
                        "missing")

    row_actions = deterministic_rows(model)

    def act(obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, np.float32)
        if norm is not None and norm.norm_obs:
            o = norm.normalize_obs(o)
        # one row at a time: the network's batched forward pass rounds differently for
        # another batch size, and under stick-slip a case's closed loop can turn that into
        # a different episode; row by row, a case's result does not depend on the cases
        # evaluated beside it
        return row_actions(o)

    from agents.rl.residual_env import residual_of

    residual = residual_of(pr.cfg, act)  # a residual run: its corrections on its baseline
    return act if residual is None else residual


# --------------------------------------------------------------------------- cases


def _check_case_set(case_set: str) -> None:
    if case_set not in CASE_SETS:
        raise EvalError(f"--cases {case_set!r}: expected one of {', '.join(CASE_SETS)}")


def cases_for(task: str, loads: Sequence[float] | None = None,
              directions: Sequence[str] = ("lift", "lower"), case_set: str = "held-out"
              ) -> list:
    """The cases of ``task`` in ``case_set`` (:data:`CASE_SETS`: 'held-out', the fixed
    held-out sets the results are reported on; 'validation', a larger drawn set in their
    design on which to choose between models and settings; 'tuning', the PMD loops'
    tuning cases; :mod:`agents.closedloop.case_sets`); ``loads`` replaces the set's loads,
    and ``directions`` keeps the position moves of those directions."""
    _check_case_set(case_set)
    return case_sets.cases_for(task, loads, directions, case_set)


# --------------------------------------------------------------------------- summary


# --------------------------------------------------------------------------- figures


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def representative_cases(task: str, cases: Sequence) -> list[int]:
    """Indices of a few representative cases: position: the largest lift and the largest
    lowering under the heaviest load, a 10 um lift under a middle load and the smallest
    lift unloaded (the nearest present); tracking: profile A under the lightest load and
    profile B under the heaviest."""
    if not cases:
        return []
    loads = sorted({c.load for c in cases})
    lo, hi, mid = loads[0], loads[-1], loads[len(loads) // 2]
    if task == "position":
        want = [(max(HELD_OUT_MOVES), hi), (-max(HELD_OUT_MOVES), hi), (10e-6, mid),
                (min(HELD_OUT_MOVES), lo)]

        def dist(c, m, ld):
            return (abs(math.log10(abs(c.move)) - math.log10(abs(m))) + 10 * (
                np.sign(c.move) != np.sign(m)) + abs(c.load - ld))

        idx = [min(range(len(cases)), key=lambda i, m=m, ld=ld: dist(cases[i], m, ld))
               for m, ld in want]
    else:
        names = [nm for _, _, nm in HELD_OUT_PROFILES]
        want = [(names[0], lo), (names[-1], hi)]
        idx = [min(range(len(cases)), key=lambda i, nm=nm, ld=ld: (
            cases[i].name != nm, abs(cases[i].load - ld))) for nm, ld in want]
    return list(dict.fromkeys(idx))


def _figures(out: Path, task: str, results: dict, tolerance: float | None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from agents.closedloop.plots import plot_speed_tracking, plot_step_response

    first = next(iter(results.values()))
    paths = []
    for i in representative_cases(task, first.cases):
        c = first.cases[i]
        if task == "position":
            p = out / f"step_response_{_slug(c.label)}.png"
            fig = plot_step_response(results, case=i, tolerance=tolerance or 1e-8, path=p)
        else:
            p = out / f"speed_tracking_{_slug(c.label)}.png"
            fig = plot_speed_tracking(results, case=i, path=p)
        plt.close(fig)
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- evaluation


def _row(name: str, label: str, task: str, row: dict) -> dict:
    return {"controller": name, "label": label, "task": task, **row}


def _write_csv(path: Path, rows: list[dict]) -> None:
    tasks = {r["task"] for r in rows}
    cols = list(_POSITION_COLUMNS if tasks == {"position"} else _TRACKING_COLUMNS
                if tasks == {"tracking"} else dict.fromkeys(_POSITION_COLUMNS
                                                            + _TRACKING_COLUMNS))
    with Path(path).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    return json_value(x)


def _evaluate_task(task: str, runs: list[PolicyRun], policies: dict, loads, directions,
                   plots: bool, out: Path, log: Callable[..., Any], replicas: int = 1,
                   dither: float = DEFAULT_DITHER, case_set: str = "held-out"
                   ) -> tuple[list[dict], dict, list[Path]]:
    from agents.closedloop.tuning import baseline

    env_id = runs[0].cfg.env_id
    cases = cases_for(task, loads, directions, case_set)
    if not cases:
        raise EvalError(f"{task}: no {case_set} cases left for the directions {directions}")
    base_kw = _env_kwargs(runs[0])
    record = plots
    results: dict = {}
    labels: dict[str, str] = {}
    t0 = time.time()
    names = observation_names(env_id, base_kw)
    for b, label in BASELINE_LABELS[task].items():
        controller = baseline(task, b)
        if not controller.reads(names):
            log(f"{task}: baseline {b} skipped (the runs do not observe what it reads)")
            continue
        results[b] = run_replicas(controller, env_id, cases, replicas, dither,
                                  env_kwargs=base_kw, record=record)
        labels[b] = label
    reps = f" x {replicas} replicas" if replicas > 1 else ""
    log(f"{task}: baselines {', '.join(BASELINE_LABELS[task])} on {len(cases)} cases{reps} "
        f"({time.time() - t0:.0f} s)")
    learned = []
    for pr in runs:
        t0 = time.time()
        kw = _env_kwargs(pr)
        results[pr.name] = run_replicas(policies[pr.name], pr.cfg.env_id, cases, replicas,
                                        dither, env_kwargs=kw, record=record)
        labels[pr.name] = f"PPO ({pr.run.name})"
        learned.append(pr.name)
        log(f"{task}: {pr.name} ({pr.model_path}) on {len(cases)} cases{reps} "
            f"({time.time() - t0:.0f} s)")
    rows = [_row(name, labels[name], task, r) for name, res in results.items()
            for r in res.rows]
    summary = {name: summary_of(res.rows, task) for name, res in results.items()}
    if len(learned) > 1:
        pooled = [r for name in learned for r in results[name].rows]
        summary["ppo:all"] = summary_of(pooled, task)
        learned_keys = [*learned, "ppo:all"]
    else:
        learned_keys = learned
    by = ("direction", "load_n") if task == "position" else ("load_n",)
    per_load = {name: summarize(res.rows, by=by) for name, res in results.items()}
    baselines = [b for b in BASELINE_LABELS[task] if b in results]
    tol = (base_kw.get("task_options") or {}).get("tolerance")
    if task == "position" and tol is None:
        from piezo_env.tasks.position import PositionOptions

        tol = PositionOptions().tolerance
    figures = _figures(out, task, {labels[k]: v for k, v in results.items()}, tol) \
        if plots else []
    info = {
        "env_id": env_id, "case_set": case_set, "cases": len(cases),
        "case_labels": [c.label for c in cases],
        "replicas": replicas, "dither": dither if replicas > 1 else 0.0,
        "controllers": labels, "learned": learned, "baselines": baselines,
        "baseline_env_kwargs": {k: v for k, v in base_kw.items()},
        "tolerance_m": tol,
        "summary": summary, "by_load": per_load,
        "ratios": ratios_of(summary, task, learned_keys, baselines),
    }
    return rows, info, figures


def evaluate(runs: list[PolicyRun], out: Path, loads: Sequence[float] | None = None,
             directions: Sequence[str] | None = None, plots: bool = True,
             log: Callable[..., Any] = print, replicas: int = 1,
             dither: float = DEFAULT_DITHER, case_set: str = "held-out") -> dict:
    """Evaluate closed-loop runs (position and/or tracking) and the baselines of their
    tasks on the held-out sets (``case_set`` 'tuning': on the tuning cases instead, a
    validation set), each case ``replicas`` times (replica 0 undithered, the others with
    actions dithered by +/- ``dither``); write results.csv, results.json and the figures
    (replica 0) to ``out``; return the results.json content."""
    t0 = time.time()
    if not runs:
        raise EvalError("no closed-loop run to evaluate")
    _check_case_set(case_set)
    try:
        replicas, dither = check_replicas(replicas, dither)
    except ValueError as e:
        raise EvalError(str(e).replace("replicas =", "--replicas").replace(
            "dither =", "--dither")) from None
    is_closed_loop(runs)
    directions = tuple(directions or ("lift", "lower"))
    bad = [d for d in directions if d not in ("lift", "lower")]
    if bad:
        raise EvalError(f"directions {bad}: expected 'lift' and/or 'lower'")
    if loads is not None:
        loads = [float(x) for x in loads]
        if not loads or not all(math.isfinite(x) and 0 <= x <= resolve.LOAD_MAX
                                for x in loads):
            raise EvalError(f"loads {loads}: expected one or more loads in "
                            f"[0, {resolve.LOAD_MAX:g}] N")
    policies = {p.name: learned_policy(p) for p in runs}  # every model loads, or nothing runs
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    tasks: dict[str, dict] = {}
    figures: list[Path] = []
    for task in ("position", "tracking"):
        rs = [p for p in runs if closed_loop_task(p.cfg) == task]
        if not rs:
            continue
        r, info, figs = _evaluate_task(task, rs, policies, loads, directions, plots, out,
                                       log, replicas, dither, case_set)
        rows += r
        tasks[task] = info
        figures += figs
    _write_csv(out / "results.csv", rows)
    result = {
        "runs": [{"name": p.name, "run": str(p.run), "task": closed_loop_task(p.cfg),
                  "model": str(p.model_path),
                  "vecnormalize": str(p.norm_path) if p.norm_path else None} for p in runs],
        "case_set": case_set,
        "loads": list(loads) if loads is not None else list(case_sets.set_loads(case_set)),
        "directions": list(directions),
        "columns": COLUMNS,
        "rows": rows,
        "tasks": tasks,
        "figures": [str(f) for f in figures],
        "seconds": round(time.time() - t0, 1),
    }
    result = _plain(result)
    (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def report(result: dict, out: Path) -> str:
    """The summary tables and the list of files written."""
    files = ["results.csv", "results.json"] + [Path(f).name for f in result["figures"]]
    return (format_summary(result) + f"\n\nwrote {out}/" + ", ".join(files)
            + f" ({result['seconds']:.0f} s)")

