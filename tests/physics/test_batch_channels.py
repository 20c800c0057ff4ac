"""Many drives sampled at once (:func:`piezo_env.physics.drives.batch_channels`, compiled
and numpy forms) against each drive's own ``channels``, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_env.physics import compiled
from piezo_env.physics.drives import (
    Delta,
    Rhomb,
    Sinusoid,
    Trapezoid,
    WaveformTable,
    batch_channels,
)


def _drives():
    rng = np.random.default_rng(1)
    out = []
    for i in range(60):
        f, ph = float(rng.uniform(300, 2500)), float(rng.uniform(-180, 180))
        d = ("lift", "lower")[i % 2]
        out += [Trapezoid(frequency=f, phase_shift_deg=ph, direction=d,
                          ramp_fraction=float(rng.uniform(0.02, 0.5)), amplitude=24.0),
                Sinusoid(frequency=f, phase_shift_deg=ph, direction=d, offset=-1.5),
                WaveformTable(frequency=f, phase_shift_deg=ph, direction=d,
                              samples=rng.uniform(0, 24, 16)),
                WaveformTable(frequency=int(f), phase_shift_deg=int(ph), pair_shift_deg=170,
                              direction=d, samples=rng.uniform(-3, 24, 7))]
    # whole cycles at sample times (phases of exactly 0, 1/4, 1/2 ...) and other kinds
    out += [Trapezoid(frequency=1000.0), WaveformTable(frequency=2000, samples=np.arange(16.0)),
            Rhomb(frequency=800.0, direction="lower"), Delta(frequency=925.0)]
    return out


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint64)


@pytest.mark.parametrize("numba", [True, False])
def test_batch_channels_equal_each_drive_bit_for_bit(numba, monkeypatch):
    if not numba:  # the numpy forms (the reference where numba is missing)
        monkeypatch.setattr(compiled, "_trapezoid_channels", None)
        monkeypatch.setattr(compiled, "_table_channels", None)
    drives = _drives()
    t = np.concatenate([np.arange(1601) * 12.5e-6, np.arange(101) / 1000.0])
    ref = np.stack([d.channels(t) for d in drives], axis=1)
    np.testing.assert_array_equal(_bits(batch_channels(drives, t)), _bits(ref))
    one = [d for d in drives if type(d) is Trapezoid]  # a single kind: no regrouping
    np.testing.assert_array_equal(_bits(batch_channels(one, t)),
                                  _bits(np.stack([d.channels(t) for d in one], axis=1)))
