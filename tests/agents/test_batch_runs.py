"""The batched runner's shortcuts leave its measurements as they are, bit for bit: specs
shared by several motors (voltages built once, one drive broadcast to every motor), chunks
of motors, and the unrecorded run up to the earliest window."""

from __future__ import annotations

import numpy as np

from agents.openloop import baselines as bl
from agents.openloop import batch
from agents.openloop.specs import table_spec, trapezoid_spec
from piezo_env.physics.params import calibrated_params

P = calibrated_params()
LIM = bl.DriverLimits()
FIELDS = ("speed", "electrical_power", "mechanical_power", "peak_current", "peak_slew")


def _specs(n):
    rng = np.random.default_rng(5)
    out = []
    for i in range(n):
        f, ph = rng.uniform(400, 2500), rng.uniform(0, 180)
        if i % 2:
            out.append(trapezoid_spec([f, rng.uniform(0, 1), ph], LIM, P))
        else:
            out.append(table_spec(np.r_[f, ph, rng.uniform(0, 24), rng.uniform(0, 30),
                                        rng.uniform(-8, 8, 4)], LIM, 16))
    return out


def _equal(a, b):
    for k in FIELDS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def _per_motor(specs, loads, s, duration, measure_from, record=False):
    """Every motor its own voltages (no sharing)."""
    n = int(round(duration / s.dt))
    volts = bl.drive_voltages(specs, s.direction, s.limits, P, n, s.dt)
    w0 = bl.periodic_window([sp.frequency for sp in specs], n * s.dt, measure_from)
    return bl.run_batch(P, volts, loads, s.direction, w0, dt=s.dt, friction=s.friction,
                        record=record)


def test_shared_specs_measure_as_per_motor_voltages(monkeypatch):
    monkeypatch.setattr(batch, "CHUNK", 16)  # several chunks, some of one drive only
    s = bl.SweepSettings(loads=(0.0,), direction="lower", friction="slip")
    base = _specs(5)
    specs = [base[i % 5] for i in range(18)] + [base[0]] * 20
    loads = np.linspace(0.0, 6.0, len(specs))
    _equal(bl._evaluate_specs(P, specs, loads, s, duration=0.004, measure_from=0.6),
           _per_motor(specs, loads, s, 0.004, 0.6))


def test_unrecorded_start_measures_as_the_recorded_run():
    s = bl.SweepSettings(loads=(0.0,), direction="lift")
    specs = _specs(6) + [bl.PAPER, bl.SINUSOID]
    loads = np.linspace(0.0, 6.0, len(specs))
    rec = _per_motor(specs, loads, s, 0.01, 0.6, record=True)  # recorded from step 0
    _equal(_per_motor(specs, loads, s, 0.01, 0.6), rec)
    assert rec.rod_x.shape == (801, len(specs))
