"""Model against paper: ``python -m piezo_env.validate [--json PATH] [--plots DIR]``.

Prints one table (quantity, model with the raw Table 1 set, model with the calibrated set,
paper value, source) and writes the paper's figures with matplotlib (Agg):

* ``fig05_free_tip_trajectory.png``: free leg (no rod), steady cycle of the paper
  trapezoid, from the FULL coupled-field FEM (:meth:`LegFEM.newmark`, Newmark average
  acceleration as the paper, dt = 1.25 us), with the quasi-static rhombus (the static
  FEM response to each voltage sample) drawn for reference.
* ``fig09_loaded_tip_trajectory.png``: the same leg under 25 N axial and 2.5 N shear.
  Our reading of Fig. 8: the forces act as rectangles during the half cycle the leg is in
  contact, i.e. while its free axial extension is above its cycle mean; the axial force
  compresses the leg (-x of the leg), the shear opposes the tip's transverse motion in that
  half (the rod resists the driving tip). Full FEM as for Fig. 5.
* ``fig06_tip_velocity.png``: tip transverse velocity over a cycle: free leg (full FEM,
  central differences), leg 1 inside the unloaded motor (reduced model), and the rod.
* ``fig11_speed_vs_load.png``: rod speed against hanging load, lifting and lowering,
  calibrated and raw sets, with eq. 22 and eq. 23 drawn (eq. 23 with the text's rising
  trend, v = 5.223 + 0.49 L0; the printed sign dotted; see docs/model.md#friction).

Motor numbers come from :func:`piezo_env.physics.simulate` at its default physics step,
every load batched across motors in one call per (set, direction), 14 cycles with the
speed averaged over the last 5 (as the calibration). :func:`run_validation` returns the
same dict that ``--json`` writes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from .calibrate import PAPER_DATA
from .physics.backends import get_backend
from .physics.drives import PAPER_TRAPEZOID
from .physics.element import LegFEM
from .physics.kernel import motor_tables
from .physics.params import TABLE1, MotorParams, calibrated_params, calibration_record
from .physics.reduction import discretise, reduce_leg
from .physics.simulate import DEFAULT_DT, simulate

SWEEP_CYCLES = 14
"""Drive cycles per speed run [-] (as :func:`piezo_env.calibrate.model_speeds`)."""
MEAN_CYCLES = 5
"""Cycles the mean speed is taken over, at the end of the run [-]."""
FEM_DT = DEFAULT_DT / 10
"""Step of the full-FEM Newmark runs [s]."""
FEM_CYCLES = 3
"""Cycles of the free-leg FEM runs; the last one is reported (the leg settles in ~0.1 ms)."""
REPORT_LOADS = tuple(float(x) for x in range(8))
"""Loads of the speed table [N]: 0, 1, ..., 7."""
SLOPE_LOADS = 7
"""The slopes are least-squares fits over the first 7 report loads (0..6 N)."""
STALL_EXTRA_LOADS = (7.5, 8.0, 8.5, 9.0, 10.0, 12.0)
"""Loads added to the lifting sweep to bracket the stall [N]."""
FIG9_AXIAL_N = 25.0
FIG9_SHEAR_N = 2.5

PAPER = {
    "f1_hz": (77e3, "text: 'around 77 kHz'"),
    "tip_transverse_amplitude_m": (1.24e-6, "Fig. 5 / text: max transverse ~1.24 um"),
    "unloaded_speed_mps": (4.59e-3, "text: ~4.59 mm/s (= 4 x 1.24 um x 925 Hz)"),
    "lift_slope_mps_per_n": (-0.64e-3, "eq. 22"),
    "lower_slope_mps_per_n": (0.49e-3, "eq. 23 magnitude, text trend"),
    "stall_load_lift_n": (5.072 / 0.64, "eq. 22 extrapolated to v = 0"),
}


def eq22(load):
    """Paper eq. 22, lifting speed [m/s] at load [N]."""
    return (5.072 - 0.64 * np.asarray(load, float)) * 1e-3


def eq23_text(load):
    """Paper eq. 23 with the text's rising trend, lowering speed magnitude [m/s]."""
    return (5.223 + 0.49 * np.asarray(load, float)) * 1e-3


# --------------------------------------------------------------------------- free leg
def _leg1(drive, t):
    """Electrode voltages (upper, lower) of leg 1 at times t, (nt, 2) [V]."""
    return drive.electrodes(t)[..., 0:2]


def quasi_static_tip(fem: LegFEM, voltages) -> np.ndarray:
    """Static FEM tip (axial, transverse) for each voltage pair (..., 2): the ideal rhombus."""
    per_volt = fem.tip(np.linalg.solve(fem.K, fem.piezo_load).T)  # (2 volts, 2 tip)
    return np.asarray(voltages, float) @ per_volt


def contact_window(drive=PAPER_TRAPEZOID, params: MotorParams = TABLE1):
    """(phase_on, phase_off) of leg 1's contact half cycle: free axial tip extension above
    its cycle mean (our reading of Fig. 8), from the quasi-static response (which the
    dynamic one follows with a lag of ~beta, a few hundredths of a cycle)."""
    fem = LegFEM(params)
    ph = (np.arange(4096) + 0.5) / 4096
    a = quasi_static_tip(fem, _leg1(drive, ph / drive.frequency))[:, 0]
    above = a > a.mean()
    up = np.flatnonzero(above & ~np.roll(above, 1))
    down = np.flatnonzero(~above & np.roll(above, 1))
    if up.size != 1 or down.size != 1:
        raise RuntimeError("the axial tip path does not cross its mean twice per cycle")
    return float(ph[up[0]] - 0.5 / 4096), float(ph[down[0]] - 0.5 / 4096)


def fig8_forces(t, drive, window, axial=FIG9_AXIAL_N, shear=FIG9_SHEAR_N, shear_sign=-1.0):
    """Tip forces (axial, transverse) [N] at t: rectangles during the contact window."""
    ph = np.mod(np.asarray(t, float) * drive.frequency, 1.0)
    on, off = window
    inside = (ph >= on) & (ph < off) if on < off else (ph >= on) | (ph < off)
    f = np.zeros(ph.shape + (2,))
    f[..., 0] = np.where(inside, -axial, 0.0)
    f[..., 1] = np.where(inside, shear_sign * shear, 0.0)
    return f


def free_leg_response(params: MotorParams, drive=PAPER_TRAPEZOID, *, cycles=FEM_CYCLES,
                      dt=FEM_DT, forces=None) -> dict:
    """Full-FEM (Newmark) response of one leg (leg 1) to the drive.

    forces: None (free leg) or callable t -> (nt, 2) tip forces [N]. Returns t [s], phase,
    voltages (nt, 2), tip (nt, 2) [m] (axial, transverse), tip transverse velocity
    (nt,) [m/s], the quasi-static tip, and a mask of the last cycle.
    """
    fem = LegFEM(params)
    nt = int(round(cycles / drive.frequency / dt)) + 1
    t = np.arange(nt) * dt
    v = _leg1(drive, t)
    f = None if forces is None else forces(t)
    x = fem.newmark(dt, v, f)
    tip = fem.tip(x)
    vel = np.gradient(tip[:, 1], dt)
    last = t >= t[-1] - 1.0 / drive.frequency + 0.5 * dt
    return {"t": t, "phase": np.mod(t * drive.frequency, 1.0), "voltages": v, "tip": tip,
            "tip_velocity": vel, "quasi_static": quasi_static_tip(fem, v), "last": last,
            "forces": f}


def _half_pp(x) -> float:
    return float(0.5 * (np.max(x) - np.min(x)))


def rhombus_metrics(resp: dict) -> dict:
    """Shape of the free tip path over its last cycle: corners and fit to the rhombus."""
    sel = resp["last"]
    a, y = resp["tip"][sel, 0], resp["tip"][sel, 1]
    qa, qy = resp["quasi_static"][sel, 0], resp["quasi_static"][sel, 1]
    amp_y, amp_a = _half_pp(y), _half_pp(a)
    i_amax = int(np.argmax(a))
    i_ymax, i_ymin = int(np.argmax(y)), int(np.argmin(y))
    mid_a = 0.5 * (a.max() + a.min())
    return {
        # transverse position at the axial maximum, relative to the transverse amplitude
        "transverse_at_axial_max_rel": float((y[i_amax] - y.mean()) / amp_y),
        # axial position at the transverse extremes, relative to the axial amplitude
        "axial_at_transverse_max_rel": float((a[i_ymax] - mid_a) / amp_a),
        "axial_at_transverse_min_rel": float((a[i_ymin] - mid_a) / amp_a),
        "corr_axial_with_rhombus": float(np.corrcoef(a, qa)[0, 1]),
        "corr_transverse_with_rhombus": float(np.corrcoef(y, qy)[0, 1]),
    }


def reduced_vs_fem(params: MotorParams, drive=PAPER_TRAPEZOID, *, dt=DEFAULT_DT, sub=10,
                   cycles=FEM_CYCLES, forces=None) -> dict:
    """RMS tip error of the reduced discrete leg (step dt) against the full FEM Newmark at
    dt/sub, over the last cycle, relative to the FEM half peak-to-peak per component.
    Both see the same input: the dt-samples of voltages and forces, linear in between."""
    fem = LegFEM(params)
    d = discretise(reduce_leg(fem), dt)
    n = int(round(cycles / drive.frequency / dt))
    tc = np.arange(n + 1) * dt
    vc = _leg1(drive, tc)
    fc = np.zeros((n + 1, 2)) if forces is None else forces(tc)
    s = np.zeros(d.A.shape[0])
    red = np.empty((n + 1, 2))
    red[0] = 0.0
    for k in range(n):  # the reduced leg stepped in numpy with its own matrices
        s = (d.A @ s + d.BV0 @ vc[k] + d.BV1 @ vc[k + 1] + d.BF0 @ fc[k] + d.BF1 @ fc[k + 1])
        red[k + 1] = d.out[:, :2].T @ s
    tf = np.arange(n * sub + 1) * (dt / sub)
    vf = np.stack([np.interp(tf, tc, vc[:, j]) for j in range(2)], axis=1)
    ff = np.stack([np.interp(tf, tc, fc[:, j]) for j in range(2)], axis=1)
    full = fem.tip(fem.newmark(dt / sub, vf, ff))[::sub]
    last = tc >= tc[-1] - 1.0 / drive.frequency + 0.5 * dt
    err = red[last] - full[last]
    amp = np.array([_half_pp(full[last, 0]), _half_pp(full[last, 1])])
    rms = np.sqrt(np.mean(err**2, axis=0)) / amp
    return {"rms_rel_axial": float(rms[0]), "rms_rel_transverse": float(rms[1]),
            "t": tc, "reduced": red, "full": full}


# --------------------------------------------------------------------------- motor runs
def speed_sweep(params: MotorParams, direction: str, loads, *, dt=DEFAULT_DT,
                cycles=SWEEP_CYCLES, friction="slip", drive=PAPER_TRAPEZOID):
    """One batched simulate over ``loads``; returns (SimResult, signed mean speed [m/s])."""
    d = dataclasses.replace(drive, direction=direction)
    res = simulate(params, d, load=np.asarray(loads, float), duration=cycles / d.frequency,
                   dt=dt, friction=friction)
    return res, res.mean_speed(cycles=MEAN_CYCLES)


def stall_load(params: MotorParams, loads, speeds, *, rounds=2, points=9,
               dt=DEFAULT_DT) -> float | None:
    """Load [N] where the lifting speed crosses zero: bracket it in (loads, speeds), refine
    the bracket by batched simulation on ``points`` loads ``rounds`` times, then
    interpolate linearly inside the last bracket. None when the sweep does not cross."""
    loads = np.asarray(loads, float)
    speeds = np.asarray(speeds, float)
    order = np.argsort(loads)
    loads, speeds = loads[order], speeds[order]
    for r in range(rounds + 1):
        neg = np.flatnonzero(speeds <= 0.0)
        if neg.size == 0 or neg[0] == 0:
            return None if neg.size == 0 else float(loads[0])
        i = neg[0]
        lo, hi = loads[i - 1], loads[i]
        if r == rounds:
            s_lo, s_hi = speeds[i - 1], speeds[i]
            return float(lo + (hi - lo) * s_lo / (s_lo - s_hi))
        loads = np.linspace(lo, hi, points)
        _, speeds = speed_sweep(params, "lift", loads, dt=dt)
    return None  # pragma: no cover


def energy_balance(params: MotorParams, loads, *, direction="lift", friction="slip",
                   dt=DEFAULT_DT, warm_cycles=10, cycles=10, drive=PAPER_TRAPEZOID,
                   backend: str | None = None) -> dict:
    """Energy bookkeeping over ``cycles`` steady cycles (after ``warm_cycles``) [J], (M,).

    electrical in = mechanical out L0 * dx + damping + friction + change of stored energy;
    stored: leg modal energy 0.5 sum(q'^2 + w^2 q^2), capacitive 0.5 V^T C_clamped V per
    leg, rod kinetic 0.5 (m_rod + L0/g) v^2, contact springs n^2/(2 k_c), and the roller
    preload's potential N z (z: the rod's normal position, from any leg in contact,
    z = a - n/k_c). For LuGre the bristle energy is not separated (it is counted in the
    friction term); whole cycles keep it and the other stored terms small.
    ``residual_rel`` = (in - out - losses - stored change) / in. ``backend``: the physics
    backend's name (default: the default backend).
    """
    step = get_backend(backend).step
    model = motor_tables(params, float(dt), friction)
    loads = np.asarray(loads, float)
    m = loads.size
    d = dataclasses.replace(drive, direction=direction)
    cond = model.conditions(m, loads, direction)
    state = model.initial_state(m)
    period = 1.0 / d.frequency
    n_warm = int(round(warm_cycles * period / dt))
    n_meas = int(round(cycles * period / dt))
    r = model.r
    w2 = model.disc.stiffness
    cap = model.leg.clamped_capacitance
    kc = params.contact_stiffness

    def stored(st, v, tip_axial, normal):
        q, qd = st.legs[..., :r], st.legs[..., r:]
        e_leg = 0.5 * (qd**2 + w2 * q**2).sum(axis=(1, 2))
        ve = v.reshape(m, 4, 2)
        e_cap = 0.5 * np.einsum("mli,ij,mlj->m", ve, cap, ve)
        e_rod = 0.5 * cond.mass * st.rod_v**2
        e_con = (normal**2).sum(axis=1) / (2.0 * kc)
        j = np.argmax(normal, axis=1)
        rows = np.arange(m)
        z = tip_axial[rows, j] - normal[rows, j] / kc
        return {"leg": e_leg, "capacitive": e_cap, "rod_kinetic": e_rod,
                "contact": e_con, "preload": cond.preload * z}

    acc = {k: np.zeros(m) for k in ("electrical", "damping", "friction")}
    v_prev = np.broadcast_to(d.electrodes(0.0), (m, 8))
    s0 = x0 = out = None
    for k in range(1, n_warm + n_meas + 1):
        v_next = np.broadcast_to(d.electrodes(k * dt), (m, 8))
        state, out = step(model, state, v_prev, v_next, cond)
        v_prev = v_next
        if k == n_warm:
            s0 = stored(state, v_prev, out.tip[..., 0], out.normal)
            x0 = state.rod_x.copy()
        elif k > n_warm:
            acc["electrical"] += out.electrical_power * dt
            acc["damping"] += out.damping_power * dt
            acc["friction"] += out.friction_power * dt
    s1 = stored(state, v_prev, out.tip[..., 0], out.normal)
    d_stored = {k: s1[k] - s0[k] for k in s0}
    mech = loads * (state.rod_x - x0)
    d_total = sum(d_stored.values())
    resid = acc["electrical"] - (mech + acc["damping"] + acc["friction"] + d_total)
    return {"electrical": acc["electrical"], "mechanical": mech, "damping": acc["damping"],
            "friction": acc["friction"], "stored_change": d_total, "stored_terms": d_stored,
            "residual_rel": resid / acc["electrical"],
            "speed": (state.rod_x - x0) / (n_meas * dt)}


def capacitances(params: MotorParams) -> dict:
    """Capacitance of one driver channel (two stacks, of two legs, in parallel) [F].

    clamped: FEM clamped electrode capacitance (= eps^S w h / L per stack); free: FEM
    electrode capacitance with the leg free to deform and the other stack at 0 V,
    C_clamped + P^T K^-1 P; free_stack: an isolated free stack, eps^T w h / L."""
    fem = LegFEM(params)
    c_cl = fem.clamped_capacitance
    c_free = c_cl + fem.piezo_load.T @ np.linalg.solve(fem.K, fem.piezo_load)
    return {"clamped": float(2 * c_cl[0, 0]), "free": float(2 * c_free[0, 0]),
            "free_stack": float(2 * params.stack_capacitance_free),
            "k2_effective_bimorph": float(1.0 - c_cl[0, 0] / c_free[0, 0])}


def _slope(loads, speeds, n=SLOPE_LOADS) -> float:
    return float(np.polyfit(np.asarray(loads[:n]), np.asarray(speeds[:n]), 1)[0])


def _motor_set(params: MotorParams) -> dict:
    """Speed table, slopes, stall, power and efficiency of one parameter set."""
    loads = np.array(REPORT_LOADS)
    lift_loads = np.concatenate([loads, STALL_EXTRA_LOADS])
    res_l, v_lift_all = speed_sweep(params, "lift", lift_loads)
    res_d, v_lower = speed_sweep(params, "lower", loads)
    v_lift = v_lift_all[: loads.size]
    lower_mag = -v_lower
    p_el = res_l.mean("electrical_power", MEAN_CYCLES)
    p_mech = lift_loads * v_lift_all
    i0, i4 = 0, int(np.flatnonzero(lift_loads == 4.0)[0])
    return {
        "loads_n": loads.tolist(),
        "lift": v_lift.tolist(),
        "lower": lower_mag.tolist(),
        "lift_slope": _slope(loads, v_lift),
        "lower_slope": _slope(loads, lower_mag),
        "stall": stall_load(params, lift_loads, v_lift_all),
        "electrical_power": {"0": float(p_el[i0]), "4": float(p_el[i4])},
        "mechanical_power": {"0": float(p_mech[i0]), "4": float(p_mech[i4])},
        "efficiency": {"0": float(p_mech[i0] / p_el[i0]), "4": float(p_mech[i4] / p_el[i4])},
        "lift_result": res_l,
        "lower_result": res_d,
    }


# --------------------------------------------------------------------------- the run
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
    for friction, direction, loads in (("slip", "lift", (0.0, 4.0)), ("slip", "lower", (0.0, 4.0)),
                                       ("coulomb", "lift", (0.0, 4.0)),
                                       ("lugre", "lift", (0.0, 4.0))):
        eb = energy_balance(cal, loads, direction=direction, friction=friction)
        for ld, e in zip(loads, eb["residual_rel"], strict=True):
            energy[f"{friction}_{direction}_{ld:g}N"] = float(e)

    caps = {name: capacitances(p) for name, p in (("raw", raw), ("calibrated", cal))}
    rec = calibration_record()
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
        "calibration": {
            "rms_residual_mm_per_s": rec["rms_residual_mm_per_s"],
            "residuals_mm_per_s": rec["residuals_mm_per_s"],
            "data_source": PAPER_DATA.source,
            "dt_s": rec["dt_s"],
        },
        "params": {
            "set": "calibrated",
            "calibrated": _params_dict(cal),
            "raw": _params_dict(raw),
        },
        "physics_dt_s": DEFAULT_DT,
        "friction_law": "slip",
    }
    if plots_dir is not None:
        result["figures"] = _plots(Path(plots_dir), free, loaded, window, sets)
    result["wall_time_s"] = time.perf_counter() - t_start
    return _json_ready(result)


def _params_dict(p: MotorParams) -> dict:
    d = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name != "provenance"}
    d["provenance"] = [list(x) for x in p.provenance]
    return d


# --------------------------------------------------------------------------- the table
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
         "slip/coulomb/lugre, 10 cycles; (in-out)/in"),
        ("calibration rms residual [mm/s]", na, f(r["calibration"]["rms_residual_mm_per_s"]),
         na, "stored fit vs eq. 22/23 lines, 0-7 N"),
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
