"""The Rhomb and Delta tables and microstep playback against closed forms.

Sources: the paper's trapezoid (:data:`PAPER_TRAPEZOID`, quarter ramps, 90 deg between the
stacks, pairs in antiphase; exact equality); the Delta's construction (tip proxies
V_u - V_l and V_u + V_l from the bimorph closed forms in docs/model.md: a line in phase
over the contact part, tolerance 1e-12 V); position arithmetic p + r T in microsteps with
power-of-two periods (exact in floating point); the slew limit |dV| <= slew dt per
substep, so a parked output needs ceil(V / (slew dt)) substeps (exact).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_env.physics.driver import DriverLimits
from piezo_env.physics.drives import PAPER_TRAPEZOID, Delta, Rhomb, Sinusoid, Trapezoid
from piezo_env.physics.microstep import MICROSTEPS_PER_STEP, MicrostepPlayer, table_channels
from piezo_env.physics.params import calibrated_params

LIM = DriverLimits()
SLEW = LIM.slew_rate(calibrated_params())  # ~127 V/ms
M = MICROSTEPS_PER_STEP
T = 2.0**-12  # control period [s], ~244 us: r T exact for r a power of two


# --- tables ----------------------------------------------------------------------------

@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_rhomb_is_the_paper_trapezoid(direction):
    t = np.linspace(0.0, 5.0 / 925.0, 2001)
    r = Rhomb(direction=direction)
    ref = Trapezoid(direction=direction) if direction == "lower" else PAPER_TRAPEZOID
    np.testing.assert_array_equal(r.channels(t), ref.channels(t))
    np.testing.assert_array_equal(r.channels_at_phase(925.0 * t), ref.channels(t))


def test_rhomb_voltage_pair_goes_round_the_square():
    """At phases 0, 1/4, 1/2, 3/4 leg A's (upper, lower) = (0,0), (A,0), (A,A), (0,A)."""
    tab = Rhomb.from_limits(LIM).table(4)
    np.testing.assert_array_equal(tab[:, :2], [[0, 0], [24, 0], [24, 24], [0, 24]])
    np.testing.assert_array_equal(tab[:, 2:], np.roll(tab[:, :2], 2, axis=0))  # antiphase


def test_from_limits_spans_the_driver_range():
    lim = DriverLimits(voltage_min=-10.0, voltage_max=30.0)
    for cls in (Rhomb, Delta):
        d = cls.from_limits(lim)
        assert (d.offset, d.amplitude) == (-10.0, 40.0)
        v = d.table(6144)  # includes the Delta's corner at phase 1/6
        assert v.min() == pytest.approx(-10.0) and v.max() == pytest.approx(30.0)


@pytest.mark.parametrize("c", [0.5, 0.6, 0.75, 0.9])
def test_delta_contact_is_a_line_at_constant_height(c):
    """Over the contact part [r, r + c] (r = (1 - c)/2) of each pair: transverse proxy
    V_u - V_l = A (1 - 2 (phi - r) / c) (linear, +A to -A) and axial proxy V_u + V_l = A
    (relative to the offset); pair B the same half a cycle later."""
    a, off = 24.0, 0.0
    d = Delta(contact_fraction=c, amplitude=a, offset=off)
    r = 0.5 * (1.0 - c)
    assert d.contact_window == pytest.approx((r, r + c))
    phi = np.linspace(r, r + c, 501)
    for pair, shift in ((0, 0.0), (1, 0.5)):
        v = d.channels_at_phase(phi + shift)[:, 2 * pair:2 * pair + 2] - off
        np.testing.assert_allclose(v[:, 0] - v[:, 1], a * (1.0 - 2.0 * (phi - r) / c),
                                   atol=1e-12)
        np.testing.assert_allclose(v[:, 0] + v[:, 1], a, atol=1e-12)


@pytest.mark.parametrize("c", [0.5, 0.7])
def test_delta_returns_along_the_edges_below_the_contact_line(c):
    """Off contact the tip is strictly below the contact height (V_u + V_l < A) and one
    stack is at the low level: the triangle's other two sides."""
    d = Delta(contact_fraction=c)
    r = 0.5 * (1.0 - c)
    phi = np.concatenate([np.linspace(0.0, r, 200, endpoint=False)[1:],
                          np.linspace(r + c, 1.0, 200, endpoint=False)[1:]])
    v = d.channels_at_phase(phi)[:, :2]
    assert np.all(v.sum(axis=1) < 24.0 - 1e-9)
    np.testing.assert_allclose(v.min(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(d.channels_at_phase(np.array([0.0, r, r + c]))[:, :2],
                               [[0, 0], [24, 0], [0, 24]], atol=1e-12)


def test_delta_lower_stack_mirrors_the_upper_and_lower_direction_runs_backwards():
    d = Delta()
    phi = np.linspace(-1.0, 2.0, 601)
    np.testing.assert_allclose(d.lower_voltage(phi), d.voltage(-phi), atol=1e-12)
    np.testing.assert_allclose(Delta(direction="lower").channels_at_phase(phi),
                               d.channels_at_phase(-phi), atol=1e-12)
    np.testing.assert_allclose(d.channels(phi / d.frequency), d.channels_at_phase(phi),
                               atol=1e-9)


def test_delta_one_pair_is_always_on_its_contact_side():
    """With c >= 1/2 and pairs in antiphase, at every phase one pair is at the contact
    height A (V_u + V_l = A)."""
    v = Delta().table(8192)
    height = np.stack([v[:, 0] + v[:, 1], v[:, 2] + v[:, 3]], axis=1)
    np.testing.assert_allclose(height.max(axis=1), 24.0, atol=1e-9)


def test_bad_table_fields_are_named():
    with pytest.raises(ValueError, match="contact_fraction"):
        Delta(contact_fraction=0.4)
    with pytest.raises(ValueError, match="amplitude"):
        Rhomb(amplitude=-1.0)


# --- microstep playback -----------------------------------------------------------------

def _player(drive=None, slew=SLEW, lim=LIM):
    return MicrostepPlayer(lim, slew, Rhomb.from_limits(lim) if drive is None else drive)


@pytest.mark.parametrize("n", [1, 4, 16])
def test_position_advances_by_rate_times_period(n):
    """r = 2**22 microsteps/s over T = 2**-12 s: 1024 microsteps = 1/8 step, exactly."""
    pl = _player()
    p0 = np.array([0.0, 100.0, 8191.0, -5000.5])
    rate = np.full(4, 2.0**22)
    _, p1, _, cut = pl.play(rate, p0, pl.targets(p0), T, n)
    np.testing.assert_array_equal(p1, p0 + 1024.0)
    np.testing.assert_array_equal(np.mod(pl.phase(p1) - pl.phase(p0), 1.0), 1024 / 8192)
    np.testing.assert_array_equal(cut, 0.0)


@pytest.mark.parametrize("drive", [Rhomb(), Delta(), Delta(contact_fraction=0.8)])
def test_voltages_are_the_table_at_the_substep_phases(drive):
    """Slew limit not binding (steepest ramp: A over (1 - c)/2 = 0.1 step for c = 0.8,
    240 V/step; at <= 2**21 microsteps/s = 256 steps/s, 6.2e4 V/s < 1.27e5 V/s):
    volts[j] = table at (p0 + j r T / n) / 8192, and nothing is cut."""
    n = 8
    pl = _player(drive)
    p0 = np.array([0.0, 3000.0, 7000.25])
    rate = np.array([2.0**21, 2.0**20, 3.0e5])
    volts, p1, clipped, _ = pl.play(rate, p0, pl.targets(p0), T, n)
    j = np.arange(n + 1)[:, None]
    want = table_channels(drive, (p0[None] + j * rate[None] * T / n) / M)
    np.testing.assert_allclose(volts, want, atol=1e-12)
    np.testing.assert_allclose(clipped, 0.0, atol=1e-12)


def test_a_negative_rate_plays_the_table_backwards():
    """volts[j] = table at decreasing phases (p0 - j |r| T / n) / 8192; for the Delta it is
    the 'lower' direction played forwards from -p0."""
    n = 8
    d = Delta()
    pl = _player(d)
    p0 = np.array([1000.0, 6000.0])
    rate = np.full(2, -(2.0**21))
    volts, p1, _, _ = pl.play(rate, p0, pl.targets(p0), T, n)
    j = np.arange(n + 1)[:, None]
    np.testing.assert_allclose(volts, d.channels_at_phase((p0 - j * 2.0**21 * T / n) / M),
                               atol=1e-12)
    np.testing.assert_array_equal(p1, p0 - 512.0)
    lower = _player(Delta(direction="lower"))
    v2, _, _, _ = lower.play(-rate, -p0, lower.targets(-p0), T, n)
    np.testing.assert_allclose(v2, volts, atol=1e-12)


def test_rate_is_capped_at_max_frequency_microsteps():
    """|r| <= 2500 x 8192 = 2.048e7 microsteps/s; the cut is reported."""
    pl = _player()
    cap = 2500.0 * 8192
    assert pl.max_rate == cap
    rate = np.array([2 * cap, -3 * cap, 0.5 * cap])
    r, cut = pl.clip_rate(rate)
    np.testing.assert_array_equal(r, [cap, -cap, 0.5 * cap])
    np.testing.assert_array_equal(cut, [cap, 2 * cap, 0.0])
    p0 = np.zeros(3)
    _, p1, _, cut2 = pl.play(rate, p0, np.zeros((3, 4)), 1e-4, 4)
    np.testing.assert_allclose(p1, r * 1e-4, rtol=1e-15)
    np.testing.assert_array_equal(cut2, cut)


def test_slew_limit_binds_at_top_rate():
    """At the cap (2500 steps/s) a Rhomb ramp needs 4 x 24 V x 2500 /s = 2.4e5 V/s > slew:
    each substep moves at most slew dt and the cut is reported."""
    pl = _player()
    n, period = 10, 1e-4
    volts, _, clipped, _ = pl.play(np.array([pl.max_rate]), np.zeros(1), np.zeros((1, 4)),
                                   period, n)
    assert np.max(np.abs(np.diff(volts, axis=0))) <= SLEW * period / n * (1 + 1e-12)
    assert clipped[0] > 0.0


def test_playback_is_independent_of_the_batch():
    pl = _player(Delta())
    rng = np.random.default_rng(3)
    rate = rng.uniform(-2e7, 2e7, 6)
    p0 = rng.uniform(-1e5, 1e5, 6)
    u0 = rng.uniform(0.0, 24.0, (6, 4))
    full = pl.play(rate, p0, u0, 1e-4, 5)
    for i in (0, 4):
        one = pl.play(rate[i:i + 1], p0[i:i + 1], u0[i:i + 1], 1e-4, 5)
        for a, b in zip(full, one, strict=True):
            np.testing.assert_array_equal(np.take(a, [i], axis=-1 if a.ndim == 1 else 1), b)


def test_any_periodic_drive_plays_at_its_table_phase():
    s = Sinusoid(frequency=1000.0)
    pl = _player(s, slew=1e12)
    p0 = np.array([2048.0])
    volts, _, _, _ = pl.play(np.array([2.0**20]), p0, pl.targets(p0), T, 4)
    np.testing.assert_allclose(volts[0, 0], s.channels(0.25 / 1000.0), atol=1e-12)


# --- park -------------------------------------------------------------------------------

def test_park_reaches_zero_within_ceil_v_over_slew_dt_steps():
    """From V, an output moving slew dt per substep is at 0 V from substep ceil(V / (slew
    dt)) on and above 0 V before it, strictly decreasing. (Voltages kept off exact multiples
    of slew dt, where float rounding of the repeated subtraction could cost one substep.)"""
    n, dt = 40, 1e-5
    lim = SLEW * (n * dt) / n  # ~1.27 V per substep, as the player computes it
    u0 = np.array([[24.0, 12.5, 0.0, 3.0], [lim * 7.5, 1.0, 24.0, 24.0]])
    pl = _player()
    volts, u1, parked = pl.park(u0, n * dt, n)
    assert np.all(parked) and np.all(u1 == 0.0)
    for i in range(2):
        for ch in range(4):
            v = volts[:, i, ch]
            k = math.ceil(u0[i, ch] / lim)
            assert np.all(v[k:] == 0.0)
            assert np.all(v[:k] > 0.0) and np.all(np.diff(v[:k + 1]) < 0.0)
            assert np.max(np.abs(np.diff(v))) <= lim * (1 + 1e-12)


def test_park_over_short_periods_reports_progress():
    pl = _player()
    u = np.full((1, 4), 24.0)
    steps = 0
    while True:
        _, u, parked = pl.park(u, 1e-5, 1)
        steps += 1
        if parked[0]:
            break
        assert steps < 100
    assert steps == math.ceil(24.0 / (SLEW * 1e-5))


def test_park_clips_to_the_voltage_range():
    lim = DriverLimits(voltage_min=5.0, voltage_max=24.0)
    pl = _player(lim=lim)
    _, u1, parked = pl.park(np.full((1, 4), 24.0), 1e-3, 100)
    np.testing.assert_array_equal(u1, 5.0)
    assert parked[0]


def test_player_arguments_are_checked():
    pl = _player()
    with pytest.raises(ValueError, match="substeps"):
        pl.play(np.zeros(1), np.zeros(1), np.zeros((1, 4)), T, 0)
    with pytest.raises(ValueError, match="period"):
        pl.play(np.zeros(1), np.zeros(1), np.zeros((1, 4)), -1.0, 1)
    with pytest.raises(ValueError, match=r"u0 must have shape \(2, 4\)"):
        pl.play(np.zeros(2), np.zeros(2), np.zeros((1, 4)), T, 1)
    with pytest.raises(ValueError, match="position"):
        pl.play(np.zeros(2), np.zeros(3), np.zeros((2, 4)), T, 1)
    with pytest.raises(ValueError, match="rate must be finite"):
        pl.clip_rate(np.array([np.nan]))
    with pytest.raises(TypeError, match="drive"):
        MicrostepPlayer(LIM, SLEW, "rhomb")
    with pytest.raises(ValueError, match="microsteps_per_step"):
        MicrostepPlayer(LIM, SLEW, Rhomb(), microsteps_per_step=0)


@pytest.mark.parametrize("drive", [Delta(), Delta(direction="lower"),
                                   Delta(contact_fraction=0.8, amplitude=30.0, offset=-3.0),
                                   Delta(phase_shift_deg=33.0, pair_shift_deg=170.0)])
def test_compiled_delta_is_the_numpy_delta_bit_for_bit(drive, monkeypatch):
    """The compiled Delta table (the microstep player's hot path) against the numpy
    reference, on random phases over many cycles, whole steps and signed zeros: exact."""
    from piezo_env.physics import compiled

    rng = np.random.default_rng(0)
    phase = np.concatenate([rng.uniform(-200.0, 200.0, 3999), np.arange(-8.0, 8.0, 1 / 64),
                            [0.0, -0.0, 3.0]]).reshape(-1, 7)
    fast = drive.channels_at_phase(phase)
    monkeypatch.setattr(compiled, "_delta_channels", None)
    ref = drive.channels_at_phase(phase)
    assert fast.shape == ref.shape == (*phase.shape, 4)
    np.testing.assert_array_equal(fast, ref)
