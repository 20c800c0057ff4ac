"""simulate() rejects bad input up front with an error naming the argument and its range.

Each case was a traceback, a silent coercion or a late failure before these checks; the
expected outcome is the documented range in simulate's docstring.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_env.physics import TABLE1, Trapezoid, simulate
from piezo_env.physics.simulate import RECORD_LIMIT_BYTES


@pytest.mark.parametrize("kw, err, word", [
    ({"duration": 5e-6}, ValueError, "duration"),          # shorter than half a step
    ({"duration": 0.0}, ValueError, "duration"),
    ({"duration": float("nan")}, ValueError, "duration"),
    ({"duration": "0.01"}, TypeError, "duration"),
    ({"dt": 0.02, "duration": 0.01}, ValueError, "dt"),    # a step longer than the run
    ({"dt": -1e-6}, ValueError, "dt"),
    ({"record_every": 10**6, "duration": 1e-3}, ValueError, "record_every"),
    ({"record_every": 0}, ValueError, "record_every"),
    ({"record_every": 2.5}, ValueError, "record_every"),
    ({"load": []}, ValueError, "load"),
    ({"load": [[1.0, 2.0]]}, ValueError, "load"),
    ({"load": "heavy"}, TypeError, "load"),
    ({"n_motors": 0}, ValueError, "n_motors"),
    ({"n_motors": 2.7}, ValueError, "n_motors"),
    ({"n_motors": "2"}, ValueError, "n_motors"),
    ({"n_motors": -3}, ValueError, "n_motors"),
    ({"n_motors": 3, "load": [1.0, 2.0]}, ValueError, "load"),
    ({"params": {"d33": 1e-8}}, TypeError, "params"),
    ({"params": "paper"}, TypeError, "params"),
    ({"drive": "trapezoid"}, TypeError, "drive"),
    ({"electrodes": np.zeros(8)}, TypeError, "electrodes"),
    ({"friction": "sticky"}, ValueError, "friction"),
    ({"backend": "cuda"}, ValueError, "backend"),
])
def test_bad_input_names_the_argument(kw, err, word):
    with pytest.raises(err, match=word):
        simulate(**{"duration": 1e-3, **kw})


def test_params_by_name():
    res = simulate("table1", duration=2e-4)
    ref = simulate(TABLE1, duration=2e-4)
    np.testing.assert_array_equal(res.rod_x, ref.rod_x)


def test_oversized_recording_is_refused_before_any_work(monkeypatch):
    import sys

    sim = sys.modules["piezo_env.physics.simulate"]

    def no_work(*a, **k):
        raise AssertionError("the model was built before the size check")

    monkeypatch.setattr(sim, "motor_tables", no_work)
    with pytest.raises(ValueError, match="GiB"):
        simulate(load=np.zeros(4096), duration=1.0, record_every=1)
    assert RECORD_LIMIT_BYTES >= 2**30


@pytest.mark.parametrize("cycles", [0, -1, 2.5])
def test_mean_speed_needs_whole_cycles(cycles):
    res = simulate(drive=Trapezoid(), duration=0.005)
    with pytest.raises(ValueError, match="cycles"):
        res.mean_speed(cycles=cycles)


def test_mean_speed_of_a_run_shorter_than_the_cycles():
    res = simulate(drive=Trapezoid(), duration=0.002)
    with pytest.raises(ValueError, match="shorter"):
        res.mean_speed(cycles=5)
