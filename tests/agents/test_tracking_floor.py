"""The tracking floors of agents.studies.tracking_floor against closed forms."""

import math

import numpy as np

from agents.closedloop.evaluate import TrackCase, held_out_cases
from agents.studies import tracking_floor as tf

D = 2e-3  # step of the reference [m/s]


def _one_step_case():
    # the reference steps once, 0 -> D at the second segment's start; the other changes
    # (the first segment's 0, the later segments' D, the weight step, which leaves an ideal
    # rod unmoved) bring no error: 5 changes, one with an error
    return [TrackCase((0.0, D, D, D), (False,) * 4, 2.0, ((0.6, 4.0),), "step")]


def test_ideal_rod_matches_the_closed_form_of_one_step():
    task, _, st, _ = tf.schedule(cases=_one_step_case())
    w, m = st.window, st.metric_steps
    # errors D (1 - k / w), k = 1..w, then 0 for the rest of the m samples of the window
    rms = D * math.sqrt(sum((j / w) ** 2 for j in range(w)) / m)
    got = tf.ideal_floor(cases=_one_step_case())
    n_changes = task.options.segments + task.options.load_steps
    np.testing.assert_allclose(got, [rms / n_changes], rtol=1e-9)  # float rounding only
    # one period ahead: the errors are D (1 - k / w) for k = 2..w (the first period at D)
    rms1 = D * math.sqrt(sum((j / w) ** 2 for j in range(w - 1)) / m)
    np.testing.assert_allclose(tf.ideal_floor(cases=_one_step_case(), lead=1),
                               [rms1 / n_changes], rtol=1e-9)


def test_causal_floor_lies_below_the_ideal_rod_and_vanishes_without_a_cap():
    cases = held_out_cases("tracking")[:2]
    ideal = tf.ideal_floor(cases=cases)
    top = max(abs(v) for cs in cases for v in cs.levels)
    capped = tf.causal_floor(cases=cases, cap=1.0, top_speed=top)  # the ideal rod fits
    assert np.all(capped <= ideal + 1e-12)
    assert np.all(capped > 0)  # a step of 5 mm/s cannot be caught within 4 mm/s at once
    # with speeds up to 100 x the largest level, one period can undo the window's past
    free = tf.causal_floor(cases=cases, cap=100.0, top_speed=top)
    np.testing.assert_allclose(free, 0.0, atol=1e-7 * top)


def test_causal_floor_of_a_step_from_rest_within_the_cap():
    # from rest to D with a cap of w D: the first period at w D puts the estimate on D at
    # once, then D: error-free; with a cap of D the ideal rod is the best (the estimate can
    # rise no faster than D / w per period, which is what the ideal rod does)
    cases = _one_step_case()
    task, _, st, _ = tf.schedule(cases=cases)
    assert tf.causal_floor(cases=cases, cap=st.window, top_speed=D)[0] < 1e-9 * D
    np.testing.assert_allclose(tf.causal_floor(cases=cases, cap=1.0, top_speed=D),
                               tf.ideal_floor(cases=cases), rtol=1e-6)
