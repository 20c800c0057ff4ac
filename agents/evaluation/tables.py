"""piezo-eval's results: the documented columns (:data:`COLUMNS`), results.csv, the values
of results.json (non-finite floats as null) and the printed comparison table.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["COLUMNS", "format_table", "json_value", "write_results_csv"]


COLUMNS = {
    "drive": "drive name: 'ppo' (or 'ppo:<run>' for several runs) or a baseline: paper, "
             "sinusoid, tuned, optimised_range, optimised",
    "label": "readable drive name",
    "direction": "'lift' (weight moved up) or 'lower' (moved down)",
    "load_n": "hanging weight L0 [N]",
    "seeds": "evaluation episodes averaged (policy: one per seed; open-loop baselines on "
             "the deterministic nominal motor: 1)",
    "speed_mm_s": "rod speed along the task direction, mean over the second half of the "
                  "episode, mean over seeds [mm/s]",
    "speed_std_mm_s": "standard deviation of speed_mm_s over seeds [mm/s]",
    "speed_min_mm_s": "lowest speed over seeds [mm/s]",
    "speed_max_mm_s": "highest speed over seeds [mm/s]",
    "electrical_power_w": "electrical input power, mean over the same window [W]",
    "mechanical_power_w": "L0 times the upward rod speed [W] (negative when lowering)",
    "efficiency": "mechanical_power_w / electrical_power_w when lifting (NaN when lowering)",
    "current_limit_use": "peak channel capacitance * |dV/dt| / current_limit of the applied "
                         "voltages over the window (1: the driver's slew limit is reached)",
    "peak_current_a": "peak |channel current| from the physics over the window [A] "
                      "(policy: of its exported cycle replayed; includes the motional part)",
    "frequency_hz": "drive cycle frequency [Hz] (policy: of its exported cycle)",
    "replay_speed_mm_s": "policy only: speed of its exported cycle replayed open loop on the "
                         "physics core [mm/s]",
    "replay_error_pct": "policy only: 100 * (replay - policy) / |policy| [%]",
    "export_cycles": "policy only: drive cycles in the exported period (1 unless the "
                     "policy's output repeats only every few cycles)",
    "export_mismatch_v": "policy only: RMS difference [V] between the exported period and "
                         "the one before it (0: the policy's output is exactly periodic)",
    "export_candidates": "policy only: candidate cycles cut from a quasi-periodic "
                         "output (0: the output is periodic, one cycle)",
    "replay_spread_mm_s": "policy only: range of the candidate cycles' replay speeds "
                          "[mm/s]; the exported one replays nearest the policy's speed",
    "stall_load_n": "per drive and direction: load at which the lifting speed reaches 0 "
                    "(linear interpolation over the sweep; for a drive still lifting at "
                    "the sweep's heaviest load, measured by a search above it, every 0.1 N "
                    "near the stall: results.json stall_search); NaN when lowering",
    "stall_extrapolated": "true when stall_load_n is a straight line's extrapolation from "
                          "the two heaviest loads (--no-stall-search) or the drive still "
                          "lifts at the heaviest load searched",
}
"""Every column of results.csv and the rows of results.json, with its meaning."""


def json_value(x: Any) -> Any:
    """``x``, or None for a non-finite float (JSON has no NaN or infinity)."""
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x

def write_results_csv(path: Path, rows: list[dict]) -> None:
    """results.csv: one row per drive, direction and load, the columns of COLUMNS (floats
    with 6 significant digits)."""
    cols = list(COLUMNS)
    with Path(path).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def format_table(result: dict) -> str:
    """The comparison table: speed [mm/s] per load and drive, stall load, power."""
    rows = result["rows"]
    lines = []
    for d in result["directions"]:
        rs = [r for r in rows if r["direction"] == d]
        drives = list(dict.fromkeys(r["drive"] for r in rs))
        loads = sorted({r["load_n"] for r in rs})
        short = {"paper": "paper", "sinusoid": "sine", "tuned": "tuned",
                 "optimised_range": "opt-range", "optimised": "opt-load"}
        heads = []
        for dr in drives:
            heads.append(short.get(dr, dr))
            if dr not in short:
                heads.append("replay")
        width = max(9, *(len(h) + 1 for h in heads))
        lines.append(f"\n{d}: rod speed [mm/s] along the task direction "
                     "(policy: mean +/- std over seeds)")
        lines.append(f"{'L0 [N]':>7} " + "".join(f"{h:>{width}}" for h in heads))
        by = {(r["drive"], r["load_n"]): r for r in rs}
        for L in loads:
            cells = []
            for dr in drives:
                r = by.get((dr, L))
                if r is None:
                    cells.append("-")
                    continue
                if dr in short:
                    cells.append(f"{r['speed_mm_s']:.2f}")
                else:
                    sd = r["speed_std_mm_s"] or 0.0
                    cells.append(f"{r['speed_mm_s']:.2f}" + (f"+-{sd:.2f}" if sd > 5e-3 else ""))
                    rp = r.get("replay_speed_mm_s")
                    cells.append("-" if rp is None else f"{rp:.2f}")
            lines.append(f"{L:7.2f} " + "".join(f"{c:>{width}}" for c in cells))
        if d == "lift":
            cells = []
            for dr in drives:
                s = result["summary"][d][dr]
                v = s["stall_load_n"]
                cells.append("inf" if v is None else f"{v:.2f}" + ("*" if s[
                    "stall_extrapolated"] else ""))
                if dr not in short:
                    cells.append("")
            lines.append(f"{'stall':>7} " + "".join(f"{c:>{width}}" for c in cells))
        cells = []
        for dr in drives:
            ps = [r["electrical_power_w"] for r in rs if r["drive"] == dr]
            cells.append(f"{1e3 * np.mean(ps):.0f}")
            if dr not in short:
                cells.append("")
        lines.append(f"{'P [mW]':>7} " + "".join(f"{c:>{width}}" for c in cells))
    lines.append("stall: load [N] where lifting stops (* extrapolated beyond the sweep); "
                 "P: mean electrical power over the sweep; replay: the exported cycle played "
                 "open loop")
    return "\n".join(lines)

