"""agents.closedloop.approach.FromAbove and the registry of closed-loop baselines.

Oracles: the controller's phase rules (module docstring) on raw signals, with the table
count checked against the microsteps the periods played; its approach law on the plant it
assumes, where the closed form is a geometric decay (an integrator x_{k+1} = x_k + r_k l dt
with r_k = u_k / (tau l) gives u_{k+1} = u_k (1 - dt / tau)); and, on the simulated motor,
the mechanism it is built on: under a heavy load the move is finished at rest inside the
task's +/- 10 nm band, and a lift passes the target by no less than the overshoot floor
of agents.studies.lift_overshoot and no more than the hover height above it.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.closedloop import BASELINES, baseline, run_cases
from agents.closedloop.approach import (
    CLIMB,
    DOWN,
    HOLD,
    HOVER,
    UP,
    WAIT,
    ApproachSettings,
    FromAbove,
)
from agents.closedloop.baselines import kinds, labels, make, settings_dict, settings_of
from agents.closedloop.evaluate import MoveCase
from agents.rl.config import ConfigError, from_dict
from piezo_env.physics.microstep import MICROSTEPS_PER_STEP as MICROSTEPS

S = ApproachSettings()
DT = 1e-4


def _ctrl(n=1, settings=S):
    return FromAbove(settings, num_envs=n, dt=DT)


def test_a_heavy_lift_hovers_near_the_stall_rate_corrected_towards_the_hover_height():
    c = _ctrl(3)
    load = np.full(3, 6.0)
    u_h = S.pair_compliance * 6.0 - 0.5 * S.step_length + S.margin
    np.testing.assert_allclose(c.hover_height(load), u_h, rtol=1e-12)
    r_s = S.stall_rate_slope * (6.0 - S.stall_rate_load)
    np.testing.assert_allclose(c.stall_rate(load), r_s, rtol=1e-12)
    # far below: the jog rate; 0.1 um below u_h, moving up at 0.1 mm/s: the linear law;
    # far above: walking down at the floor (hovering already: a rod that starts above
    # the target comes down instead)
    c.phase[1:] = HOVER
    u = np.array([-1e-5, u_h - 1e-7, u_h + 2e-6])
    v = np.array([0.0, 1e-4, 0.0])
    r = c.rate_from(-u, load, v, played=np.zeros(3))
    np.testing.assert_array_equal(c.phase, [HOVER] * 3)
    lin = r_s + (1e-7 - S.hover_damping * 1e-4) / (S.tau_hover * S.rate_gain)
    np.testing.assert_allclose(r, [S.jog_rate, lin, S.hover_floor * r_s], rtol=1e-12)
    # corrections (a gated residual) only far below the hover height
    np.testing.assert_array_equal(c.correctable(), [True, False, False])


def test_it_stops_on_the_stop_phase_by_its_own_count_waits_then_climbs():
    c = _ctrl()
    load = np.array([6.0])
    u_h = float(c.hover_height(load)[0])
    e = np.array([-u_h])  # hovering steadily at the hover height
    c.phase[:] = HOVER
    played, table = 0.0, 0.0
    for _ in range(200):
        r = c.rate_from(e, load, np.zeros(1), played=np.array([played]))[0]
        table += played * DT
        assert c.table[0] == pytest.approx(table, rel=1e-12)
        played = r
        if c.phase[0] == WAIT:
            break
    assert c.phase[0] == WAIT
    assert not c.correctable()[0]  # a gated residual leaves the landing alone
    # the landing period plays exactly up to the stop phase
    end = (table + played * DT) / MICROSTEPS
    assert end % 1.0 == pytest.approx(S.stop_phase, abs=1e-9)
    for _ in range(round(S.wait / DT) - 1):  # rate 0 for the wait
        assert c.rate_from(np.array([5e-7]), load, np.zeros(1), np.array([played]))[0] == 0.0
        played = 0.0
    assert c.correctable()[0]  # the wait takes corrections
    r = c.rate_from(np.array([5e-7]), load, np.zeros(1), np.zeros(1))[0]
    assert c.phase[0] == CLIMB  # 0.5 um below after the slide-back: climb
    assert c.correctable()[0]
    assert r == pytest.approx(min(5e-7 / (S.tau_up * S.climb_microstep), S.climb_rate))
    # a drop of more than `drop` below the climb's best height: a hand-over, hover again
    c.rate_from(np.array([4e-7]), load, np.zeros(1), np.array([r]))
    c.rate_from(np.array([4e-7 + 1.01 * S.drop]), load, np.zeros(1), np.array([r]))
    assert c.phase[0] == HOVER


def test_a_climb_holds_inside_the_band_once_the_rod_stops_rising():
    c = _ctrl()
    load = np.array([4.0])
    c.phase[:] = CLIMB
    c.best[:] = -1e-6
    for e in (8e-9, 7e-9):  # rising, inside the band but not yet within `stop`
        c.rate_from(np.array([e]), load, np.zeros(1), np.zeros(1))
        assert c.phase[0] == CLIMB
    c.rate_from(np.array([7.5e-9]), load, np.zeros(1), np.zeros(1))  # the top: hold
    assert c.phase[0] == HOLD
    assert not c.correctable()[0]
    # out of the band below: under a heavy load, hover (the climb's phase is unknown)
    c.rate_from(np.array([2 * S.tolerance]), load, np.zeros(1), np.zeros(1))
    assert c.phase[0] == HOVER
    c.rate_from(np.array([-2 * S.tolerance]), load, np.zeros(1), np.zeros(1))
    assert c.phase[0] == HOVER  # only the stop ends a hover


def test_light_loads_approach_from_either_side_and_the_hold_rearms():
    S = ApproachSettings(min_rate=1e5)  # a floor above the proportional rates near the stop
    c = _ctrl(2, S)
    load = np.array([1.0, 1.0])
    e = np.array([2e-7, -2e-7])  # below the target, above it
    r = c.rate_from(e, load)
    ml_up = (S.step_length - 2 * S.pair_compliance) / MICROSTEPS
    ml_dn = (S.step_length + 2 * S.pair_compliance) / MICROSTEPS
    np.testing.assert_allclose(r, [2e-7 / (S.tau_up * ml_up), -2e-7 / (S.tau * ml_dn)],
                               rtol=1e-12)
    np.testing.assert_array_equal(c.phase, [UP, DOWN])
    # far away: capped at the jog rate; close: at least the slowest rate
    r = c.rate_from(np.array([1e-4, -1e-4]), load)
    np.testing.assert_array_equal(r, [S.jog_rate, -S.jog_rate])
    r = c.rate_from(np.array([2 * S.stop, -2 * S.stop]), load)
    np.testing.assert_array_equal(r, [S.min_rate, -S.min_rate])
    r = c.rate_from(np.array([0.5 * S.stop, -0.5 * S.stop]), load)
    np.testing.assert_array_equal(r, [0.0, 0.0])
    np.testing.assert_array_equal(c.phase, [HOLD, HOLD])
    r = c.rate_from(np.array([2 * S.tolerance, -2 * S.tolerance]), load)
    assert r[0] > 0.0 > r[1]
    np.testing.assert_array_equal(c.phase, [UP, DOWN])


def test_the_approach_down_decays_geometrically_on_the_plant_it_assumes():
    # x_{k+1} = x_k + r_k l dt with l the lowering microstep at the load: while the rate
    # is neither capped nor floored, u_{k+1} = u_k (1 - dt / tau) exactly (to rounding)
    c = _ctrl()
    load = 4.0
    ml = (S.step_length + 2 * S.pair_compliance * load) / MICROSTEPS
    u0 = 5e-7
    u = u0
    for k in range(1, 40):
        r = c.rate_from(np.array([-u]), np.array([load]))[0]
        assert c.phase[0] == DOWN
        u = u + r * ml * DT
        assert u == pytest.approx(u0 * (1 - DT / S.tau) ** k, rel=1e-9)
        if abs(r) <= 1.5 * S.min_rate:
            break


def test_under_heavy_loads_it_settles_moves_the_pmd_loop_does_not():
    # slow lifting walks the rod down above ~2.5 N (tests/agents/test_step_length.py): the
    # PID's final approach from below fails there; hover, stop and climb finishes the
    # moves inside the task's +/- 10 nm band
    cases = [MoveCase(1e-6, 6.0), MoveCase(1e-5, 6.0), MoveCase(1e-5, 4.0),
             MoveCase(-1e-6, 4.0)]
    kw = {"observe_load": True}
    above = run_cases(baseline("position", "above"), "PiezoLegsPosition-v0", cases,
                      env_kwargs=kw).rows
    pmd = run_cases(baseline("position", "pmd"), "PiezoLegsPosition-v0", cases,
                    env_kwargs=kw).rows
    assert all(r["settled"] and r["final_error_m"] <= 1e-8 for r in above)
    assert not all(r["settled"] for r in pmd)
    # a lift passes the target by at least the overshoot floor of the stop profiles
    # (agents.studies.lift_overshoot: 2.12 um at 6 N, 0.90 um at 4 N, less 0.05 um for
    # the grid's resolution) and by no more than the hover height + 0.2 um (the hover's
    # ripple and the stop's own period)
    floor = {6.0: 2.12e-6, 4.0: 0.90e-6}
    c = FromAbove()
    for r, case in zip(above, cases, strict=True):
        if case.move > 0:
            u_h = float(c.hover_height(np.array([case.load]))[0])
            assert floor[case.load] - 5e-8 <= r["overshoot_m"] <= u_h + 2e-7


def test_it_needs_the_load_in_the_observation():
    c = FromAbove()
    assert c.reads(("position_error_um", "velocity_mm_s", "prev_action", "load_n"))
    assert not c.reads(("position_error_um", "velocity_mm_s", "prev_action"))
    with pytest.raises(ValueError, match="load"):
        c._set_names(("position_error_um", "velocity_mm_s", "prev_action"))


def test_the_registry_builds_every_baseline_from_its_stored_settings():
    assert kinds("position") == ("pmd", "jog", "above")
    assert kinds("tracking") == ("pmd",)
    assert set(labels("position")) == set(BASELINES["position"])
    assert isinstance(make("position", "above"), FromAbove)
    assert make("position", "above").settings == settings_of("position", "above")
    assert type(make("position", "jog")).__name__ == "JogMicrostep"
    assert type(make("tracking", "pmd")).__name__ == "PMDSpeedController"
    s = settings_of("position", "above", {"tau": 2e-3})
    assert s.tau == 2e-3 and s.wait == ApproachSettings().wait
    assert settings_dict("position", "above", {"tau": 2e-3})["tau"] == 2e-3
    for bad, match in ((lambda: settings_of("position", "above", {"tua": 1.0}), "tua"),
                       (lambda: make("tracking", "above"), "above"),
                       (lambda: make("speed", "pmd"), "speed"),
                       (lambda: ApproachSettings(tau=0.0), "tau"),
                       (lambda: ApproachSettings(margin=-1e-9), "margin")):
        with pytest.raises(ValueError, match=match):
            bad()


def test_imitating_or_correcting_the_approach_from_above_needs_the_load_observed():
    pos = {"env_id": "PiezoLegsPosition-v0", "n_envs": 4}
    with pytest.raises(ConfigError, match="env.observe_load"):
        from_dict(dict(pos, imitate={"baseline": "above"}))
    with pytest.raises(ConfigError, match="imitate.baseline"):
        from_dict({"env_id": "PiezoLegsSpeed-v0", "n_envs": 4,
                   "imitate": {"baseline": "above"}})
    with pytest.raises(ConfigError, match="residual.baseline"):
        from_dict(dict(pos, residual={"baseline": "above"}))
    with pytest.raises(ConfigError, match="imitate.keep_batches.*none"):
        from_dict(dict(pos, imitate={"keep_batches": 4}))
    with pytest.raises(ConfigError, match="imitate.gains.*tua"):
        from_dict(dict(pos, env={"observe_load": True},
                       imitate={"baseline": "above", "gains": {"tua": 1.0}}))
    from agents.rl.imitate import imitation_controller
    from agents.rl.residual_env import with_baseline_gains

    cfg = from_dict(dict(pos, env={"observe_load": True}, imitate={"baseline": "above"}))
    assert isinstance(imitation_controller(cfg), FromAbove)
    full = with_baseline_gains(cfg)
    assert full.imitate.gains == settings_dict("position", "above")
    from agents.rl.residual_env import residual_of

    cfg = from_dict(dict(pos, env={"observe_load": True}, residual={"baseline": "above"}))
    assert isinstance(residual_of(cfg).baseline, FromAbove)
    assert with_baseline_gains(cfg).residual.gains == settings_dict("position", "above")
