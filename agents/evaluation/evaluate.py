"""piezo-eval: the trained policy against every baseline over a load sweep.

    piezo-eval RUN_DIR [RUN_DIR ...] [--loads 0:7:8] [--direction lift|lower|both]
               [--seeds N] [--out DIR] [--model best|final|latest]

Each policy (deterministic, its VecNormalize statistics applied) runs one episode of its
own env per load and seed, with the load fixed and domain randomisation off (the nominal
motor the baselines run on); a policy is evaluated in the direction it was trained for.
Every baseline (:mod:`agents.openloop.baselines`) runs on the batched physics under the same
driver limits. Speeds are means over the second half of the episode. The learned drive is
exported (``waveform.csv``, :mod:`agents.evaluation.export`) and replayed open loop. A
lifting drive that still lifts at the heaviest load of the sweep has its stall load
measured above it (:mod:`agents.evaluation.stall`; ``--no-stall-search`` extrapolates).

Writes to ``--out`` (default ``RUN_DIR/eval``, or ``runs/eval`` without a run):
``results.csv``, ``results.json`` (rows, column meanings, per-drive summary),
``waveform.csv`` (one steady cycle per load of the policy; ``waveform_<run>.csv`` per
policy when several runs are evaluated) and the figures
``speed_vs_load.png``, ``tip_trajectories.png``, ``channel_voltages.png`` and
``training_curve.png`` (see :mod:`agents.evaluation.plots`); prints the comparison table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.closedloop.replicas import DEFAULT_DITHER
from agents.evaluation import closedloop_eval, export, stall
from agents.evaluation.policy import (
    EvalError,
    PolicyRun,
    applied_voltages,
    resolve_run,
    rollout_policy,
)
from agents.evaluation.tables import COLUMNS, format_table, json_value, write_results_csv
from agents.openloop import baselines as bl
from agents.rl import resolve
from agents.rl.checkpoints import TrainError, load_model
from agents.rl.config import ConfigError, TrainConfig

__all__ = [
    "MAX_LOADS",
    "MAX_SEEDS",
    "LoadsError",
    "evaluate",
    "main",
    "parse_loads",
    "stall_load",
    # defined in agents.evaluation.policy and .tables, importable from here as before
    "COLUMNS",
    "EvalError",
    "PolicyRun",
    "applied_voltages",
    "format_table",
    "resolve_run",
    "rollout_policy",
    "write_results_csv",
]


MAX_LOADS = 1000
"""Most loads a --loads sweep may hold."""
MAX_SEEDS = 1000
"""Most evaluation seeds per load."""


class LoadsError(EvalError, ValueError):
    """A --loads value outside the allowed format or range."""


# --------------------------------------------------------------------------- sweep


def parse_loads(text: str) -> list[float]:
    """'0:7:8' (start:stop:count, inclusive) or '0,2,4': finite loads in [0, LOAD_MAX] N,
    at most MAX_LOADS of them. LoadsError (a ValueError) naming the format and range."""
    lmax = resolve.LOAD_MAX
    fmt = (f"expected start:stop:count (count an integer in [1, {MAX_LOADS}]) or a comma "
           f"list, e.g. 0:7:8 or 0,2,4, of loads in [0, {lmax:g}] N")

    def bad(why: str) -> LoadsError:
        return LoadsError(f"--loads {text!r}: {why}; {fmt}")

    def number(x: str) -> float:
        try:
            v = float(x)
        except ValueError:
            raise bad(f"{x.strip()!r} is not a number") from None
        if not math.isfinite(v) or not 0.0 <= v <= lmax:
            raise bad(f"load {x.strip()} N is outside [0, {lmax:g}] N")
        return v

    if not isinstance(text, str) or not text.strip():
        raise bad("no loads given")
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise bad("a range needs exactly three fields")
        lo, hi = number(parts[0]), number(parts[1])
        try:
            n = int(parts[2])
        except ValueError:
            raise bad(f"count {parts[2].strip()!r} is not an integer") from None
        if not 1 <= n <= MAX_LOADS:
            raise bad(f"count {n} is outside [1, {MAX_LOADS}]")
        return [float(x) for x in np.linspace(lo, hi, n)]
    items = [x for x in text.split(",") if x.strip()]
    if not items:
        raise bad("no loads given")
    if len(items) > MAX_LOADS:
        raise bad(f"{len(items)} loads, more than {MAX_LOADS}")
    return [number(x) for x in items]


def stall_load(loads: Sequence[float], speeds: Sequence[float]) -> tuple[float, bool]:
    """First zero crossing of speed(load) by linear interpolation; beyond the sweep,
    linear extrapolation from the two heaviest loads (flag True)."""
    s = stall.crossing(loads, speeds)
    if s is not None:
        return s, False
    x = np.asarray(loads, float)
    y = np.asarray(speeds, float)
    o = np.argsort(x)
    x, y = x[o], y[o]
    if len(x) < 2 or y[-1] >= y[-2]:
        return float("inf"), True
    return float(x[-1] + y[-1] * (x[-1] - x[-2]) / (y[-2] - y[-1])), True


def evaluate(runs: list[PolicyRun], loads: Sequence[float], directions: Sequence[str],
             n_seeds: int, out: Path, budget: bl.Budget | None = None,
             log: Callable[..., Any] = print, plots: bool = True,
             stall_search: bool = True) -> dict:
    """Evaluate policies and baselines; write results and figures to ``out``.

    ``stall_search``: a lifting drive that still lifts at the sweep's heaviest load has its
    stall load measured at the stall (:mod:`agents.evaluation.stall`); False: extrapolated
    from the two heaviest loads (flagged ``stall_extrapolated``)."""
    if closedloop_eval.is_closed_loop(runs):  # position / tracking runs: their own set
        return closedloop_eval.evaluate(runs, out, plots=plots, log=log)
    t0 = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base_cfg = runs[0].cfg if runs else TrainConfig()
    rows: list[dict] = []
    details: dict = {}
    cycles: dict[str, list[export.Cycle]] = {}
    budget = budget or bl.Budget()
    # --- baselines (cached), both directions in parallel processes
    settings = []
    env_cfgs = {}
    for d in directions:
        ec = resolve.env_config(base_cfg, direction=d, randomize=False, load=None)
        env_cfgs[d] = ec
        settings.append(bl.SweepSettings(
            loads=tuple(loads), direction=d, load_range=tuple(ec.load_range),
            limits=ec.limits, duration=ec.episode_duration,
            waveform_samples=ec.waveform_samples, friction=ec.friction,
            dt=ec.dt if ec.action_mode != "waveform" else bl.DEFAULT_DT, budget=budget))
    params = env_cfgs[directions[0]].motor_params
    sweeps = dict(zip(directions, bl.baseline_sweeps(params, settings, log=log), strict=True))
    for d in directions:
        for name in bl.BASELINES:
            for r in sweeps[d]["baselines"][name]:
                rows.append({"drive": name, "label": bl.LABELS[name], "direction": d,
                             "load_n": r["load_n"], "seeds": 1,
                             "speed_mm_s": r["speed_mm_s"], "speed_std_mm_s": 0.0,
                             "speed_min_mm_s": r["speed_mm_s"],
                             "speed_max_mm_s": r["speed_mm_s"],
                             "electrical_power_w": r["electrical_power_w"],
                             "mechanical_power_w": r["mechanical_power_w"],
                             "efficiency": r["efficiency"] if d == "lift" else float("nan"),
                             "current_limit_use": r["current_limit_use"],
                             "peak_current_a": r["peak_current_a"],
                             "frequency_hz": r["drive"]["frequency"],
                             "replay_speed_mm_s": float("nan"),
                             "replay_error_pct": float("nan")})
        details[d] = _baseline_details(params, settings[directions.index(d)], sweeps[d], loads)
    # --- policies
    for pr in runs:
        d = resolve.env_config(pr.cfg).direction
        if d not in directions:
            log(f"{pr.name}: trained for {d!r}, not among the evaluated directions; skipped")
            continue
        if pr.model is None:
            pr.model = load_model(pr.model_path, device="cpu")
        low = "" if pr.low_load is None else \
            f"; loads below {pr.low_load_below:g} N: {pr.low_load.model_path}"
        log(f"{pr.name}: {pr.model_path} ({d}, {n_seeds} seed(s), loads {loads}{low})")
        for load in loads:
            ro = rollout_policy(pr, load, n_seeds)
            c = ro["config"]
            cyc = ro["cycle"]
            rep = export.replay(cyc, c.motor_params, c.episode_duration, c.friction,
                                slew_rate=c.slew_rate)
            cs = ro["candidate_speeds"]
            sp = ro["speeds"]
            mean = float(sp.mean())
            p_el = float(ro["powers"].mean())
            p_m = load * (mean if d == "lift" else -mean) * 1e-3
            rows.append({"drive": pr.name, "label": f"PPO ({pr.run.name})", "direction": d,
                         "load_n": float(load), "seeds": int(len(sp)), "speed_mm_s": mean,
                         "speed_std_mm_s": float(sp.std()), "speed_min_mm_s": float(sp.min()),
                         "speed_max_mm_s": float(sp.max()), "electrical_power_w": p_el,
                         "mechanical_power_w": p_m,
                         "efficiency": p_m / p_el if d == "lift" and p_el > 0 else float("nan"),
                         "current_limit_use": ro["current_limit_use"],
                         "peak_current_a": rep.peak_current_a,
                         "frequency_hz": cyc.drive_frequency,
                         "replay_speed_mm_s": rep.speed_mm_s,
                         "replay_error_pct": 100.0 * (rep.speed_mm_s - mean) / max(abs(mean),
                                                                                    1e-9),
                         "export_cycles": cyc.cycles, "export_mismatch_v": cyc.mismatch_v,
                         "export_candidates": int(np.isfinite(cs).sum()),
                         "replay_spread_mm_s": float(np.nanmax(cs) - np.nanmin(cs))
                         if np.isfinite(cs).any() else 0.0})
            cycles.setdefault(pr.name, []).append(cyc)
            if load == _plot_load(loads, pr.cfg):
                details[d][pr.name] = _detail_from_replay(cyc, rep, f"PPO ({pr.run.name})")
    # --- stall loads
    stalls: dict[str, tuple[float, bool]] = {}
    searched: dict = {}
    if "lift" in directions:
        for drive in dict.fromkeys(r["drive"] for r in rows if r["direction"] == "lift"):
            rs = [r for r in rows if r["direction"] == "lift" and r["drive"] == drive]
            stalls[drive] = stall_load([r["load_n"] for r in rs],
                                       [r["speed_mm_s"] for r in rs])
        if stall_search:
            searched = _search_stalls(stalls, loads, params, settings[directions.index("lift")],
                                      runs, n_seeds, log)
            stalls.update({k: (v["stall_load_n"] if v["stall_load_n"] is not None
                               else float("inf"), v["stall_load_n"] is None)
                           for k, v in searched.items()})
    summary: dict = {}
    for d in directions:
        for drive in dict.fromkeys(r["drive"] for r in rows if r["direction"] == d):
            rs = [r for r in rows if r["direction"] == d and r["drive"] == drive]
            s, ext = stalls[drive] if d == "lift" else (float("nan"), False)
            for r in rs:
                r["stall_load_n"] = s
                r["stall_extrapolated"] = ext
            summary.setdefault(d, {})[drive] = {
                "label": rs[0]["label"], "stall_load_n": json_value(s), "stall_extrapolated": ext,
                "speed_mm_s": {f"{r['load_n']:g}": r["speed_mm_s"] for r in rs},
                "mean_speed_mm_s": float(np.mean([r["speed_mm_s"] for r in rs])),
            }
            if d == "lift":
                summary[d][drive]["stall_source"] = (
                    "search" if drive in searched else "extrapolated" if ext else "sweep")
    # --- files
    write_results_csv(out / "results.csv", rows)
    # one CSV per policy: waveform.csv, or waveform_<run>.csv when several are evaluated
    waves = {name: str(export.write_csv(out / ("waveform.csv" if len(cycles) == 1 else
                                              f"waveform_{name.split(':', 1)[-1]}.csv"), cs))
             for name, cs in cycles.items()}
    figures = []
    if plots:
        from agents.evaluation import plots as pl

        figures = pl.all_figures(out, rows, details, runs, sweeps)
    result = {
        "runs": [{"name": p.name, "run": str(p.run), "model": str(p.model_path),
                  "vecnormalize": str(p.norm_path) if p.norm_path else None,
                  **({} if p.low_load is None else {"low_load": {
                      "below_n": p.low_load_below, "model": str(p.low_load.model_path),
                      "vecnormalize": str(p.low_load.norm_path)
                      if p.low_load.norm_path else None}})} for p in runs],
        "loads": list(loads), "directions": list(directions), "seeds": n_seeds,
        "columns": COLUMNS,
        "rows": [{k: json_value(v) for k, v in r.items()} for r in rows],
        "summary": summary,
        "stall_search": {k: {"stall_load_n": json_value(v["stall_load_n"]),
                             "loads_n": v["loads_n"], "speeds_mm_s": v["speeds_mm_s"]}
                         for k, v in searched.items()},
        "baseline_drives": {d: {n: [r["drive"] for r in sweeps[d]["baselines"][n]]
                                for n in bl.BASELINES} for d in directions},
        "driver_limits": {d: sweeps[d]["settings"]["limits"] for d in directions},
        "friction": {d: sweeps[d]["settings"]["friction"] for d in directions},
        "slew_rate_v_per_s": sweeps[directions[0]]["slew_rate_v_per_s"],
        "waveform_csv": waves,
        "figures": [str(f) for f in figures],
        "seconds": round(time.time() - t0, 1),
    }
    (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def _search_stalls(stalls: dict, loads, params, settings: bl.SweepSettings,
                   runs: list[PolicyRun], n_seeds: int, log) -> dict:
    """The stall loads, measured at the stall, of the lifting drives whose sweep speeds
    stay positive (:func:`stall_load` flagged them extrapolated)."""
    todo = {k for k, (_, ext) in stalls.items() if ext}
    if not todo:
        return {}
    groups = []
    names = [n for n in bl.BASELINES if n in todo]
    if names:
        groups.append(stall.baseline_group(params, settings, names, log=log))
    for pr in runs:
        if pr.name in todo:
            groups.append(stall.policy_group(
                pr.name, lambda x, pr=pr: float(rollout_policy(pr, x, n_seeds)["speeds"].mean())))
    log(f"stall search above {max(loads):g} N: {', '.join(sorted(todo))}")
    return stall.search(groups, float(max(loads)), max_load=resolve.LOAD_MAX, log=log)


def _plot_load(loads, cfg: TrainConfig | None = None) -> float:
    """The sweep load shown in the per-drive figures: nearest 2 N."""
    return float(min(loads, key=lambda x: abs(x - 2.0)))


def _baseline_details(params, s: bl.SweepSettings, sweep: dict, loads) -> dict:
    """Last-cycle voltages and leg-1 tip path of each baseline at the plot load."""
    load = _plot_load(loads)
    i = list(sweep["loads"]).index(load)
    names = [n for n in ("paper", "sinusoid", "tuned", "optimised") if n in sweep["baselines"]]
    specs = [bl.DriveSpec.from_dict(sweep["baselines"][n][i]["drive"]) for n in names]
    n_steps = int(round(s.duration / s.dt))
    volts = bl.drive_voltages(specs, s.direction, s.limits, params, n_steps, s.dt)
    w0 = bl.periodic_window([sp.frequency for sp in specs], n_steps * s.dt, s.measure_from)
    res = bl.run_batch(params, volts, [load] * len(specs), s.direction, w0, dt=s.dt,
                       friction=s.friction, record=True)
    out = {}
    for j, (n, sp) in enumerate(zip(names, specs, strict=True)):
        period = 1.0 / sp.frequency
        sel = res.t >= res.t[-1] - period - 1e-12
        out[n] = {"label": bl.LABELS[n], "load": load, "frequency": sp.frequency,
                  "t": res.t[sel] - res.t[sel][0], "volts": volts[sel, j],
                  "tip": res.tip[sel, j, 0]}
    return out


def _detail_from_replay(cyc: export.Cycle, rep: export.Replay, label: str) -> dict:
    sel = rep.t >= rep.t[-1] - cyc.period - 1e-12
    return {"label": label, "load": cyc.load, "frequency": cyc.drive_frequency,
            "t": cyc.time, "volts": cyc.volts,
            "tip": rep.tip[sel][:, 0], "tip_t": rep.t[sel] - rep.t[sel][0]}


def run_names(runs: Sequence[str | Path]) -> list[str]:
    """'ppo:<name>' for each of several run directories: the directory's name, or as many
    of its trailing path parts as make the names distinct (runs/a/seed0 and runs/b/seed0
    are 'ppo:a/seed0' and 'ppo:b/seed0'). The same directory twice is refused."""
    if len({Path(r).resolve() for r in runs}) < len(runs):
        raise EvalError("a run directory is given twice")
    parts = [Path(r).absolute().parts for r in runs]
    for k in range(1, max(len(p) for p in parts) + 1):
        names = ["/".join(p[-k:]) for p in parts]
        if len(set(names)) == len(names):
            return [f"ppo:{n}" for n in names]
    raise AssertionError("distinct paths have distinct names")


def main(argv: Sequence[str] | None = None) -> int:
    """The piezo-eval command line; returns the exit status."""
    ap = argparse.ArgumentParser(prog="piezo-eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", metavar="RUN_DIR", help="training run directories")
    ap.add_argument("--loads", default=None,
                    help="start:stop:count (count <= 1000) or a comma list, loads in [0, 50] N "
                    "(default 0:7:8; closed-loop runs: the held-out loads 0,2,4,6)")
    ap.add_argument("--direction", choices=["lift", "lower", "both"], default=None,
                    help="default: the runs' directions (lift without a run)")
    ap.add_argument("--seeds", type=int, default=3, help="evaluation seeds per load")
    ap.add_argument("--out", help="output directory (default RUN_DIR/eval)")
    ap.add_argument("--model", default=None,
                    help="best, final, latest or a model .zip (default: the model each "
                    "run's config names, eval.model: best unless it says final)")
    ap.add_argument("--quick-baselines", action="store_true",
                    help="tiny optimisation budget for the tuned/optimised baselines (tests)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--replicas", type=int, default=1,
                    help="closed-loop runs: run every held-out case K times, replicas 1.. "
                    "K-1 with actions dithered by +/- --dither, and pool the summaries "
                    "(default 1)")
    ap.add_argument("--cases", choices=closedloop_eval.CASE_SETS, default="held-out",
                    help="closed-loop runs: the held-out sets (default); 'validation', a "
                    "larger drawn set in their design, for choosing between models and "
                    "settings; or the PMD loops' tuning cases")
    ap.add_argument("--dither", type=float, default=DEFAULT_DITHER,
                    help="closed-loop runs: half-width of the replicas' uniform action dither "
                    f"(action units, (0, 0.1], default {DEFAULT_DITHER:g})")
    ap.add_argument("--no-stall-search", action="store_true",
                    help="extrapolate a stall load beyond the sweep from its two heaviest "
                    "loads instead of measuring it there")
    a = ap.parse_args(argv)
    try:
        if not 1 <= a.seeds <= MAX_SEEDS:
            raise EvalError(f"--seeds {a.seeds}: must be an integer in [1, {MAX_SEEDS}]")
        loads = parse_loads(a.loads) if a.loads is not None else None
        many = len(a.runs) > 1
        names = run_names(a.runs) if many else ["ppo"] * len(a.runs)
        runs = [resolve_run(r, a.model, nm) for r, nm in zip(a.runs, names, strict=True)]
        out = Path(a.out) if a.out else (runs[0].run / "eval" if runs else Path("runs/eval"))
        resolve.check_output_dir(out, "--out")
        if closedloop_eval.is_closed_loop(runs):  # position / tracking: the held-out sets
            dirs = ["lift", "lower"] if a.direction in (None, "both") else [a.direction]
            res = closedloop_eval.evaluate(runs, out, loads=loads, directions=dirs,
                                           plots=not a.no_plots, replicas=a.replicas,
                                           dither=a.dither, case_set=a.cases)
            print(closedloop_eval.report(res, out))
            return 0
        if a.cases != "held-out":
            raise EvalError(f"--cases {a.cases}: case sets apply to closed-loop runs "
                            "(PiezoLegsPosition-v0, PiezoLegsSpeed-v0); the top-speed "
                            "evaluation has --loads")
        if a.replicas != 1:
            raise EvalError(f"--replicas {a.replicas}: replicas apply to closed-loop runs "
                            "(PiezoLegsPosition-v0, PiezoLegsSpeed-v0); the top-speed "
                            "evaluation has --seeds")
        loads = loads if loads is not None else parse_loads("0:7:8")
        for pr in runs:
            pr.model = load_model(pr.model_path, device="cpu")
        if a.direction == "both":
            dirs = ["lift", "lower"]
        elif a.direction:
            dirs = [a.direction]
        else:
            dirs = sorted({resolve.env_config(p.cfg).direction for p in runs}
                          or {"lift"}, key=["lift", "lower"].index)
        budget = bl.Budget.quick() if a.quick_baselines else None
        res = evaluate(runs, loads, dirs, a.seeds, out, budget=budget,
                       plots=not a.no_plots, stall_search=not a.no_stall_search)
    except (EvalError, TrainError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table(res))
    print(f"\nwrote {out}/results.csv, results.json"
          + "".join(f", {Path(p).name}" for p in res["waveform_csv"].values())
          + (", " + ", ".join(Path(f).name for f in res["figures"]) if res["figures"] else "")
          + f" ({res['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
