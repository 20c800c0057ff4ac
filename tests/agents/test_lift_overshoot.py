"""agents.studies.lift_overshoot: how far a heavy lift must pass its target to be held.

Oracle: the mechanism's scaling. The slide-back after a stop is the strain the load puts
on the contacts and legs of the pair that carries it, c per newton (c measured by the
step-length study from the sag at rest); the climb after the stop runs on a rising
segment of the sawtooth, whose slope is the legs' stroke, the same at every load. So the
floor P - H grows with the load at the rate c, whatever its offset; the test holds the
slope between 4 and 6 N to 15 % of c. The study's own stop profiles are checked too: the
floor lies below the slide-back (the climb is never negative) and above 0.
"""

import numpy as np
import pytest

from agents.studies import lift_overshoot as lo
from agents.studies.step_length import one_pair_sag


@pytest.fixture(scope="module")
def reduced():
    profiles = lo.profile_grid(jog_times=(1e-3,), ramp_times=(0.0, 1e-3),
                               end_actions=(0.6, 0.7), phases=24)
    loads = (4.0, 6.0)
    return loads, profiles, lo.play_stops(loads, profiles)


def test_the_floor_grows_with_the_load_at_one_pairs_compliance(reduced):
    loads, profiles, res = reduced
    rows = lo.floors(loads, profiles, res)
    fl = np.array([r["floor_m"] for r in rows])
    c = one_pair_sag([1.0, 3.0, 6.0])["compliance_m_per_n"]
    slope = (fl[1] - fl[0]) / (loads[1] - loads[0])
    assert slope == pytest.approx(c, rel=0.15)
    # P - H <= P - R everywhere (H >= R: the climb starts at the rest), floors > 0
    assert np.all(res["floor_m"] <= res["slide_m"] + 1e-12)
    assert np.all(fl > 0.0)
    # the heights are ordered as the profile plays them: the peak is the highest point
    assert np.all(res["peak_m"] >= res["stop_m"] - 1e-12)
    assert np.all(res["peak_m"] >= res["rest_m"])


def test_every_profile_stops_on_its_phase_and_rests_before_the_climb(reduced):
    _, profiles, res = reduced
    # a stop profile that did not land would leave NaN (or raise): every height is finite
    for k in ("peak_m", "stop_m", "rest_m", "climb_m"):
        assert np.all(np.isfinite(res[k]))
    assert res["peak_m"].shape == (2, len(profiles))


def test_a_rod_walking_at_the_stall_rate_stays_put_on_average_but_ripples():
    # the stall-rate line of FromAbove (a fit of the speed curve's zeros, within 0.5 %):
    # at its action the mean speed is within 0.02 mm/s of 0 (an action 0.01 higher or
    # lower moves the rod by 0.03-0.1 mm/s); the position ripples by more than the
    # +/- 10 nm band, so walking is no way to hold
    r = lo.stall_ripple([4.0, 6.0])
    assert np.all(np.abs(r["speed_mps"][:, 1]) < 2e-5)
    assert np.all(r["speed_mps"][:, 0] < r["speed_mps"][:, 1])
    assert np.all(r["speed_mps"][:, 2] > r["speed_mps"][:, 1])
    assert np.all(r["ripple_m"] > 2e-8)


def test_bad_input_is_refused_before_any_work():
    for kw, match in (({"jog_time": 0.0}, "jog_time"), ({"ramp_time": -1e-3}, "ramp_time"),
                      ({"end_action": 1.5}, "end_action"), ({"stop_phase": 1.0}, "stop_phase")):
        args = {"jog_time": 1e-3, "ramp_time": 0.0, "end_action": 0.7, "stop_phase": 0.5}
        with pytest.raises(ValueError, match=match):
            lo.StopProfile(**{**args, **kw})
    good = [lo.StopProfile(1e-3, 0.0, 0.7, 0.5)]
    with pytest.raises(ValueError, match="loads"):
        lo.play_stops([13.0], good)
    with pytest.raises(ValueError, match="profiles"):
        lo.play_stops([6.0], [])
    with pytest.raises(ValueError, match="wait"):
        lo.play_stops([6.0], good, wait=0.0)
    with pytest.raises(ValueError, match="climb_rate"):
        lo.play_stops([6.0], good, climb_rate=1e4)
    with pytest.raises(ValueError, match="phases"):
        lo.profile_grid(phases=0)
    with pytest.raises(ValueError, match="loads"):
        lo.stall_ripple([2.0])
    with pytest.raises(ValueError, match="offsets"):
        lo.stall_ripple([6.0], offsets=(0.5,))
