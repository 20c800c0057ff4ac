"""Microstep playback near the driver's cap converges as the physics step is refined.

Oracle: convergence. The rod's mean speed over 20-40 ms of constant actions on
PiezoLegsPosition-v0 (Delta table, 100 mA slew limit, calibrated motor) at the default
12.5 us step and at 3.125 us (two halvings) agree to within 1 % of the top speed at that
load, for an action below the top (0.9), at the top (0.98) and at the largest rate (1.0),
where the slew-limited gait collapses. Sampling the outputs only at the physics step gave
8.6 mm/s at 12.5 us and 1.2 mm/s at 3.1 us for the largest rate at 0 N.
"""

import numpy as np
import pytest

from agents.closedloop.evaluate import MoveCase, run_cases

ACTIONS = (0.9, 0.98, 1.0)


def _speeds(load: float, dt: float) -> np.ndarray:
    cases = [MoveCase(2e-4, load)] * len(ACTIONS)
    res = run_cases(lambda obs: np.array([[a] for a in ACTIONS]), "PiezoLegsPosition-v0",
                    cases, record=True,
                    env_kwargs={"physics_dt": dt, "episode_duration": 0.04})
    x, t = res.trace["position_m"], res.trace["t"]
    k1, k2 = np.searchsorted(t, [0.02 - 1e-9, 0.04 - 1e-9])
    return (x[k2] - x[k1]) / (t[k2] - t[k1])


@pytest.mark.parametrize("load", [0.0, 4.0])
def test_speed_at_the_top_rates_converges_with_the_step(load):
    coarse, fine = _speeds(load, 12.5e-6), _speeds(load, 3.125e-6)
    top = fine.max()
    assert top > 4e-3  # the motor walks (4.7 mm/s at 4 N, 8.1 at 0 N)
    np.testing.assert_allclose(coarse, fine, rtol=0, atol=0.01 * top)
    # the largest rate is slower than the top: the gait collapses above about 0.98
    assert fine[2] < 0.2 * fine[1]
