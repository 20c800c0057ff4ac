"""The leg alone against the paper's figures: the free tip path (Fig. 5) from the full FEM,
the leg under the Fig. 8 forces (Fig. 9), the rhombus shape and the reduced leg against the
full FEM.

Free leg (no rod), steady cycle of the paper trapezoid, from the FULL coupled-field FEM
(:meth:`LegFEM.newmark`, Newmark average acceleration as the paper, dt = 1.25 us), with the
quasi-static rhombus (the static FEM response to each voltage sample) for reference. Our
reading of Fig. 8: the forces act as rectangles during the half cycle the leg is in
contact, i.e. while its free axial extension is above its cycle mean; the axial force
compresses the leg (-x of the leg), the shear opposes the tip's transverse motion in that
half (the rod resists the driving tip).
"""

from __future__ import annotations

import numpy as np

from ..physics.drives import PAPER_TRAPEZOID
from ..physics.element import LegFEM
from ..physics.params import TABLE1, MotorParams
from ..physics.reduction import discretise, reduce_leg
from ..physics.simulate import DEFAULT_DT

__all__ = ["FEM_DT", "FEM_CYCLES", "FIG9_AXIAL_N", "FIG9_SHEAR_N", "quasi_static_tip",
    "contact_window", "fig8_forces", "free_leg_response", "rhombus_metrics", "reduced_vs_fem"]

FEM_DT = DEFAULT_DT / 10
"""Step of the full-FEM Newmark runs [s]."""
FEM_CYCLES = 3
"""Cycles of the free-leg FEM runs; the last one is reported (the leg settles in ~0.1 ms)."""
FIG9_AXIAL_N = 25.0
FIG9_SHEAR_N = 2.5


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
