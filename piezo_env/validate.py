"""Model against paper: ``python -m piezo_env.validate [--json PATH] [--plots DIR]``.

Prints one table (quantity, model with the raw Table 1 set, model with the calibrated set,
paper value, source) and writes the paper's figures with matplotlib (Agg) (see
:mod:`piezo_env.validation.report`). The comparisons live in :mod:`piezo_env.validation`:
``figures`` (the free and loaded leg, Figs. 5, 8, 9, the rhombus, reduced leg vs full
FEM), ``speed`` (speed against load, stall load), ``energy`` (energy balance,
capacitances), ``report`` (table, figures, JSON) and ``run`` (:func:`run_validation`,
which returns the same dict that ``--json`` writes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .physics.simulate import DEFAULT_DT
from .validation.energy import capacitances, energy_balance
from .validation.figures import (
    FEM_CYCLES,
    FEM_DT,
    FIG9_AXIAL_N,
    FIG9_SHEAR_N,
    contact_window,
    fig8_forces,
    free_leg_response,
    quasi_static_tip,
    reduced_vs_fem,
    rhombus_metrics,
)
from .validation.report import PAPER, format_table, table_rows
from .validation.run import run_validation
from .validation.speed import (
    MEAN_CYCLES,
    REPORT_LOADS,
    SLOPE_LOADS,
    STALL_EXTRA_LOADS,
    SWEEP_CYCLES,
    eq22,
    eq23_text,
    speed_sweep,
    stall_load,
)

__all__ = [
    "FEM_CYCLES", "FEM_DT", "FIG9_AXIAL_N", "FIG9_SHEAR_N", "MEAN_CYCLES", "PAPER",
    "REPORT_LOADS", "SLOPE_LOADS", "STALL_EXTRA_LOADS", "SWEEP_CYCLES", "capacitances",
    "contact_window", "energy_balance", "eq22", "eq23_text", "fig8_forces", "format_table",
    "free_leg_response", "main", "quasi_static_tip", "reduced_vs_fem", "rhombus_metrics",
    "run_validation", "speed_sweep", "stall_load", "table_rows",
]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="piezo-env model against the paper")
    ap.add_argument("--json", type=Path, help="write the results as JSON here")
    ap.add_argument("--plots", type=Path, help="write the figures into this folder")
    args = ap.parse_args(argv)
    result = run_validation(args.plots)
    print(format_table(result))
    print(f"\n(wall time {result['wall_time_s']:.1f} s; physics dt {DEFAULT_DT * 1e6:g} us)")
    if args.plots:
        for p in result["figures"]:
            print(f"figure: {p}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"json: {args.json}")
    return result


if __name__ == "__main__":
    main()
