"""The validation's report: the comparison table, the paper's figures, JSON-ready data.

Figures (matplotlib, Agg):

* ``fig05_free_tip_trajectory.png``: free leg (no rod), steady cycle of the paper
  trapezoid, full FEM, with the quasi-static rhombus drawn for reference.
* ``fig09_loaded_tip_trajectory.png``: the same leg under 25 N axial and 2.5 N shear during
  its contact half cycle (our reading of Fig. 8).
* ``fig06_tip_velocity.png``: tip transverse velocity over a cycle: free leg (full FEM,
  central differences), leg 1 inside the unloaded motor (reduced model), and the rod.
* ``fig11_speed_vs_load.png``: rod speed against hanging load, lifting and lowering,
  calibrated and raw sets, with eq. 22 and eq. 23 drawn (eq. 23 with the text's rising
  trend, v = 5.223 + 0.49 L0; the printed sign dotted; see docs/model.md#friction).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..physics.params import MotorParams
from .figures import FIG9_AXIAL_N, FIG9_SHEAR_N
from .speed import REPORT_LOADS, eq22, eq23_text

__all__ = ["PAPER", "table_rows", "format_table"]

PAPER = {
    "f1_hz": (77e3, "text: 'around 77 kHz'"),
    "tip_transverse_amplitude_m": (1.24e-6, "Fig. 5 / text: max transverse ~1.24 um"),
    "unloaded_speed_mps": (4.59e-3, "text: ~4.59 mm/s (= 4 x 1.24 um x 925 Hz)"),
    "lift_slope_mps_per_n": (-0.64e-3, "eq. 22"),
    "lower_slope_mps_per_n": (0.49e-3, "eq. 23 magnitude, text trend"),
    "stall_load_lift_n": (5.072 / 0.64, "eq. 22 extrapolated to v = 0"),
}
"""The paper's values: quantity -> (value in SI units, source)."""


def _params_dict(p: MotorParams) -> dict:
    d = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name != "provenance"}
    d["provenance"] = [list(x) for x in p.provenance]
    return d


def table_rows(r: dict) -> list[tuple[str, str, str, str, str]]:
    """(quantity, raw, calibrated, paper, source) rows of the comparison table."""
    um, mm = 1e6, 1e3
    na = "-"

    def f(x, scale=1.0, fmt="{:.3f}"):
        return na if x is None else fmt.format(x * scale)

    rows = [
        ("f1 bending [kHz]", f(r["f1_hz"], 1e-3, "{:.1f}"), f(r["f1_hz"], 1e-3, "{:.1f}"),
         "77", "text; FEM 8 Timoshenko elements"),
        ("f1 axial [kHz]", f(r["f1_axial_hz"], 1e-3, "{:.1f}"),
         f(r["f1_axial_hz"], 1e-3, "{:.1f}"), na, "FEM"),
        ("tip transverse amplitude [um]", f(r["tip_transverse_amplitude_m"], um),
         f(r["tip_transverse_amplitude_calibrated_m"], um), "1.24",
         "Fig. 5 / text; closed form 3L^2 de/(8h) = "
         f"{r['tip_transverse_closed_form_m'] * um:.3f}"),
        ("tip axial amplitude (half p-p) [um]", f(r["tip_axial_amplitude_m"], um),
         f(r["tip_axial_amplitude_calibrated_m"], um), na,
         f"Fig. 5 (no number); closed form {r['tip_axial_closed_form_half_pp_m'] * um:.3f}"),
        ("rhombus: corr(path, static rhombus)",
         f"{min(r['rhombus']['corr_axial_with_rhombus'], r['rhombus']['corr_transverse_with_rhombus']):.4f}",  # noqa: E501
         na, "rhombus", "Fig. 5 shape; min over axial/transverse"),
        ("free tip transverse velocity peak [mm/s]",
         f(r["tip_velocity_peak_free_mps"]["raw"], mm),
         f(r["tip_velocity_peak_free_mps"]["calibrated"], mm), na,
         "Fig. 6 (no number); full FEM, central differences"),
        ("kinematic speed 4 A f [mm/s]", f(r["kinematic_speed_mps"]["raw"], mm),
         f(r["kinematic_speed_mps"]["calibrated"], mm), "4.59", "text"),
        ("Fig. 9 tip transverse amplitude [um]", f(r["fig9"]["tip_transverse_amplitude_m"], um),
         na, na, "25 N axial, 2.5 N shear in the contact half (Fig. 8 reading)"),
        ("Fig. 9 tip axial amplitude [um]", f(r["fig9"]["tip_axial_amplitude_m"], um), na, na,
         "as above"),
        ("reduced vs FEM tip RMS, free [%]",
         f(max(r["reduced_vs_fem_rms_rel"]["free"]), 100, "{:.1e}"), na, na,
         "reduced leg dt 12.5 us vs Newmark 1.25 us"),
        ("reduced vs FEM tip RMS, Fig. 8 forces [%]",
         f(max(r["reduced_vs_fem_rms_rel"]["fig8_forces"]), 100, "{:.1e}"), na, na,
         "as above"),
        ("unloaded speed, lifting [mm/s]", f(r["unloaded_speed_mps"]["raw"], mm),
         f(r["unloaded_speed_mps"]["calibrated"], mm), "5.072 (4.59)",
         "eq. 22 at L0=0 (text kinematic)"),
        ("unloaded speed, lowering [mm/s]", f(r["unloaded_lower_speed_mps"]["raw"], mm),
         f(r["unloaded_lower_speed_mps"]["calibrated"], mm), "5.223", "eq. 23 at L0=0"),
    ]
    for i, ld in enumerate(r["loads_n"]):
        rows.append((f"lift speed at {ld:g} N [mm/s]", f(r["lift_speed_raw_mps"][i], mm),
                     f(r["lift_speed_mps"][i], mm), f(r["eq22_mps"][i], mm), "eq. 22"))
    for i, ld in enumerate(r["loads_n"]):
        rows.append((f"lower speed at {ld:g} N [mm/s]", f(r["lower_speed_raw_mps"][i], mm),
                     f(r["lower_speed_mps"][i], mm), f(r["eq23_text_trend_mps"][i], mm),
                     "eq. 23, text trend 5.223 + 0.49 L0"))
    rows += [
        ("lift slope 0-6 N [mm/s/N]", f(r["lift_slope_raw_mps_per_n"], mm),
         f(r["lift_slope_mps_per_n"], mm), "-0.64", "eq. 22"),
        ("lower slope 0-6 N [mm/s/N]", f(r["lower_slope_raw_mps_per_n"], mm),
         f(r["lower_slope_mps_per_n"], mm), "+0.49", "eq. 23 magnitude, text trend"),
        ("max |lift - eq. 22|, 0-6 N [mm/s]", na, f(r["lift_max_abs_dev_from_eq22_mps"], mm),
         "0", "requirement < 0.25"),
        ("stall load, lifting [N]", f(r["stall_load_lift_raw_n"]), f(r["stall_load_lift_n"]),
         f"{5.072 / 0.64:.3f}", "eq. 22 extrapolated; model: simulation + bracketing"),
        ("channel capacitance, free [nF]", f(r["capacitance_per_channel_raw_f"]["free"], 1e9,
                                             "{:.1f}"),
         f(r["capacitance_per_channel_f"]["free"], 1e9, "{:.1f}"), na,
         "FEM, 2 stacks (2 legs), leg free, other stack at 0 V"),
        ("channel capacitance, clamped [nF]",
         f(r["capacitance_per_channel_raw_f"]["clamped"], 1e9, "{:.1f}"),
         f(r["capacitance_per_channel_f"]["clamped"], 1e9, "{:.1f}"), na,
         "eps^S w h / L per stack, x2"),
        ("channel capacitance, free stacks [nF]",
         f(r["capacitance_per_channel_raw_f"]["free_stack"], 1e9, "{:.1f}"),
         f(r["capacitance_per_channel_f"]["free_stack"], 1e9, "{:.1f}"), na,
         "eps^T w h / L per stack, x2"),
        ("k^2 (material)", f(r["k2"]["raw"]), f(r["k2"]["calibrated"]), na,
         "e^2/(c^E eps^S + e^2)"),
        ("electrical power, 0 N lift [mW]", f(r["electrical_power_raw_w"]["0"], mm),
         f(r["electrical_power_w"]["0"], mm), na, "net sum V I, 5 cycles"),
        ("electrical power, 4 N lift [mW]", f(r["electrical_power_raw_w"]["4"], mm),
         f(r["electrical_power_w"]["4"], mm), na, "as above"),
        ("efficiency, 4 N lift [%]", f(r["efficiency_raw"]["4"], 100, "{:.2f}"),
         f(r["efficiency"]["4"], 100, "{:.2f}"), "'low'", "L0 v / P_el"),
        ("energy balance error, max [%]", na,
         f(max(abs(v) for v in r["energy_balance_rel_error"].values()), 100, "{:.2f}"), "0",
         "stiction/slip/coulomb/lugre, 10 cycles; (in-out)/in"),
        ("calibration rms residual [mm/s]", na, f(r["calibration"]["rms_residual_mm_per_s"]),
         na, f"stored fit of the {r['friction_law']} law vs eq. 22/23 lines, 0-7 N"),
    ]
    return rows


def format_table(r: dict) -> str:
    rows = [("quantity", "model raw", "model calibr.", "paper", "source / equation")]
    rows += table_rows(r)
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    lines = []
    for j, row in enumerate(rows):
        cells = [row[0].ljust(widths[0])] + [row[i].rjust(widths[i]) for i in (1, 2, 3)]
        lines.append("  ".join(cells) + "  " + row[4])
        if j == 0:
            lines.append("-" * (sum(widths) + 8 + len("source / equation")))
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def _plots(out: Path, free: dict, loaded: dict, window, sets: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    um, mm = 1e6, 1e3
    written = []

    def save(fig, name):
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(str(path))

    # Fig. 5: free tip trajectory
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for name, style in (("raw", "-"), ("calibrated", "--")):
        r = free[name]
        s = r["last"]
        ax.plot(r["tip"][s, 1] * um, r["tip"][s, 0] * um, style, label=f"FEM, {name} set")
    r = free["raw"]
    s = r["last"]
    ax.plot(r["quasi_static"][s, 1] * um, r["quasi_static"][s, 0] * um, ":", color="gray",
            label="quasi-static rhombus (raw)")
    ax.set_xlabel("tip transverse displacement [um]")
    ax.set_ylabel("tip axial displacement [um]")
    ax.set_title("Fig. 5: free tip trajectory (full FEM, 24 V, 925 Hz)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "fig05_free_tip_trajectory.png")

    # Fig. 9: loaded tip trajectory, with the Fig. 8 force reading
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 4.2))
    s = loaded["last"]
    ph = loaded["phase"][s]
    o = np.argsort(ph)
    a0.plot(ph[o], loaded["forces"][s, 0][o], label="axial force on tip [N]")
    a0.plot(ph[o], loaded["forces"][s, 1][o], label="shear force on tip [N]")
    a0.set_xlabel("cycle phase")
    a0.set_ylabel("force [N]")
    a0.set_title(f"Fig. 8 reading: contact for phase in [{window[0]:.3f}, {window[1]:.3f})")
    a0.legend(fontsize=8)
    a0.grid(alpha=0.3)
    rf = free["raw"]
    sf = rf["last"]
    a1.plot(rf["tip"][sf, 1] * um, rf["tip"][sf, 0] * um, ":", color="gray", label="free")
    a1.plot(loaded["tip"][s, 1] * um, loaded["tip"][s, 0] * um,
            label=f"{FIG9_AXIAL_N:g} N axial, {FIG9_SHEAR_N:g} N shear")
    a1.set_xlabel("tip transverse displacement [um]")
    a1.set_ylabel("tip axial displacement [um]")
    a1.set_title("Fig. 9: loaded tip trajectory (full FEM, raw set)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    save(fig, "fig09_loaded_tip_trajectory.png")

    # Fig. 6: tip transverse velocity over a cycle
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for name in ("raw", "calibrated"):
        r = free[name]
        s = r["last"]
        o = np.argsort(r["phase"][s])
        ax.plot(r["phase"][s][o], r["tip_velocity"][s][o] * mm, label=f"free leg, FEM, {name}")
    res = sets["calibrated"]["lift_result"]
    f = res.drive.frequency
    sel = res.t > res.t[-1] - 1.0 / f + 1e-12
    ph = np.mod(res.t[sel] * f, 1.0)
    o = np.argsort(ph)
    ax.plot(ph[o], res.tip_velocity[sel, 0, 0][o] * mm, "--",
            label="leg 1 in the motor, 0 N, calibrated")
    ax.plot(ph[o], res.rod_v[sel, 0][o] * mm, "k-", lw=1, label="rod, 0 N, calibrated")
    ax.set_xlabel("cycle phase")
    ax.set_ylabel("velocity [mm/s]")
    ax.set_title("Fig. 6: tip transverse velocity")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "fig06_tip_velocity.png")

    # Fig. 11: speed against load
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    lo = np.array(REPORT_LOADS)
    xs = np.linspace(0, 8, 50)
    c, rw = sets["calibrated"], sets["raw"]
    ax.plot(lo, np.array(c["lift"]) * mm, "o-", color="C0", label="model lifting, calibrated")
    ax.plot(lo, np.array(c["lower"]) * mm, "s-", color="C1", label="model lowering, calibrated")
    ax.plot(lo, np.array(rw["lift"]) * mm, "o:", mfc="none", color="C0",
            label="model lifting, raw Table 1")
    ax.plot(lo, np.array(rw["lower"]) * mm, "s:", mfc="none", color="C1",
            label="model lowering, raw Table 1")
    ax.plot(xs, eq22(xs) * mm, "-", color="k", lw=1, label="eq. 22: 5.072 - 0.64 L0")
    ax.plot(xs, eq23_text(xs) * mm, "--", color="k", lw=1,
            label="eq. 23, text trend: 5.223 + 0.49 L0")
    ax.plot(xs, (5.223 - 0.49 * xs), ":", color="gray", lw=1, label="eq. 23 as printed")
    if c["stall"] is not None:
        ax.axvline(c["stall"], color="C0", lw=0.8, alpha=0.5)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("hanging load L0 [N]")
    ax.set_ylabel("rod speed [mm/s] (lifting: up +, lowering: down +)")
    ax.set_title("Fig. 11: speed against load (paper trapezoid)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save(fig, "fig11_speed_vs_load.png")
    return written


def _json_ready(x):
    if isinstance(x, dict):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
