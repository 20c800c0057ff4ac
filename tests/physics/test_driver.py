"""The driver model against closed forms: rate limiter, ramps, cycle playback, limits.

Expected values are exact arithmetic on small hand-made inputs (tolerance 1e-12 V) or the
limits themselves (slew = current_limit / channel capacitance, Table 1 derived).
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_env.physics.driver import (
    CyclePlayer,
    DriverLimits,
    RampPlayer,
    action_to_voltage,
    limit_targets,
    rate_limit,
)
from piezo_env.physics.params import calibrated_params

P = calibrated_params()
LIM = DriverLimits()


def test_rate_limiter_moves_at_most_max_step():
    x = np.array([0.0, 10.0, 10.0, -5.0, -5.0, -5.0])
    y = rate_limit(x[:, None], 4.0, v0=np.zeros(1))[:, 0]
    np.testing.assert_allclose(y, [0, 4, 8, 4, 0, -4], atol=1e-12)


def _loop(target, max_step, v0):
    """The limiter written out sample by sample (the definition)."""
    prev, out = np.asarray(v0, float), np.empty_like(target)
    for k in range(target.shape[0]):
        prev = prev + np.clip(target[k] - prev, -max_step, max_step)
        out[k] = prev
    return out


@pytest.mark.parametrize("shape", [(400, 7, 4), (1000, 3), (70, 2, 2, 4)])
def test_compiled_rate_limiter_equals_the_loop_bit_for_bit(shape):
    """Large drives go through the compiled limiter: equal to the definition's numpy loop
    bit for bit, for scalar and per-output steps, from v0 and from the first target, and a
    NaN target stays NaN (it is not clipped into a number)."""
    from piezo_env.physics import driver

    rng = np.random.default_rng(3)
    t = rng.uniform(-5, 30, shape)
    assert t.size >= driver.COMPILED_MIN_SIZE
    v0 = rng.uniform(0, 24, shape[1:])
    for step in (0.7, rng.uniform(0.1, 2.0, shape[1:])):
        np.testing.assert_array_equal(rate_limit(t, step, v0=v0), _loop(t, step, v0))
        np.testing.assert_array_equal(rate_limit(t, step), _loop(t, step, t[0]))
    bad = t.copy()
    bad[5] = np.nan
    assert np.isnan(rate_limit(bad, 0.7, v0=v0)[5:]).all()


def test_slew_rate_is_current_over_capacitance():
    assert LIM.slew_rate(P) == pytest.approx(0.1 / P.channel_capacitance, rel=1e-15)


def test_action_maps_linearly_onto_the_voltage_range():
    np.testing.assert_allclose(action_to_voltage(np.array([-1.0, 0.0, 1.0]), LIM),
                               [0.0, 12.0, 24.0], atol=1e-12)


def test_ramp_is_linear_over_the_substeps_and_slew_limited():
    slew = 1e5  # V/s: 2.5 V over a 25 us period
    rp = RampPlayer(LIM, slew, 25e-6, 4)
    u0 = np.array([[0.0, 10.0]])
    volts, u1, clipped = rp.play(np.array([[1.0, -1.0]]), u0)  # targets 24 V and 0 V
    np.testing.assert_allclose(u1, [[2.5, 7.5]], atol=1e-12)
    np.testing.assert_allclose(volts[:, 0, 0], [0, 0.625, 1.25, 1.875, 2.5], atol=1e-12)
    np.testing.assert_allclose(clipped, [(24 - 2.5) + (7.5 - 0.0)], atol=1e-12)


def test_cycle_player_plays_a_constant_table_as_a_constant():
    cp = CyclePlayer(LIM, 1e9, (1000.0,), 8, 32)
    volts, level, clipped = cp.play(np.full((1, 9), 0.5), np.full((1, 4), 18.0))
    np.testing.assert_allclose(volts, 18.0, atol=1e-12)
    assert level[0] == 0 and clipped[0] == 0.0


def test_cycle_player_lags_the_channels_by_quarter_and_half_cycles():
    """A table of one 24 V sample among zeros: channel A-lower peaks a quarter cycle after
    A-upper (90 deg lag), B-upper half a cycle after (antiphase), B-lower three quarters;
    lowering reverses the stack lag."""
    k = 8
    a = -np.ones((1, k + 1))
    a[0, 1 + 2] = 1.0  # sample 2 of 8 is 24 V
    for direction, lags in (("lift", [0, 0.25, 0.5, 0.75]), ("lower", [0, -0.25, 0.5, 0.25])):
        cp = CyclePlayer(LIM, 1e12, (1000.0,), k, 64, direction)
        tg = cp.targets(a)[0]  # (64, 4)
        peak = (np.argmax(tg, axis=0) + 1) / 64  # phase at the end of the step
        np.testing.assert_allclose(np.mod(peak - peak[0], 1.0), np.mod(lags, 1.0), atol=1e-12)


def test_cycle_player_limits_each_step_to_the_slew():
    cp = CyclePlayer(LIM, LIM.slew_rate(P), (2500.0,), 16, 64)
    rng = np.random.default_rng(0)
    volts, level, _ = cp.play(rng.uniform(-1, 1, (5, 17)), np.zeros((5, 4)))
    dt = cp.step_durations[level][None, :, None]
    assert np.all(np.abs(np.diff(volts, axis=0)) <= LIM.slew_rate(P) * dt * (1 + 1e-12))


def test_limit_targets_clips_then_rate_limits_from_zero():
    t = np.array([30.0, 30.0, -3.0])[:, None]
    v = limit_targets(t, LIM, P, 1e-6)[:, 0]
    step = LIM.slew_rate(P) * 1e-6
    np.testing.assert_allclose(v, [step, 2 * step, step], atol=1e-12)


@pytest.mark.parametrize("kw, word", [
    ({"voltage_min": 30.0}, "voltage_min"), ({"voltage_max": 200.0}, "voltage_max"),
    ({"current_limit": 0.0}, "current_limit"), ({"max_frequency": float("nan")}, "max_frequency"),
    ({"current_limit": "0.1"}, "current_limit"),
])
def test_bad_limits_name_the_field(kw, word):
    with pytest.raises((ValueError, TypeError), match=word):
        DriverLimits(**kw)


@pytest.mark.parametrize("m, c", [(1, 4), (7, 4), (1024, 4), (1, 8), (1024, 8)])
def test_compiled_ramp_equals_numpy_bit_for_bit(m, c):
    """RampPlayer.ramp takes the compiled form for float64 C-ordered inputs: dv, the end
    outputs and the volts cut off equal the numpy expressions (target = V_min + (a + 1)
    span / 2, dv = clip(target - u0, -max_dv, max_dv), cut = sum |target - u0 - dv|) bit
    for bit, on actions that clip on most channels and on none; a Fortran-ordered copy
    takes the numpy path and gives the same dv and outputs."""
    player = RampPlayer(LIM, slew_rate=2e5, control_period=2.5e-5, substeps=2)
    rng = np.random.default_rng(m + c)
    half, vmin, mdv = 0.5 * LIM.span, LIM.voltage_min, player.max_dv
    for spread in (1.0, 0.05):  # most channels slew-limited / none
        u0 = rng.uniform(LIM.voltage_min, LIM.voltage_max, (m, c))
        a = np.clip((u0 - vmin) / half - 1.0 + rng.uniform(-spread, spread, (m, c)), -1, 1)
        ramp, u1, cut = player.ramp(a, u0, 8 // c)
        d = (vmin + (a + 1.0) * half) - u0
        dv = np.minimum(np.maximum(d, -mdv), mdv)
        np.testing.assert_array_equal(ramp.dv, dv)
        np.testing.assert_array_equal(u1, u0 + dv)
        np.testing.assert_array_equal(cut, np.add.reduce(np.abs(d - dv), 1))
        assert ramp.u0 is u0 and ramp.substeps == 2 and ramp.copies == 8 // c
        if spread == 1.0:  # most rows sum several non-zero terms (their order matters)
            assert np.mean(np.sum(np.abs(d - dv) > 0.0, axis=1) > 1) > 0.5
        ramp_f, u1_f, cut_f = player.ramp(np.asfortranarray(a), np.asfortranarray(u0), 8 // c)
        np.testing.assert_array_equal(ramp_f.dv, ramp.dv)
        np.testing.assert_array_equal(u1_f, u1)
        # (numpy sums a Fortran-ordered row in another order: equal to rounding, 2 ulp)
        np.testing.assert_allclose(cut_f, cut, rtol=4.5e-16, atol=0.0)
