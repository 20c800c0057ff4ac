"""Calibration: fit a few effective parameters to a measured load-speed table.

Two fits share the data: the paper's experimental lines, eq. 22 (lifting,
v = 5.072 - 0.64 L0 mm/s) and eq. 23 read with the text's trend (lowering,
v = 5.223 + 0.49 L0 mm/s; see docs/model.md#friction), at L0 = 0..7 N, driven by the
paper's trapezoid; least squares on the speed residuals (scipy).

* the slip law (:func:`fit`): ``actuation_scale`` (the stacks' effective stroke, scales
  d33) and the slip friction slopes ``friction_slope_lift`` and ``friction_slope_lower``;
* the stiction law (:func:`fit_stiction`), on top of that actuation scale (a property of
  the stacks, not of the contact): ``stiction_stiffness`` and ``stiction_slope`` (one slope
  for both directions) to the same speeds, then ``stiction_mu`` so that the holding force
  mu_c N is :data:`HOLDING_OVER_STALL` times the stall load of the tuned trapezoid
  (:func:`tuned_stall_load`: a direct search over trapezoids under the driver limits).

The stored result (``piezo_env/data/calibrated.json``) holds the values, the data, the
residuals and the physics step, and for the stiction law what each value was fitted to;
``python -m piezo_env.calibrate --write`` refits both (``--stiction`` only the second).
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from .physics.driver import DriverLimits, sample_drives
from .physics.drives import Trapezoid, channels_to_electrodes
from .physics.friction import DEFAULT_FRICTION
from .physics.kernel import motor_tables
from .physics.params import (
    CALIBRATION_FILE,
    TABLE1,
    MotorParams,
    calibration_record,
    params_from_record,
)
from .physics.rollout import rollout
from .physics.simulate import DEFAULT_DT, simulate

__all__ = ["DATA_FILE", "FITTED", "STICTION_FITTED", "HOLDING_OVER_STALL", "STALL_SPEED",
           "StallGrid", "LoadSpeedData", "PAPER_DATA", "model_speeds", "fit", "tuned_speeds",
           "tuned_stall_load", "holding_force", "fit_stiction", "main"]

DATA_FILE = CALIBRATION_FILE
FITTED = ("actuation_scale", "friction_slope_lift", "friction_slope_lower")
"""Fitted for the slip law."""
STICTION_FITTED = ("stiction_stiffness", "stiction_slope", "stiction_mu")
"""Fitted for the stiction law (``stiction_mu_max`` stays at ``friction_mu_max``)."""
HOLDING_OVER_STALL = 1.1
"""Holding force over stall load the stiction fit aims at: a PiezoLEGS-class motor holds
about 10 % more than it can lift (its data sheet's holding and stall forces)."""
STALL_SPEED = 5e-5
"""A drive has stalled when its best lifting speed is below this [m/s] (0.05 mm/s, 0.4 %
of the tuned trapezoid's unloaded speed): above the stall the legs flex under a rod that
stays put, and the measured speed is then a few um/s of settling, not motion."""


@dataclass(frozen=True)
class LoadSpeedData:
    """Measured speed magnitudes [m/s] at hanging loads [N], for lifting and lowering."""

    lift_load: tuple = tuple(float(x) for x in range(8))
    lift_speed: tuple = tuple((5.072 - 0.64 * x) * 1e-3 for x in range(8))
    lower_load: tuple = tuple(float(x) for x in range(8))
    lower_speed: tuple = tuple((5.223 + 0.49 * x) * 1e-3 for x in range(8))
    source: str = "paper eq. 22 (lift) and eq. 23 with the text's rising trend (lower)"
    extra: dict = field(default_factory=dict, compare=False)


PAPER_DATA = LoadSpeedData()


def model_speeds(params: MotorParams, data: LoadSpeedData, *, cycles: int = 14,
                 dt: float = DEFAULT_DT, drive: Trapezoid | None = None,
                 friction: str = DEFAULT_FRICTION):
    """Model speed magnitudes [m/s] at the data's loads (mean over the last 5 cycles)."""
    drive = drive or Trapezoid()
    out = []
    for direction, loads in (("lift", data.lift_load), ("lower", data.lower_load)):
        d = Trapezoid(**{**drive.__dict__, "direction": direction})
        res = simulate(params, d, load=np.asarray(loads), duration=cycles / d.frequency, dt=dt,
                       friction=friction)
        sign = 1.0 if direction == "lift" else -1.0
        out.append(sign * res.mean_speed(cycles=5))
    return out[0], out[1]


def fit(data: LoadSpeedData = PAPER_DATA, base: MotorParams = TABLE1, *,
        dt: float = DEFAULT_DT, verbose: int = 0) -> dict:
    """Least-squares fit of FITTED to ``data``; returns the record stored in DATA_FILE."""
    target = np.concatenate([data.lift_speed, data.lower_speed])
    x0 = np.array([getattr(base, f) for f in FITTED])

    def residual(x):
        p = base.replace(**dict(zip(FITTED, x, strict=True)))
        lift, lower = model_speeds(p, data, dt=dt, friction="slip")  # the slip law's fit
        return (np.concatenate([lift, lower]) - target) * 1e3  # mm/s

    sol = scipy.optimize.least_squares(
        residual, x0, x_scale=x0, diff_step=1e-3, bounds=(x0 * 0.2, x0 * 5.0), verbose=verbose
    )
    r = sol.fun
    n_lift = len(data.lift_load)
    return {
        "values": dict(zip(FITTED, map(float, sol.x), strict=True)),
        "base": base.name,
        "data": {k: list(v) if isinstance(v, tuple) else v
                 for k, v in data.__dict__.items() if k != "extra"},
        "residuals_mm_per_s": {"lift": r[:n_lift].tolist(), "lower": r[n_lift:].tolist()},
        "rms_residual_mm_per_s": float(np.sqrt(np.mean(r**2))),
        "dt_s": dt,
        "drive": "paper trapezoid: 24 V, 925 Hz, 90 deg, quarter ramps",
    }


@dataclass(frozen=True)
class StallGrid:
    """The trapezoids of the stall search: every combination of cycle frequency [Hz], ramp
    (0: the slew limit's shortest ramp, 1: half a cycle) and stack phase shift [deg]
    under the driver limits, pairs in antiphase; each run lasts ``duration`` [s] from rest
    and is measured over its last whole cycles after ``measure_from`` of it (the env's
    episode and evaluation)."""

    frequencies: tuple = (400.0, 600.0, 800.0, 1000.0, 1300.0, 1700.0, 2100.0, 2500.0)
    ramps: tuple = (0.0, 0.5, 1.0)
    phases: tuple = (45.0, 70.0, 90.0, 110.0, 135.0, 160.0, 180.0)
    duration: float = 0.02
    measure_from: float = 0.5
    limits: DriverLimits = field(default_factory=DriverLimits)

    def drives(self, params: MotorParams, direction: str = "lift") -> list[Trapezoid]:
        lim = self.limits
        slew = lim.slew_rate(params)
        out = []
        for f, u, ph in itertools.product(self.frequencies, self.ramps, self.phases):
            f = min(f, lim.max_frequency)
            r_min = max(min(0.5, lim.span * f / slew * (1 + 1e-6)), 0.02)
            out.append(Trapezoid(frequency=f, phase_shift_deg=ph, amplitude=lim.span,
                                 offset=lim.voltage_min, direction=direction,
                                 ramp_fraction=min(0.5, r_min + u * (0.5 - r_min))))
        return out


def tuned_speeds(params: MotorParams, loads, friction: str = DEFAULT_FRICTION, *,
                 grid: StallGrid | None = None, dt: float = DEFAULT_DT):
    """The best lifting speed [m/s] over the trapezoids of ``grid`` at each load [N], and
    the best trapezoid per load: every (drive, load) pair is one motor of one batched run
    through the driver limits (clipped, slew-limited, from 0 V)."""
    grid = grid or StallGrid()
    drives = grid.drives(params)
    loads = np.atleast_1d(np.asarray(loads, float))
    n_d, n_l = len(drives), loads.size
    n = int(round(grid.duration / dt))
    ch = sample_drives(drives, grid.limits, params, n, dt)  # (n + 1, D, 4)
    tables = motor_tables(params, float(dt), friction)
    cond = tables.conditions(n_d * n_l, np.tile(loads, n_d), "lift")
    res = rollout(tables, tables.initial_state(n_d * n_l),
                  channels_to_electrodes(np.repeat(ch, n_l, axis=1)), cond, record_every=1,
                  fields=("rod_x",))
    x = np.concatenate([np.zeros((1, n_d * n_l)), res.records["rod_x"]])  # x at k dt
    speed = np.empty((n_d, n_l))
    for i, d in enumerate(drives):  # the last whole cycles of the run's second part
        cycles = max(1, int(np.floor((1.0 - grid.measure_from) * grid.duration * d.frequency
                                     + 1e-9)))
        k0 = int(round(n - cycles / d.frequency / dt))
        speed[i] = (x[n, i * n_l:(i + 1) * n_l] - x[k0, i * n_l:(i + 1) * n_l]) / ((n - k0) * dt)
    best = np.argmax(speed, axis=0)
    return speed[best, np.arange(n_l)], [drives[j] for j in best]


def tuned_stall_load(params: MotorParams, friction: str = DEFAULT_FRICTION, *, step: float = 1.0,
                     fine: float = 0.25, max_load: float = 30.0,
                     grid: StallGrid | None = None, dt: float = DEFAULT_DT) -> dict:
    """Stall load of the tuned trapezoid [N]: the lightest load at which the best lifting
    speed over ``grid`` falls to :data:`STALL_SPEED`, linearly interpolated between the
    bracketing loads of a sweep every ``step`` N refined every ``fine`` N."""
    loads = np.arange(0.0, max_load + 1e-9, step)
    lo = None
    for at in range(0, loads.size, 8):  # coarse sweep, a few loads per batched run
        chunk = loads[at:at + 8]
        v, _ = tuned_speeds(params, chunk, friction, grid=grid, dt=dt)
        below = np.nonzero(v <= STALL_SPEED)[0]
        if below.size:
            j = at + below[0]
            if j == 0:
                return {"stall_load_n": 0.0, "loads_n": [0.0], "speeds_mm_s": [v[0] * 1e3]}
            lo = loads[j - 1]
            break
    if lo is None:
        raise RuntimeError(f"no stall below {max_load} N")
    fl = lo + fine * np.arange(int(round(step / fine)) + 1)
    v, drives = tuned_speeds(params, fl, friction, grid=grid, dt=dt)
    j = int(np.nonzero(v <= STALL_SPEED)[0][0])
    if j == 0:  # the coarse sweep's bracket, measured again: on its lower end
        return {"stall_load_n": float(fl[0]), "loads_n": fl.tolist(),
                "speeds_mm_s": (v * 1e3).tolist()}
    x0, x1, y0, y1 = fl[j - 1], fl[j], v[j - 1] - STALL_SPEED, v[j] - STALL_SPEED
    stall = x0 + y0 * (x1 - x0) / (y0 - y1)
    d = drives[j - 1]
    return {"stall_load_n": float(stall), "loads_n": fl.tolist(),
            "speeds_mm_s": (v * 1e3).tolist(),
            "drive_below_stall": {"frequency_hz": d.frequency, "ramp_fraction": d.ramp_fraction,
                                  "phase_shift_deg": d.phase_shift_deg}}


def holding_force(params: MotorParams, friction_scale: float = 1.0) -> float:
    """Largest hanging weight [N] the stiction law holds at rest (all electrodes at 0 V):
    the four legs share the preload N and each sticks up to mu_c n, so mu_c N."""
    return params.stiction_mu * friction_scale * params.preload


def fit_stiction(data: LoadSpeedData = PAPER_DATA, base: MotorParams | None = None, *,
                 dt: float = DEFAULT_DT, x0=(5e4, 31.25), passes: int = 2,
                 verbose: int = 0, log=print) -> dict:
    """Fit the stiction law on top of ``base`` (default: the stored slip fit, whose
    actuation scale it keeps): least squares of ``stiction_stiffness`` and
    ``stiction_slope`` to ``data`` (the speeds do not depend on mu_c while the contacts
    stay elastic), then ``stiction_mu`` = HOLDING_OVER_STALL x stall / N, the stall
    recomputed with that mu_c (``passes`` times). Returns the record stored under
    'stiction' in DATA_FILE."""
    if base is None:
        base = params_from_record(calibration_record())
    names = STICTION_FITTED[:2]
    x0 = np.asarray(x0, float)
    target = np.concatenate([data.lift_speed, data.lower_speed])
    # a yield level well above the lifting range while the speeds are fitted
    mu_fit = min(0.25, base.stiction_mu_max)
    start = base.replace(stiction_mu=mu_fit)

    def residual(x):
        p = start.replace(**dict(zip(names, x, strict=True)))
        lift, lower = model_speeds(p, data, dt=dt, friction="stiction")
        return (np.concatenate([lift, lower]) - target) * 1e3  # mm/s

    sol = scipy.optimize.least_squares(residual, x0, x_scale=x0, diff_step=1e-3,
                                       bounds=(x0 * 0.05, x0 * 20.0), verbose=verbose)
    p = start.replace(**dict(zip(names, map(float, sol.x), strict=True)))
    stall = None
    for _ in range(passes):
        stall = tuned_stall_load(p, "stiction", dt=dt)
        mu = min(HOLDING_OVER_STALL * stall["stall_load_n"] / p.preload, p.stiction_mu_max)
        log(f"stiction fit: stall {stall['stall_load_n']:.3f} N -> mu_c {mu:.4f}")
        p = p.replace(stiction_mu=float(mu))
    stall = tuned_stall_load(p, "stiction", dt=dt)
    r = residual([getattr(p, f) for f in names])
    n_lift = len(data.lift_load)
    lift_dev = r[:n_lift]
    values = {f: float(getattr(p, f)) for f in STICTION_FITTED}
    hold = holding_force(p)
    return {
        "values": values,
        "fixed": {"stiction_mu_max": p.stiction_mu_max, "actuation_scale": p.actuation_scale},
        "fitted_to": {
            "stiction_stiffness": f"least squares (with stiction_slope) to {data.source}, "
                                  f"loads {data.lift_load[0]}-{data.lift_load[-1]} N; rms "
                                  f"residual {float(np.sqrt(np.mean(r**2))):.3f} mm/s",
            "stiction_slope": "the same least squares (one slope for lifting and lowering)",
            "stiction_mu": f"holding force mu_c N = {HOLDING_OVER_STALL} x the tuned "
                           f"trapezoid's stall load ({stall['stall_load_n']:.2f} N, direct "
                           "search under the driver limits)",
        },
        "residuals_mm_per_s": {"lift": lift_dev.tolist(), "lower": r[n_lift:].tolist()},
        "rms_residual_mm_per_s": float(np.sqrt(np.mean(r**2))),
        "holding_force_n": hold,
        "stall": stall,
        "holding_over_stall": hold / stall["stall_load_n"],
        "dt_s": dt,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"store the fit in {DATA_FILE}")
    ap.add_argument("--stiction", action="store_true",
                    help="refit only the stiction law (on the stored slip fit)")
    args = ap.parse_args(argv)
    if args.stiction:
        rec = dict(calibration_record())
    else:
        rec = fit(verbose=1)
    rec["stiction"] = fit_stiction(base=params_from_record(rec), verbose=1)
    print(json.dumps(rec, indent=2))
    if args.write:
        DATA_FILE.parent.mkdir(exist_ok=True)
        DATA_FILE.write_text(json.dumps(rec, indent=2) + "\n")
        print(f"written {DATA_FILE}")


if __name__ == "__main__":
    main()
