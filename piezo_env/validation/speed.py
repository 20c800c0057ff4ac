"""The motor's speed against load (paper eqs. 22, 23, Fig. 11) and the lifting stall load.

Motor numbers come from :func:`piezo_env.physics.simulate` at its default physics step,
every load batched across motors in one call per (set, direction), 14 cycles with the
speed averaged over the last 5 (as the calibration).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..physics.drives import PAPER_TRAPEZOID
from ..physics.friction import DEFAULT_FRICTION
from ..physics.params import MotorParams
from ..physics.simulate import DEFAULT_DT, simulate

__all__ = ["SWEEP_CYCLES", "MEAN_CYCLES", "REPORT_LOADS", "SLOPE_LOADS", "STALL_EXTRA_LOADS",
    "eq22", "eq23_text", "speed_sweep", "stall_load"]

SWEEP_CYCLES = 14
"""Drive cycles per speed run [-] (as :func:`piezo_env.calibrate.model_speeds`)."""
MEAN_CYCLES = 5
"""Cycles the mean speed is taken over, at the end of the run [-]."""
REPORT_LOADS = tuple(float(x) for x in range(8))
"""Loads of the speed table [N]: 0, 1, ..., 7."""
SLOPE_LOADS = 7
"""The slopes are least-squares fits over the first 7 report loads (0..6 N)."""
STALL_EXTRA_LOADS = (7.5, 8.0, 8.5, 9.0, 10.0, 12.0)
"""Loads added to the lifting sweep to bracket the stall [N]."""


def eq22(load):
    """Paper eq. 22, lifting speed [m/s] at load [N]."""
    return (5.072 - 0.64 * np.asarray(load, float)) * 1e-3


def eq23_text(load):
    """Paper eq. 23 with the text's rising trend, lowering speed magnitude [m/s]."""
    return (5.223 + 0.49 * np.asarray(load, float)) * 1e-3


def speed_sweep(params: MotorParams, direction: str, loads, *, dt=DEFAULT_DT,
                cycles=SWEEP_CYCLES, friction=DEFAULT_FRICTION, drive=PAPER_TRAPEZOID):
    """One batched simulate over ``loads``; returns (SimResult, signed mean speed [m/s])."""
    d = dataclasses.replace(drive, direction=direction)
    res = simulate(params, d, load=np.asarray(loads, float), duration=cycles / d.frequency,
                   dt=dt, friction=friction)
    return res, res.mean_speed(cycles=MEAN_CYCLES)


def stall_load(params: MotorParams, loads, speeds, *, rounds=2, points=9,
               dt=DEFAULT_DT, friction: str = DEFAULT_FRICTION) -> float | None:
    """Load [N] where the lifting speed crosses zero: bracket it in (loads, speeds), refine
    the bracket by batched simulation on ``points`` loads ``rounds`` times, then
    interpolate linearly inside the last bracket. None when the sweep does not cross
    (with stiction the speed stops at zero between the stall and the holding force)."""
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
        _, speeds = speed_sweep(params, "lift", loads, dt=dt, friction=friction)
    return None  # pragma: no cover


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
