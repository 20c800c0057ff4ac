"""The reach floors of agents.studies.settle_floor: the sampling rule in closed form, and
the floor as a bound on a real controller's settle times."""

import numpy as np
import pytest

from agents.closedloop.evaluate import MoveCase
from agents.closedloop.tuning import baseline
from agents.studies import settle_floor as sf

TOL = 1e-8  # the task's default tolerance [m]


def test_first_reach_is_the_first_sample_not_short_of_the_band():
    # a rod at 1.3 um per 100 us sample toward +5 um passes the +/- 10 nm band between
    # samples 3 (3.9 um, short) and 4 (5.2 um, past): the earliest in-band sample any
    # controller could have is sample 4, at t = 0.4 ms; toward -1 um a rod at 0.25 um per
    # sample stops 5 nm short after 4 samples (inside the band, so t = 0.4 ms as well); a
    # rod that never gets there gives inf
    t = np.arange(1, 9) * 1e-4
    x_fast = np.minimum(1.3e-6 * np.arange(1, 9), 6e-6)
    x_short = -np.minimum(0.25e-6 * np.arange(1, 9), 1e-6 - 5e-9)
    x_stall = np.full(8, 1e-7)
    cases = [MoveCase(5e-6, 0.0), MoveCase(-1e-6, 0.0), MoveCase(1e-6, 6.0)]
    paths = (x_fast, x_short, x_stall)
    e = np.stack([c.move - x for c, x in zip(cases, paths, strict=True)], axis=1)
    got = sf._first_reach({"t": t, "error_m": e}, cases, TOL)
    np.testing.assert_array_equal(got, [4e-4, 4e-4, np.inf])


def test_floor_is_below_the_tuned_loops_settle_times():
    # a bound on any controller: the tuned PMD loop (an independent controller) never
    # settles before the floor; long moves take at least their length over the top speed
    # at that load and direction (12.4 mm/s lowering at 6 N, the fastest, in
    # docs/drive_modes.md: 100 um no sooner than 8 ms); more actions can only lower the
    # floor; the fastest constant action is below the largest (the gait collapses at 1.0)
    cases = [MoveCase(10e-6, 0.0), MoveCase(-100e-6, 6.0), MoveCase(100e-6, 6.0),
             MoveCase(-1e-6, 4.0)]
    fl = sf.reach_floors(cases, actions=(0.9, 0.98, 1.0))
    pmd = sf.settle_times(baseline("position"), cases)
    assert np.all(fl["floor_s"] <= pmd), (fl["floor_s"], pmd)
    assert np.all(np.isfinite(fl["floor_s"])) and np.all(fl["floor_s"] > 0)
    assert fl["floor_s"][1] >= 100e-6 / 12.4e-3 - 1e-4
    assert fl["floor_s"][2] >= 100e-6 / 3.4e-3 - 1e-4  # lifting at 6 N: 3.36 mm/s
    assert fl["floor_s"][2] > fl["floor_s"][1]
    np.testing.assert_array_equal(fl["floor_s"], fl["reach_s"].min(axis=0))
    assert np.all(fl["reach_s"][2, 1:3] > fl["reach_s"][1, 1:3]), fl["reach_s"]
    with pytest.raises(ValueError, match="actions"):
        sf.reach_floors(cases, actions=(1.5,))
