"""agents.studies.step_length: the Delta step under a hanging weight.

Oracle: the hand-over closed form. A pair carrying the rod is strained by c L (c the static
sag per newton of the rod on one pair), the other pair lands unstrained and walks beside
it, so each of the two hand-overs of a cycle costs the stroke c L, and a table played
slowly moves the rod by s(L) = s0 - 2 c L lifting and -(s0 + 2 c L) lowering. s0 and c
are measured separately (the unloaded step, the sag at rest), so the test checks that
the simulated walk is this mechanism and nothing else (no creep, no slip at the stops).
"""

import numpy as np
import pytest

from agents.studies import step_length as sl

LOADS = (0.0, 2.0, 4.0, 6.0)


@pytest.fixture(scope="module")
def quasi_static():
    return sl.quasi_static_steps(LOADS)


def test_the_rod_on_one_pair_sags_linearly_with_the_load():
    # linear elastic contacts and legs: sag / L the same at every load (to 0.5 %); the
    # contact element alone gives 1 / (sigma0 N), the legs' bending adds to it in series
    from piezo_env.physics.params import calibrated_params

    res = sl.one_pair_sag([1.0, 3.0, 6.0])
    per_newton = -res["sag_m"] / np.array([1.0, 3.0, 6.0])
    np.testing.assert_allclose(per_newton, res["compliance_m_per_n"], rtol=5e-3)
    p = calibrated_params()
    contact = 1.0 / (p.stiction_stiffness * p.preload)
    assert res["compliance_m_per_n"] > contact


def test_a_slowly_played_delta_loses_one_stroke_per_hand_over(quasi_static):
    qs = quasi_static
    s0 = qs["s0_m"]
    # the maker's typical step is 5 +/- 3 um per waveform cycle (PMD301/401 manuals)
    assert 2e-6 <= s0 <= 8e-6
    # the closed form (module docstring), within 1 % of the unloaded step
    tol = 0.01 * s0
    np.testing.assert_allclose(qs["lift_m"], qs["predicted_lift_m"], rtol=0, atol=tol)
    np.testing.assert_allclose(qs["lower_m"], qs["predicted_lower_m"], rtol=0, atol=tol)
    # lowering is symmetric to lifting when unloaded
    assert qs["lower_m"][0] == pytest.approx(-qs["lift_m"][0], abs=tol)


def test_slow_lifting_reverses_above_the_closed_form_stall(quasi_static):
    qs = quasi_static
    stall = qs["stall_n"]
    assert 0.0 < stall < 6.0
    above = [i for i, ld in enumerate(LOADS) if ld > stall + 0.5]
    below = [i for i, ld in enumerate(LOADS) if ld < stall - 0.5]
    assert above and below
    assert np.all(qs["lift_m"][above] < 0.0)  # the table walks up, the rod goes down
    assert np.all(qs["lift_m"][below] > 0.0)
    assert np.all(qs["lower_m"] < 0.0)


def test_at_speed_the_motor_lifts_what_it_cannot_lift_slowly():
    cv = sl.speed_curve(loads=[6.0], actions=[0.3, 0.98])
    lift = cv["lift_mps"][0]
    assert lift[0] < 0.0 < lift[1]
    assert np.all(cv["lower_mps"] < 0.0)
    assert sl.lift_thresholds(cv)[0] == pytest.approx(0.98)


def test_lift_thresholds_take_the_start_of_the_last_lifting_run():
    curve = {"actions": np.array([0.2, 0.4, 0.6, 0.8]),
             "lift_mps": np.array([[1.0, 2.0, 3.0, 4.0],     # lifts everywhere
                                   [0.1, -0.1, 0.5, 1.0],    # dips, lifts from 0.6
                                   [-1.0, -1.0, -0.5, -0.1],  # never
                                   [-1.0, 0.0, 0.0, 1.0]])}   # 0 is not lifting
    out = sl.lift_thresholds(curve)
    np.testing.assert_array_equal(out[[0, 1, 3]], [0.2, 0.6, 0.8])
    assert np.isnan(out[2])


@pytest.mark.parametrize("call, match", [
    (lambda: sl.one_pair_sag([-1.0]), "loads"),
    (lambda: sl.quasi_static_steps([np.nan]), "loads"),
    (lambda: sl.quasi_static_steps([1.0], rate=1e4), "rate"),
    (lambda: sl.speed_curve([1.0], actions=[0.0]), "actions"),
    (lambda: sl.speed_curve([], actions=[0.5]), "loads"),
])
def test_bad_input_names_the_field(call, match):
    with pytest.raises(ValueError, match=match):
        call()
