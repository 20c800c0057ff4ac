"""Every comparison of the model against the paper, gathered into one JSON-ready dict."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..calibrate import PAPER_DATA
from ..physics.drives import PAPER_TRAPEZOID
from ..physics.element import LegFEM
from ..physics.friction import DEFAULT_FRICTION
from ..physics.params import TABLE1, calibrated_params, calibration_record
from ..physics.reduction import reduce_leg
from ..physics.simulate import DEFAULT_DT
from .energy import capacitances, energy_balance
from .figures import (
    FIG9_AXIAL_N,
    FIG9_SHEAR_N,
    _half_pp,
    contact_window,
    fig8_forces,
    free_leg_response,
    reduced_vs_fem,
    rhombus_metrics,
)
from .report import _json_ready, _params_dict, _plots
from .speed import REPORT_LOADS, SLOPE_LOADS, _motor_set, eq22, eq23_text

__all__ = ["run_validation"]


def run_validation(plots_dir=None) -> dict:
    """Run every comparison; write the figures into ``plots_dir`` when given.

    Returns a JSON-ready dict (see the module doc and the keys' names for units)."""
    t_start = time.perf_counter()
    raw, cal = TABLE1, calibrated_params()
    fem = LegFEM(raw)
    kinds = fem.mode_kind(8)
    freqs = fem.natural_frequencies(8)
    f1 = float(freqs[kinds.index("bending")])
    f1_axial = float(freqs[kinds.index("axial")])
    leg = reduce_leg(fem)
    kept_err = float(np.max(np.abs(leg.omega[: leg.n_modes] / (2 * np.pi)
                                   / freqs[: leg.n_modes] - 1.0)))

    free = {name: free_leg_response(p) for name, p in (("raw", raw), ("calibrated", cal))}
    amp = {k: {"transverse": _half_pp(r["tip"][r["last"], 1]),
               "axial": _half_pp(r["tip"][r["last"], 0])} for k, r in free.items()}
    rhombus = rhombus_metrics(free["raw"])

    window = contact_window(PAPER_TRAPEZOID, raw)
    fr = free["raw"]
    in_win = fig8_forces(fr["t"], PAPER_TRAPEZOID, window)[:, 0] != 0.0
    drive_sign = float(np.sign(np.mean(fr["tip_velocity"][fr["last"] & in_win])))
    forces = lambda t: fig8_forces(t, PAPER_TRAPEZOID, window, shear_sign=-drive_sign)  # noqa: E731
    loaded = free_leg_response(raw, forces=forces)
    red_free = reduced_vs_fem(raw)
    red_loaded = reduced_vs_fem(raw, forces=forces)

    sets = {"raw": _motor_set(raw), "calibrated": _motor_set(cal)}
    energy = {}
    for friction, direction, loads in (("stiction", "lift", (0.0, 4.0)),
                                       ("stiction", "lower", (0.0, 4.0)),
                                       ("slip", "lift", (0.0, 4.0)), ("slip", "lower", (0.0, 4.0)),
                                       ("coulomb", "lift", (0.0, 4.0)),
                                       ("lugre", "lift", (0.0, 4.0))):
        eb = energy_balance(cal, loads, direction=direction, friction=friction)
        for ld, e in zip(loads, eb["residual_rel"], strict=True):
            energy[f"{friction}_{direction}_{ld:g}N"] = float(e)

    caps = {name: capacitances(p) for name, p in (("raw", raw), ("calibrated", cal))}
    rec = calibration_record()
    fit = rec.get(DEFAULT_FRICTION, rec) if DEFAULT_FRICTION != "slip" else rec
    c = sets["calibrated"]
    result = {
        "f1_hz": f1,
        "f1_axial_hz": f1_axial,
        "reduced_kept_mode_freq_max_rel_error": kept_err,
        "tip_transverse_amplitude_m": amp["raw"]["transverse"],
        "tip_axial_amplitude_m": amp["raw"]["axial"],
        "tip_amplitude_definition": "half peak-to-peak over a steady cycle, free leg, full "
                                    "FEM (Newmark, dt 1.25 us), paper trapezoid",
        "tip_transverse_amplitude_calibrated_m": amp["calibrated"]["transverse"],
        "tip_axial_amplitude_calibrated_m": amp["calibrated"]["axial"],
        "tip_transverse_closed_form_m": raw.free_tip_transverse(24.0, 0.0),
        "tip_axial_closed_form_half_pp_m": 0.5 * raw.free_tip_axial(24.0, 24.0),
        "tip_velocity_peak_free_mps": {k: float(np.max(np.abs(r["tip_velocity"][r["last"]])))
                                       for k, r in free.items()},
        "kinematic_speed_mps": {k: 4.0 * a["transverse"] * PAPER_TRAPEZOID.frequency
                                for k, a in amp.items()},
        "rhombus": rhombus,
        "fig9": {
            "contact_phase_window": list(window),
            "axial_force_n": -FIG9_AXIAL_N,
            "shear_force_n": -drive_sign * FIG9_SHEAR_N,
            "tip_transverse_amplitude_m": _half_pp(loaded["tip"][loaded["last"], 1]),
            "tip_axial_amplitude_m": _half_pp(loaded["tip"][loaded["last"], 0]),
            "tip_axial_min_m": float(loaded["tip"][loaded["last"], 0].min()),
        },
        "reduced_vs_fem_rms_rel": {
            "free": [red_free["rms_rel_axial"], red_free["rms_rel_transverse"]],
            "fig8_forces": [red_loaded["rms_rel_axial"], red_loaded["rms_rel_transverse"]],
            "components": ["axial", "transverse"],
        },
        "unloaded_speed_mps": {"raw": sets["raw"]["lift"][0], "calibrated": c["lift"][0]},
        "unloaded_lower_speed_mps": {"raw": sets["raw"]["lower"][0],
                                     "calibrated": c["lower"][0]},
        "loads_n": list(REPORT_LOADS),
        "lift_speed_mps": c["lift"],
        "lower_speed_mps": c["lower"],
        "lift_speed_raw_mps": sets["raw"]["lift"],
        "lower_speed_raw_mps": sets["raw"]["lower"],
        "eq22_mps": eq22(REPORT_LOADS).tolist(),
        "eq23_text_trend_mps": eq23_text(REPORT_LOADS).tolist(),
        "lift_max_abs_dev_from_eq22_mps": float(np.max(np.abs(
            np.array(c["lift"][:SLOPE_LOADS]) - eq22(REPORT_LOADS[:SLOPE_LOADS])))),
        "lift_slope_mps_per_n": c["lift_slope"],
        "lower_slope_mps_per_n": c["lower_slope"],
        "lift_slope_raw_mps_per_n": sets["raw"]["lift_slope"],
        "lower_slope_raw_mps_per_n": sets["raw"]["lower_slope"],
        "slope_fit_loads_n": [0.0, float(SLOPE_LOADS - 1)],
        "stall_load_lift_n": c["stall"],
        "stall_load_lift_raw_n": sets["raw"]["stall"],
        "capacitance_per_channel_f": {k: caps["calibrated"][k]
                                      for k in ("free", "clamped", "free_stack")},
        "capacitance_per_channel_raw_f": {k: caps["raw"][k]
                                          for k in ("free", "clamped", "free_stack")},
        "k2": {"raw": raw.coupling_k2, "calibrated": cal.coupling_k2},
        "k2_effective_bimorph": {k: caps[k]["k2_effective_bimorph"] for k in caps},
        "electrical_power_w": c["electrical_power"],
        "electrical_power_raw_w": sets["raw"]["electrical_power"],
        "mechanical_power_w": c["mechanical_power"],
        "efficiency": c["efficiency"],
        "efficiency_raw": sets["raw"]["efficiency"],
        "power_note": "mean over 5 steady cycles at 0 and 4 N lifting; electrical = net "
                      "sum V I (reactive energy returned to the amplifier)",
        "energy_balance_rel_error": energy,
        "calibration": {  # the default law's fit (the slip fit is the record's top level)
            "rms_residual_mm_per_s": fit["rms_residual_mm_per_s"],
            "residuals_mm_per_s": fit["residuals_mm_per_s"],
            "data_source": PAPER_DATA.source,
            "dt_s": rec["dt_s"],
        },
        "params": {
            "set": "calibrated",
            "calibrated": _params_dict(cal),
            "raw": _params_dict(raw),
        },
        "physics_dt_s": DEFAULT_DT,
        "friction_law": DEFAULT_FRICTION,
    }
    if plots_dir is not None:
        result["figures"] = _plots(Path(plots_dir), free, loaded, window, sets)
    result["wall_time_s"] = time.perf_counter() - t_start
    return _json_ready(result)
