"""Calibration: fit a few effective parameters to a measured load-speed table.

Fitted: ``actuation_scale`` (active fraction of the stacks, scales d33) and the slip
friction slopes ``friction_slope_lift`` and ``friction_slope_lower``. Data (default): the
paper's experimental lines, eq. 22 (lifting, v = 5.072 - 0.64 L0 mm/s) and eq. 23 read with
the text's trend (lowering, v = 5.223 + 0.49 L0 mm/s; see docs/model.md#friction), at L0 = 0..7 N,
driven by the paper's trapezoid. Least squares on the speed residuals (scipy).

The stored result (``piezo_env/data/calibrated.json``) holds the values, the data, the
residuals and the physics step; ``python -m piezo_env.calibrate --write`` refits it.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from .physics.drives import Trapezoid
from .physics.params import (
    CALIBRATION_FILE,
    TABLE1,
    MotorParams,
)
from .physics.simulate import DEFAULT_DT, simulate

__all__ = ["DATA_FILE", "FITTED", "LoadSpeedData", "PAPER_DATA", "model_speeds", "fit", "main"]

DATA_FILE = CALIBRATION_FILE
FITTED = ("actuation_scale", "friction_slope_lift", "friction_slope_lower")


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
                 dt: float = DEFAULT_DT, drive: Trapezoid | None = None):
    """Model speed magnitudes [m/s] at the data's loads (mean over the last 5 cycles)."""
    drive = drive or Trapezoid()
    out = []
    for direction, loads in (("lift", data.lift_load), ("lower", data.lower_load)):
        d = Trapezoid(**{**drive.__dict__, "direction": direction})
        res = simulate(params, d, load=np.asarray(loads), duration=cycles / d.frequency, dt=dt)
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
        lift, lower = model_speeds(p, data, dt=dt)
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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"store the fit in {DATA_FILE}")
    args = ap.parse_args(argv)
    rec = fit(verbose=1)
    print(json.dumps(rec, indent=2))
    if args.write:
        DATA_FILE.parent.mkdir(exist_ok=True)
        DATA_FILE.write_text(json.dumps(rec, indent=2) + "\n")
        print(f"written {DATA_FILE}")


if __name__ == "__main__":
    main()
