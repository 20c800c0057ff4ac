"""agents.closedloop.approach.FromAbove and the registry of closed-loop baselines.

Oracles: the controller's phase rules (module docstring) on raw signals; its approach law
on the plant it assumes, where the closed form is a geometric decay (an integrator
x_{k+1} = x_k + r_k l dt with r_k = u_k / (tau l) gives u_{k+1} = u_k (1 - dt / tau));
and, on the simulated motor, the mechanism it is built on: under a heavy load the move is
finished from above, inside the task's +/- 10 nm band.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.closedloop import BASELINES, baseline, run_cases
from agents.closedloop.approach import (
    DOWN,
    HOLD,
    JOG_UP,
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


def test_heavy_lift_jogs_up_past_the_slide_back_waits_then_comes_down():
    c = _ctrl()
    load = np.array([6.0])
    over = S.pair_compliance * 6.0 + S.margin
    assert c.rate_from(np.array([1e-6]), load)[0] == S.jog_rate  # below: jog up
    assert c.phase[0] == JOG_UP
    assert c.rate_from(np.array([-0.5 * over]), load)[0] == S.jog_rate  # not high enough
    # c L + margin above: stop and wait `wait` (20 periods) for the slide-back
    n_wait = round(S.wait / DT)
    for _ in range(n_wait - 1):
        assert c.rate_from(np.array([-over]), load)[0] == 0.0
        assert c.phase[0] == WAIT
    r = c.rate_from(np.array([-over]), load)[0]  # waited: come down, proportionally
    assert c.phase[0] == DOWN
    ml = (S.step_length + 2 * S.pair_compliance * 6.0) / MICROSTEPS
    assert r == pytest.approx(-min(over / (S.tau * ml), S.jog_rate), rel=1e-12)
    # within `stop` above the target: hold; out of the band below: jog again
    assert c.rate_from(np.array([-0.5 * S.stop]), load)[0] == 0.0 and c.phase[0] == HOLD
    assert c.rate_from(np.array([-0.5 * S.stop]), load)[0] == 0.0
    assert c.rate_from(np.array([2 * S.tolerance]), load)[0] == S.jog_rate
    assert c.phase[0] == JOG_UP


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
    # PID's final approach from below fails there, the approach from above finishes the
    # moves inside the task's +/- 10 nm band
    cases = [MoveCase(1e-6, 6.0), MoveCase(1e-5, 6.0), MoveCase(-1e-6, 4.0)]
    kw = {"observe_load": True}
    above = run_cases(baseline("position", "above"), "PiezoLegsPosition-v0", cases,
                      env_kwargs=kw).rows
    pmd = run_cases(baseline("position", "pmd"), "PiezoLegsPosition-v0", cases,
                    env_kwargs=kw).rows
    assert all(r["settled"] and r["final_error_m"] <= 1e-8 for r in above)
    assert not all(r["settled"] for r in pmd)
    # the lifts overshoot by about the slide-back c L + margin, no more than twice it
    for r, c in zip(above, cases, strict=True):
        if c.move > 0:
            assert r["overshoot_m"] <= 2 * (S.pair_compliance * c.load + S.margin)


def test_it_needs_the_load_in_the_observation():
    c = FromAbove()
    assert c.reads(("position_error_um", "load_n"))
    assert not c.reads(("position_error_um", "velocity_mm_s"))
    with pytest.raises(ValueError, match="load"):
        c._set_names(("position_error_um",))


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
