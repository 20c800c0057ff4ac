"""Friction laws (piezo_env.physics.friction) and drives (piezo_env.physics.drives).

Expected values: the laws' defining formulas (paper eqs. 20-21 with saturation; Coulomb;
LuGre steady state, docs/model.md#friction-laws), the analytic sliding speed of a
rod on static legs, and the paper's drive description (24 V, 925 Hz, 90 deg between the
stacks, pairs in antiphase). Each test states its tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_env.physics.drives import (
    CHANNEL_OF_ELECTRODE,
    CHANNELS,
    ELECTRODES,
    PAPER_TRAPEZOID,
    Sinusoid,
    Trapezoid,
    WaveformTable,
    channels_to_electrodes,
    electrodes_to_channels,
)
from piezo_env.physics.friction import LAWS, FrictionCoeffs, make_law
from piezo_env.physics.params import GRAVITY, TABLE1, calibrated_params
from piezo_env.physics.simulate import simulate

CAL = calibrated_params()


def _coeffs(slope=30.0, mu_max=0.3, scale=1.0, shape=(1, 1)):
    return FrictionCoeffs(np.full(shape, slope), np.full(shape, mu_max), np.full(shape, scale))


# --- friction laws -----------------------------------------------------------------------------


def test_law_registry():
    """The four friction laws are registered; an unknown name raises naming 'friction'."""
    assert set(LAWS) == {"slip", "coulomb", "lugre", "stiction"}
    for name in LAWS:
        assert make_law(name, TABLE1).name == name
    with pytest.raises(ValueError, match="friction"):
        make_law("viscous", TABLE1)


def test_slip_law_linear_band_and_saturation():
    """mu = k v_s inside |k v_s| < mu_max (exact, 1e-12), = +/- mu_max outside; slope
    d mu/d v_s = k inside and 0 outside; the scale multiplies mu and the band; odd in v_s."""
    law = make_law("slip", TABLE1)
    k, mu_max = 32.9, 0.3
    c = _coeffs(k, mu_max, shape=(1, 6))
    v = np.array([[-0.05, -0.005, 0.0, 0.001, 0.009, 0.05]])
    mu, dmu, z = law(v, np.zeros_like(v), 1e-5, c)
    expect = np.clip(k * v, -mu_max, mu_max)
    np.testing.assert_allclose(mu, expect, atol=1e-12)
    inside = np.abs(k * v) < mu_max
    np.testing.assert_allclose(dmu, np.where(inside, k, 0.0))
    assert mu[0, 0] == -mu_max and mu[0, -1] == mu_max
    np.testing.assert_allclose(law(-v, z, 1e-5, c)[0], -mu, atol=1e-15)
    mu2, _, _ = law(v, z, 1e-5, _coeffs(k, mu_max, 0.5, shape=(1, 6)))
    np.testing.assert_allclose(mu2, 0.5 * expect, atol=1e-12)
    slope, sat = law.band(_coeffs(k, mu_max, 0.5))
    assert slope[0, 0] == pytest.approx(0.5 * k) and sat[0, 0] == pytest.approx(0.5 * mu_max)


def test_slip_law_uses_direction_slopes():
    """Motor conditions take the lifting slope for 'lift' and the lowering slope for
    'lower' (per motor), and mu_max from the parameters."""
    from piezo_env.physics.kernel import motor_tables

    m = motor_tables(CAL, 12.5e-6)
    cond = m.conditions(3, [0.0, 1.0, 2.0], ["lift", "lower", "lift"])
    np.testing.assert_allclose(cond.friction.slope[:, 0], [CAL.friction_slope_lift,
                                                           CAL.friction_slope_lower,
                                                           CAL.friction_slope_lift])
    np.testing.assert_allclose(cond.friction.mu_max, CAL.friction_mu_max)
    np.testing.assert_allclose(cond.mass, CAL.rod_mass + np.array([0.0, 1.0, 2.0]) / GRAVITY)


def test_coulomb_law():
    """Regularised Coulomb: mu = mu_c for v_s >= v_reg, -mu_c for v_s <= -v_reg, linear
    (mu_c v_s / v_reg) inside (exact, 1e-12); slope mu_c / v_reg inside, 0 outside."""
    p = TABLE1
    law = make_law("coulomb", p)
    mu_c, vr = p.coulomb_mu, p.coulomb_velocity
    v = np.array([[-1e-2, -vr, -0.3 * vr, 0.0, 0.7 * vr, 2 * vr, 1.0]])
    c = _coeffs(shape=v.shape)
    mu, dmu, _ = law(v, np.zeros_like(v), 1e-5, c)
    np.testing.assert_allclose(mu, mu_c * np.clip(v / vr, -1, 1), atol=1e-12)
    np.testing.assert_allclose(dmu, np.where(np.abs(v) < vr, mu_c / vr, 0.0))
    slope, sat = law.band(_coeffs())
    assert slope[0, 0] == pytest.approx(mu_c / vr) and sat[0, 0] == pytest.approx(mu_c)


def test_lugre_steady_state():
    """LuGre at constant slip v: the bristle state converges to z = sign(v) g(v) / sigma0
    and mu to sign(v) g(v) + sigma2 v, g(v) = mu_c + (mu_s - mu_c) exp(-(v/v_s)^2)
    (Canudas de Wit et al. 1995), to 1e-9 relative, for slips from 0.1 to
    20 mm/s of both signs. sigma2 = 2 s/m here so the viscous term counts. Implicit Euler
    has the continuous steady state as its fixed point; its time constant is
    g / (sigma0 |v|) (24 ms at 0.1 mm/s), so 4000 steps of 0.5 ms (80 of them)."""
    p = TABLE1.replace(lugre_sigma2=2.0, lugre_sigma0=1e5)  # 1995 stiffness
    law = make_law("lugre", p)
    v = np.array([[-2e-2, -1e-3, -2e-4, 1e-4, 5e-4, 1e-3, 3e-3, 2e-2]])
    c = _coeffs(shape=v.shape)
    z = np.zeros_like(v)
    for _ in range(4000):
        mu, _, z = law(v, z, 5e-4, c)
    g = p.coulomb_mu + (p.lugre_mu_static - p.coulomb_mu) * np.exp(
        -((v / p.lugre_stribeck_velocity) ** 2))
    np.testing.assert_allclose(z, np.sign(v) * g / p.lugre_sigma0, rtol=1e-9)
    np.testing.assert_allclose(mu, np.sign(v) * g + p.lugre_sigma2 * v, rtol=1e-9)
    np.testing.assert_allclose(law.g(v), g, rtol=1e-12)


def test_lugre_derivative_matches_finite_difference():
    """The LuGre slope d mu / d v_s returned for Newton equals a central difference of mu
    over v_s at fixed start state z (relative 1e-5)."""
    p = TABLE1.replace(lugre_sigma2=0.5)
    law = make_law("lugre", p)
    c = _coeffs(shape=(1, 5))
    v = np.array([[-3e-3, -4e-4, 2e-4, 1e-3, 6e-3]])
    z = np.array([[1e-6, -2e-6, 0.5e-6, 2.9e-6, -1e-6]])
    dt, h = 12.5e-6, 1e-9
    _, dmu, _ = law(v, z, dt, c)
    fd = (law(v + h, z, dt, c)[0] - law(v - h, z, dt, c)[0]) / (2 * h)
    np.testing.assert_allclose(dmu, fd, rtol=1e-5)


# --- the implicit step against analytic sliding -----------------------------------------------


def _static_legs_run(params, load, direction, friction="slip", cycles=10.0):
    """Zero voltage (legs at rest apart from the static friction deflection) and a
    hanging load: the rod slides on four equal legs, each carrying N/4."""
    drive = Trapezoid(amplitude=0.0, direction=direction)
    return simulate(params, drive, load=load, duration=cycles / drive.frequency,
                    friction=friction)


@pytest.mark.parametrize("direction", ["lift", "lower"])
@pytest.mark.parametrize("load", [1.0, 5.0, 12.0])
def test_slip_law_sliding_speed(direction, load):
    """Static legs, slip law, unsaturated (L0 < mu_max N = 15 N): each leg carries N/4
    (equal heights), the slip of every leg is -v (tips at rest), and the rod settles where
    the total friction k (-v) N balances L0: v = -L0 / (k N), k the direction's slope.
    Within 0.2 % after 10 cycles (time constant (m_rod + L0/g) / (k N) < 0.1 ms)."""
    res = _static_legs_run(CAL, [load], direction)
    k = CAL.friction_slope(direction)
    v_exact = -load / (k * CAL.preload)
    np.testing.assert_allclose(res.normal[-1, 0], CAL.preload / 4, rtol=1e-9)
    assert abs(v_exact) * k < CAL.friction_mu_max  # unsaturated, as assumed
    assert res.rod_v[-1, 0] == pytest.approx(v_exact, rel=2e-3)
    np.testing.assert_allclose(res.friction[-1, 0].sum(), load, rtol=2e-3)
    np.testing.assert_allclose(res.tip_velocity[-1, 0], 0.0, atol=1e-6 * abs(v_exact))


def test_slip_law_saturated_free_fall():
    """Static legs, slip law, L0 = 20 N > mu_max N = 15 N: friction saturates at mu_max N
    and the rod accelerates downwards at a = -(L0 - mu_max N) / (m_rod + L0/g); the
    velocity's slope over the second half of 10 cycles matches within 0.5 %."""
    load = 20.0
    res = _static_legs_run(CAL, [load], "lift")
    a_exact = -(load - CAL.friction_mu_max * CAL.preload) / (CAL.rod_mass + load / GRAVITY)
    half = res.t > res.t[-1] / 2
    a = np.polyfit(res.t[half], res.rod_v[half, 0], 1)[0]
    assert a == pytest.approx(a_exact, rel=5e-3)
    np.testing.assert_allclose(res.friction[-1, 0], CAL.friction_mu_max * CAL.preload / 4,
                               rtol=1e-9)


def test_coulomb_creep_speed():
    """Static legs, regularised Coulomb, L0 = 5 N < mu_c N: the rod creeps at the speed
    where the linear regularisation balances the load, v = -L0 v_reg / (mu_c N), 0.2 %."""
    load = 5.0
    res = _static_legs_run(CAL, [load], "lift", friction="coulomb")
    v_exact = -load * CAL.coulomb_velocity / (CAL.coulomb_mu * CAL.preload)
    assert res.rod_v[-1, 0] == pytest.approx(v_exact, rel=2e-3)


# --- drives ------------------------------------------------------------------------------------


def test_paper_trapezoid_defaults():
    """The paper's drive (Figs. 3-4, text): 24 V amplitude, 925 Hz, 90 deg between the
    stacks, the pairs in antiphase; quarter ramps (docs/model.md#drive)."""
    d = PAPER_TRAPEZOID
    assert (d.amplitude, d.frequency, d.phase_shift_deg, d.pair_shift_deg) == (24.0, 925.0,
                                                                               90.0, 180.0)
    assert d.ramp_fraction == 0.25 and d.offset == 0.0 and d.direction == "lift"


@pytest.mark.parametrize("ramp", [0.05, 0.25, 0.4])
def test_trapezoid_levels_and_ramp_fraction(ramp):
    """Unit trapezoid: low level = offset, high = offset + amplitude (exact); the fraction
    of the cycle spent strictly between the levels is 2 * ramp_fraction, and the high and
    low plateaus each last (1 - 2 ramp) / 2 (to the sampling, 1e-4 of a cycle); the ramps
    are linear."""
    d = Trapezoid(amplitude=20.0, offset=-2.0, ramp_fraction=ramp)
    ph = (np.arange(100_000) + 0.5) / 100_000
    v = d.voltage(ph)
    assert v.min() == pytest.approx(-2.0) and v.max() == pytest.approx(18.0)
    between = (v > -2.0 + 1e-9) & (v < 18.0 - 1e-9)
    assert between.mean() == pytest.approx(2 * ramp, abs=1e-4)
    assert np.isclose(v, 18.0).mean() == pytest.approx((1 - 2 * ramp) / 2, abs=1e-4)
    assert np.isclose(v, -2.0).mean() == pytest.approx((1 - 2 * ramp) / 2, abs=1e-4)
    rise = ph < ramp
    np.testing.assert_allclose(v[rise], -2.0 + 20.0 * ph[rise] / ramp, atol=1e-9)


def _shift(d, t, channel, lag_cycles):
    """Channel `channel` equals channel 0 delayed by lag_cycles of a period."""
    c = d.channels(t)
    c0 = d.channels(t - lag_cycles / d.frequency)[:, 0]
    return np.max(np.abs(c[:, channel] - c0))


@pytest.mark.parametrize("drive", [PAPER_TRAPEZOID, Sinusoid(), Trapezoid(ramp_fraction=0.1)])
def test_channel_phases(drive):
    """Channels (A upper, A lower, B upper, B lower) are one waveform delayed by
    (0, 90, 180, 270) deg when lifting (lower stack lags 90 deg, pair B in antiphase), and
    by (0, -90, 180, 90) deg when lowering (stack shift reversed); exact to 1e-9 V."""
    t = np.linspace(0.0, 3 / drive.frequency, 997)
    assert CHANNELS == ("A_upper", "A_lower", "B_upper", "B_lower")
    for ch, lag in ((1, 0.25), (2, 0.5), (3, 0.75)):
        assert _shift(drive, t, ch, lag) < 1e-9
    import dataclasses

    low = dataclasses.replace(drive, direction="lower")
    for ch, lag in ((1, -0.25), (2, 0.5), (3, 0.25)):
        assert _shift(low, t, ch, lag) < 1e-9


def test_sinusoid_shape():
    """offset + amplitude (1 - cos 2 pi phase) / 2: 0 V at phase 0, A/2 at 0.25, A at 0.5
    (1e-12), periodic."""
    s = Sinusoid(amplitude=24.0)
    np.testing.assert_allclose(s.voltage(np.array([0.0, 0.25, 0.5, 0.75, 1.0])),
                               [0.0, 12.0, 24.0, 12.0, 0.0], atol=1e-12)
    t = np.linspace(0, 1e-3, 50)
    np.testing.assert_allclose(s.channels(t), s.channels(t + 1 / s.frequency), atol=1e-9)


def test_waveform_table_interpolation_and_periodicity():
    """A sampled cycle: at phase k/K it plays sample k, halfway it plays the mean of its
    neighbours, and between the last and the first sample it wraps (periodic); exact to
    1e-12. Played on the channels with the same phase shifts as the other drives."""
    samples = np.array([0.0, 10.0, 24.0, 6.0, -3.0])
    w = WaveformTable(samples=samples, frequency=1000.0)
    k = samples.size
    ph = np.arange(k) / k
    np.testing.assert_allclose(w.voltage(ph), samples, atol=1e-12)
    mid = (np.arange(k) + 0.5) / k
    np.testing.assert_allclose(w.voltage(mid), 0.5 * (samples + np.roll(samples, -1)),
                               atol=1e-12)
    np.testing.assert_allclose(w.voltage(ph + 1.0), samples, atol=1e-12)
    np.testing.assert_allclose(w.voltage(ph + 3.0), samples, atol=1e-9)
    np.testing.assert_allclose(w.voltage(np.array([0.9, 0.95])), [-1.5, -0.75], atol=1e-12)
    t = np.linspace(0.0, 2e-3, 101)
    assert _shift(w, t, 1, 0.25) < 1e-9 and _shift(w, t, 2, 0.5) < 1e-9


def test_waveform_table_reproduces_trapezoid():
    """A 4-sample table [0, 24, 24, 0] is exactly the paper trapezoid (piecewise linear with
    quarter ramps): all channels agree within 1e-9 V."""
    w = WaveformTable(samples=np.array([0.0, 24.0, 24.0, 0.0]))
    t = np.linspace(0.0, 2 / 925, 777)
    np.testing.assert_allclose(w.electrodes(t), PAPER_TRAPEZOID.electrodes(t), atol=1e-9)


def test_channels_to_electrodes_wiring():
    """Legs 1 and 3 form pair A (channels A upper/lower), legs 2 and 4 pair B; electrode
    order leg1 U, leg1 L, leg2 U, ..., leg4 L. electrodes_to_channels sums the two legs of
    a channel (charges and currents add on a channel)."""
    assert ELECTRODES == ("leg1_upper", "leg1_lower", "leg2_upper", "leg2_lower",
                          "leg3_upper", "leg3_lower", "leg4_upper", "leg4_lower")
    ch = np.array([[1.0, 2.0, 3.0, 4.0]])
    e = channels_to_electrodes(ch)
    np.testing.assert_array_equal(e, [[1, 2, 3, 4, 1, 2, 3, 4]])
    np.testing.assert_array_equal(CHANNEL_OF_ELECTRODE, [0, 1, 2, 3, 0, 1, 2, 3])
    np.testing.assert_array_equal(electrodes_to_channels(e), 2 * ch)
    t = np.array([0.1e-3, 0.3e-3, 0.77e-3])
    el = PAPER_TRAPEZOID.electrodes(t)
    np.testing.assert_array_equal(el[:, 0:2], el[:, 4:6])  # leg 1 == leg 3
    np.testing.assert_array_equal(el[:, 2:4], el[:, 6:8])  # leg 2 == leg 4
    np.testing.assert_array_equal(el[:, 0:4], PAPER_TRAPEZOID.channels(t))


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Trapezoid(frequency=-1.0), "frequency"),
        (lambda: Trapezoid(frequency=math.nan), "frequency"),
        (lambda: Trapezoid(amplitude=math.inf), "amplitude"),
        (lambda: Trapezoid(ramp_fraction=0.0), "ramp_fraction"),
        (lambda: Trapezoid(ramp_fraction=0.6), "ramp_fraction"),
        (lambda: Trapezoid(phase_shift_deg=400.0), "phase_shift_deg"),
        (lambda: Trapezoid(direction="up"), "direction"),
        (lambda: Sinusoid(offset=math.nan), "offset"),
        (lambda: WaveformTable(samples=np.array([1.0])), "samples"),
        (lambda: WaveformTable(samples=np.array([0.0, math.nan, 1.0])), "samples"),
        (lambda: WaveformTable(samples=np.zeros((2, 3))), "samples"),
    ],
)
def test_bad_drive_raises(make, field):
    """Drives with non-finite or out-of-range settings: ValueError naming the field."""
    with pytest.raises(ValueError, match=field):
        make()
