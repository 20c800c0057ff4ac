"""The summaries of a closed-loop evaluation: one controller's summary over its rows, the
ratios learned / baseline, and the printed tables (agents.evaluation.closedloop_eval)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.closedloop.evaluate import POSITION_METRICS, TRACKING_METRICS

__all__ = ["summary_of", "ratios_of", "format_summary"]


def _finite(v: np.ndarray) -> np.ndarray:
    return v[np.isfinite(v)]


def _median(v) -> float:
    """Median with inf counting as the worst value (inf when most are inf); NaN if empty."""
    v = np.asarray(v, float)
    v = v[~np.isnan(v)]
    return float(np.median(v)) if v.size else math.nan


def _stat(v, fn) -> float:
    f = _finite(np.asarray(v, float))
    return float(fn(f)) if f.size else math.nan


def summary_of(rows: Sequence[dict], task: str) -> dict:
    """One controller's summary over its rows.

    position: ``cases``, ``settled_fraction``, ``settle_time_median_s`` (over every case,
    an unsettled one counting as inf: inf when fewer than half settle),
    ``settle_time_median_settled_s`` (over the settled cases), ``final_error_max_m``,
    ``final_error_median_m``, ``overshoot_max_m``, ``overshoot_median_m``,
    ``hold_rms_median_m`` (settled cases), ``in_band_last_quarter_mean`` and
    ``energy_mean_j``; tracking: ``cases``, ``rms_error_after_change_mean_mps`` / ``_max``,
    ``velocity_ripple_mean_mps`` / ``_max`` and ``energy_mean_j``."""
    col = {k: np.array([r[k] for r in rows], float) for k in rows[0]
           if k in (*POSITION_METRICS, *TRACKING_METRICS, "in_band_last_quarter")}
    s: dict[str, Any] = {"cases": len(rows), "terminated": int(sum(r["terminated"]
                                                                    for r in rows))}
    if task == "position":
        settled = np.array([r["settled"] for r in rows], bool)
        st = np.where(settled, col["settle_time_s"], np.inf)
        s.update(
            settled_fraction=float(settled.mean()),
            settle_time_median_s=_median(st),
            settle_time_median_settled_s=_median(st[settled]) if settled.any() else math.nan,
            final_error_max_m=float(np.max(col["final_error_m"])),
            final_error_median_m=float(np.median(col["final_error_m"])),
            overshoot_max_m=float(np.max(col["overshoot_m"])),
            overshoot_median_m=float(np.median(col["overshoot_m"])),
            hold_rms_median_m=_median(col["hold_rms_error_m"][settled])
            if settled.any() else math.nan,
            in_band_last_quarter_mean=float(np.mean(col["in_band_last_quarter"])),
        )
    else:
        e, rp = col["rms_error_after_change_mps"], col["velocity_ripple_mps"]
        s.update(rms_error_after_change_mean_mps=_stat(e, np.mean),
                 rms_error_after_change_max_mps=_stat(e, np.max),
                 velocity_ripple_mean_mps=_stat(rp, np.mean),
                 velocity_ripple_max_mps=_stat(rp, np.max))
    s["energy_mean_j"] = _stat(col["electrical_energy_j"], np.mean)
    return s


_RATIO_KEYS = {
    "position": ("settle_time_median_settled_s", "settle_time_median_s", "settled_fraction",
                 "final_error_max_m", "overshoot_max_m", "energy_mean_j"),
    "tracking": ("rms_error_after_change_mean_mps", "rms_error_after_change_max_mps",
                 "velocity_ripple_mean_mps", "energy_mean_j"),
}


def _ratio(a: float, b: float) -> float:
    """a / b, with 0 / 0 = 1, x / 0 = inf, x / inf = 0 and inf / inf undefined (NaN)."""
    if math.isnan(a) or math.isnan(b) or (math.isinf(a) and math.isinf(b)):
        return math.nan
    if a == b:
        return 1.0
    if b == 0 or math.isinf(a):
        return math.inf
    return 0.0 if math.isinf(b) else a / b


def ratios_of(summary: dict, task: str, learned: Sequence[str],
              baselines: Sequence[str]) -> dict:
    """learned / baseline for every learned controller and baseline, on the headline
    summary values (< 1 is better, except ``settled_fraction``, where > 1 is)."""
    return {lc: {b: {k: _ratio(summary[lc][k], summary[b][k]) for k in _RATIO_KEYS[task]}
                 for b in baselines} for lc in learned}


def _fmt(x: float, scale: float, digits: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "inf"
    return format(x * scale, digits)


def format_summary(result: dict) -> str:
    """The printed summary tables (one per task) and the ratios learned / baseline."""
    lines: list[str] = []
    for task, t in result["tasks"].items():
        s = {k: {kk: (math.nan if vv is None else vv) for kk, vv in v.items()}
             for k, v in t["summary"].items()}
        reps = t.get("replicas", 1)
        lines.append(f"{task}: {t['env_id']}, {t['cases']} held-out cases"
                     + (f" x {reps} replicas (dither +/- {t['dither']:g}; summaries pooled)"
                        if reps > 1 else ""))
        if task == "position":
            lines += ["| controller | settled | median settle [ms] (settled) | median settle "
                      "[ms] (all) | worst final error [nm] | worst overshoot [nm] | "
                      "energy [mJ] |", "|---|---|---|---|---|---|---|"]
            for c, v in s.items():
                lines.append(
                    f"| {c} | {v['settled_fraction'] * 100:.0f} % | "
                    f"{_fmt(v['settle_time_median_settled_s'], 1e3)} | "
                    f"{_fmt(v['settle_time_median_s'], 1e3)} | "
                    f"{_fmt(v['final_error_max_m'], 1e9)} | {_fmt(v['overshoot_max_m'], 1e9)} "
                    f"| {_fmt(v['energy_mean_j'], 1e3)} |")
        else:
            lines += ["| controller | RMS error after changes, mean / worst [mm/s] | ripple, "
                      "mean / worst [mm/s] | energy [mJ] |", "|---|---|---|---|"]
            for c, v in s.items():
                lines.append(
                    f"| {c} | {_fmt(v['rms_error_after_change_mean_mps'], 1e3)} / "
                    f"{_fmt(v['rms_error_after_change_max_mps'], 1e3)} | "
                    f"{_fmt(v['velocity_ripple_mean_mps'], 1e3)} / "
                    f"{_fmt(v['velocity_ripple_max_mps'], 1e3)} | "
                    f"{_fmt(v['energy_mean_j'], 1e3)} |")
        for lc, per in t["ratios"].items():
            for b, r in per.items():
                txt = ", ".join(f"{k} {_fmt(math.nan if x is None else x, 1.0)}"
                                for k, x in r.items())
                lines.append(f"  {lc} / {b}: {txt}")
        lines.append("")
    return "\n".join(lines).rstrip()
