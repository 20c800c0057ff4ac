"""Dithered replicas of the closed-loop evaluation (agents.closedloop.replicas): replica 0
is the plain run bit for bit, the others get the controller's actions plus uniform noise
of the stated half-width, clipped to the action space; bad values name the field."""

from __future__ import annotations

import numpy as np
import pytest

from agents.closedloop import MoveCase, baseline, run_cases
from agents.closedloop.replicas import MAX_REPLICAS, check_replicas, run_replicas

ENV = "PiezoLegsPosition-v0"
KW = {"episode_duration": 0.002}
CASES = [MoveCase(1e-6, 0.0), MoveCase(-10e-6, 4.0)]


def _constant(value: float):
    return lambda obs: np.full((obs.shape[0], 1), value)


def test_dither_is_uniform_in_the_stated_band_and_replica_0_is_untouched():
    """Constant action 0.3, dither 1e-3, 4 replicas of 2 cases: replica 0's recorded
    actions are exactly 0.3; the dithered ones lie in 0.3 +/- 1e-3, are not 0.3, and have
    the mean and spread of U(-1e-3, 1e-3) (mean within 5 standard errors, std within 10 %
    of 1e-3 / sqrt(3))."""
    res = run_replicas(_constant(0.3), ENV, CASES, replicas=4, dither=1e-3,
                       env_kwargs=KW, record=True)
    a = res.trace["action"]  # (T, 8): replica-major columns
    assert a.shape[1] == 8
    assert [r["replica"] for r in res.rows] == [0, 0, 1, 1, 2, 2, 3, 3]
    np.testing.assert_array_equal(a[:, :2], 0.3)
    d = a[:, 2:] - 0.3
    assert np.all(np.abs(d) <= 1e-3 + 1e-15) and np.all(d != 0.0)
    se = 1e-3 / np.sqrt(3) / np.sqrt(d.size)
    assert abs(d.mean()) < 5 * se
    assert d.std() == pytest.approx(1e-3 / np.sqrt(3), rel=0.1)


def test_dithered_actions_are_clipped_to_the_action_space():
    """At the bound (action 1.0) the dithered actions never exceed it."""
    res = run_replicas(_constant(1.0), ENV, CASES[:1], replicas=3, dither=1e-2,
                       env_kwargs=KW, record=True)
    a = res.trace["action"]
    assert a.max() == 1.0 and a[:, 1:].min() >= 1.0 - 1e-2 and (a[:, 1:] < 1.0).any()


def test_replica_0_equals_the_plain_run():
    """The tuned PMD loop: replica 0 of 3 (dither 1e-6) gives the rows of run_cases on the
    same cases exactly (the physics and the loop are batch-independent)."""
    pmd = baseline("position")
    plain = run_cases(pmd, ENV, CASES, env_kwargs=KW)
    res = run_replicas(baseline("position"), ENV, CASES, replicas=3, env_kwargs=KW)
    rep0 = [{k: v for k, v in r.items() if k != "replica"} for r in res.rows[:2]]
    assert rep0 == plain.rows


def test_one_replica_is_the_plain_run():
    plain = run_cases(_constant(0.2), ENV, CASES, env_kwargs=KW)
    res = run_replicas(_constant(0.2), ENV, CASES, replicas=1, env_kwargs=KW)
    assert [{k: v for k, v in r.items() if k != "replica"} for r in res.rows] == plain.rows


@pytest.mark.parametrize("replicas, dither, name", [
    (0, 1e-6, "replicas"), (MAX_REPLICAS + 1, 1e-6, "replicas"), (2.5, 1e-6, "replicas"),
    (True, 1e-6, "replicas"), (2, 0.0, "dither"), (2, -1e-6, "dither"), (2, 0.2, "dither"),
    (2, float("nan"), "dither"), (2, "1e-6", "dither")])
def test_bad_replicas_or_dither_name_the_field(replicas, dither, name):
    with pytest.raises(ValueError, match=rf"^{name} = .*(integer|number) in"):
        check_replicas(replicas, dither)


def test_run_cases_refuses_a_bad_dither():
    with pytest.raises(ValueError, match=r"dither = .* \[0, 0.1\]"):
        run_cases(_constant(0.0), ENV, CASES, env_kwargs=KW, dither=[0.0, 0.5])
