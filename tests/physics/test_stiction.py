"""The stiction law ('stiction'): holding at rest, the exact implicit solve, its special
cases, energy, step convergence, backend agreement and the calibration targets.

Sources of the expected values and tolerances:

* holding: the motor must hold its load unpowered (a PiezoLEGS-class motor does, with a
  holding force about 10 % above its stall force); drift < 1 nm over 1 s at 0 V for every
  load up to the holding force mu_c N, and sliding above it at the law's rate
  v = -(L0 - mu_c N) / (k N);
* the exact solve: a brute-force root of the rod balance (bisection of each leg's slip
  equation, then of the rod balance) on random states, to 1e-12 relative;
* special cases: mu_c = 0 with a rigid contact is the slip law (to 1e-12 relative);
* energy balance within 2 %, step convergence within 1 % on halving dt, numba = numpy to
  1e-10 relative over 10^4 steps (the thresholds of the other laws' tests);
* calibration targets (docs/model.md#calibration): lifting within 0.25 mm/s of eq. 22 at
  0-6 N, the lowering slope within 25 % of 0.49 mm/s/N and rising, holding force between
  1.0 and 1.3 times the tuned trapezoid's stall load.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from piezo_env.calibrate import (
    PAPER_DATA,
    STALL_SPEED,
    holding_force,
    model_speeds,
    tuned_speeds,
    tuned_stall_load,
)
from piezo_env.physics import Trapezoid, motor_tables, simulate
from piezo_env.physics.backends import get_backend
from piezo_env.physics.backends.numpy_backend import _solve_saturated, _solve_stick
from piezo_env.physics.friction import FrictionCoeffs, StictionLaw, make_law
from piezo_env.physics.kernel import StepOutputs
from piezo_env.physics.params import TABLE1, calibrated_params, calibration_record
from piezo_env.physics.simulate import DEFAULT_DT
from piezo_env.validate import energy_balance

CAL = calibrated_params()
NP = get_backend("numpy")
HOLD = holding_force(CAL)


def _at_rest(params, loads, duration, backend=None, friction="stiction"):
    """All electrodes at 0 V (a zero-amplitude trapezoid), the weight hung at t = 0."""
    return simulate(params, Trapezoid(amplitude=0.0), load=loads, duration=duration,
                    friction=friction, record_every=40, backend=backend)


# --- the law ---------------------------------------------------------------------------


def test_law_values_and_parameters():
    """mu = clip(k v + sigma0 clip(z + dt v, +/- mu_c/sigma0), +/- mu_max) (1e-15) with the
    friction scale on every coefficient; rigid: mu = sign(v) min(mu_max, mu_c + k |v|);
    mu_c > mu_max is refused."""
    p = CAL
    law = make_law("stiction", p)
    assert isinstance(law, StictionLaw) and law.n_states == 1 and law.piecewise_linear
    c = FrictionCoeffs(np.full((1, 5), 1.0), np.full((1, 5), 1.0), np.full((1, 5), 0.9))
    v = np.array([[-0.02, -1e-4, 0.0, 2e-4, 0.05]])
    z = np.array([[0.0, 1e-6, -2e-6, 3e-6, 0.0]])
    dt = 1e-5
    zc = p.stiction_mu / p.stiction_stiffness
    z1 = np.clip(z + dt * v, -zc, zc)
    expect = 0.9 * np.clip(p.stiction_slope * v + p.stiction_stiffness * z1,
                           -p.stiction_mu_max, p.stiction_mu_max)
    mu, _, zn = law(v, z, dt, c)
    np.testing.assert_allclose(mu, expect, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(zn, z1)
    k, mu_max = law.band(c)
    assert k[0, 0] == pytest.approx(0.9 * p.stiction_slope)
    assert mu_max[0, 0] == pytest.approx(0.9 * p.stiction_mu_max)
    assert law.stick_level(c)[0, 0] == pytest.approx(0.9 * p.stiction_mu)
    rigid = make_law("stiction", p.replace(stiction_stiffness=0.0))
    assert rigid.n_states == 0
    mu, _, _ = rigid(v, z, dt, c)
    np.testing.assert_allclose(mu, 0.9 * np.sign(v) * np.minimum(
        p.stiction_mu_max, p.stiction_mu + p.stiction_slope * np.abs(v)), atol=1e-15)
    with pytest.raises(ValueError, match="stiction_mu"):
        TABLE1.replace(stiction_mu=0.5, stiction_mu_max=0.3)


# --- holding -----------------------------------------------------------------------------


def test_holds_without_drift_up_to_the_holding_force():
    """0 V, weights up to 0.999 mu_c N hung at t = 0: after 0.1 s of settling the rod
    moves by less than 1 nm over the next second (it sticks exactly: no creep), and the
    sag is elastic (about L0 / (sigma0 N) at light loads). The slip law under the same
    weights slides at L0 / (k N) (more than 1 mm/s at 2 N)."""
    loads = np.array([0.0, 2.0, 4.0, 6.0, 9.0, 0.9 * HOLD, 0.99 * HOLD, 0.999 * HOLD])
    res = _at_rest(CAL, loads, 1.1)
    i0 = np.searchsorted(res.t, 0.1)
    x = res.rod_x
    drift = np.abs(x[i0:] - x[i0]).max(axis=0)
    assert np.all(drift < 1e-9), drift
    np.testing.assert_allclose(res.rod_v[-1], 0.0, atol=1e-12)
    sag = -x[i0, 1] / (loads[1] / (CAL.stiction_stiffness * CAL.preload))
    assert 0.9 < sag < 1.2  # elastic, plus the legs' own compliance
    slip = _at_rest(CAL, [2.0], 0.05, friction="slip")
    assert -slip.rod_v[-1, 0] > 1e-3


@pytest.mark.parametrize("over", [1.001, 1.01, 1.1])
def test_slides_above_the_holding_force(over):
    """Above mu_c N the rod slides at v = -(L0 - mu_c N) / (k N), the sliding branch
    mu_c + k |v| (0.5 % after 0.2 s)."""
    load = over * HOLD
    res = _at_rest(CAL, [load], 0.2)
    v = -(load - HOLD) / (CAL.stiction_slope * CAL.preload)
    assert res.rod_v[-1, 0] == pytest.approx(v, rel=5e-3)


def test_holding_on_numpy_matches_numba():
    """The numpy reference holds too: 0.05 s at 0.99 mu_c N, the same trajectory as numba
    (1e-10) and no motion over the last 0.02 s (< 1e-12 m)."""
    a = _at_rest(CAL, [3.0, 0.99 * HOLD], 0.05, backend="numpy")
    b = _at_rest(CAL, [3.0, 0.99 * HOLD], 0.05, backend="numba")
    np.testing.assert_allclose(a.rod_x, b.rod_x, rtol=1e-10, atol=1e-10 * np.abs(b.rod_x).max())
    late = a.t > 0.03
    assert np.ptp(a.rod_x[late], axis=0).max() < 1e-12


# --- the exact solve ---------------------------------------------------------------------


def _random_contacts(seed, m=40):
    rng = np.random.default_rng(seed)
    normal = rng.uniform(0.0, 30.0, (m, 4)) * (rng.uniform(size=(m, 4)) > 0.2)
    w = rng.normal(0.0, 5e-3, (m, 4)) * rng.choice([1e-3, 1.0, 30.0], (m, 1))
    vn = rng.normal(0.0, 5e-3, m)
    g = rng.uniform(1e-5, 1e-3, m)
    load = rng.uniform(0.0, 25.0, m)
    scale = rng.uniform(0.8, 1.2, (m, 1))
    return normal, w, vn, g, load, scale, rng


def _brute_force_friction(law, c, n, s, h, z0, dt):
    """Every leg: solve u + h n mu(u) = s by bisection with the law's own mu(u) (rigid:
    the stick segment |s| <= h n mu_c first), and return n mu(u); arrays (M, 4)."""
    lo, hi = -np.abs(s) - 1.0, np.abs(s) + 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        up = mid + h * n * law(mid, z0, dt, c)[0] - s > 0.0
        lo, hi = np.where(up, lo, mid), np.where(up, mid, hi)
    f = n * law(0.5 * (lo + hi), z0, dt, c)[0]
    if law.n_states == 0:
        f = np.where(np.abs(s) <= h * n * law.stick_level(c), s / h, f)
    return f


@pytest.mark.parametrize("stiffness", [0.0, None])
def test_exact_solve_matches_a_brute_force_root(stiffness):
    """On random contacts (loads, slips, bristle states, scales, legs out of contact),
    the exact solve's rod velocity is the root of the rod balance
    rho(v) = v - vn - g (sum_i f_i(v) - L0) found by bisection with brute-force leg
    frictions (1e-12 relative), and its frictions are those legs' (1e-9 N)."""
    p = CAL if stiffness is None else CAL.replace(stiction_stiffness=stiffness)
    law = make_law("stiction", p)
    normal, w, vn, g, load, scale, rng = _random_contacts(3)
    m = normal.shape[0]
    h, dt = 2.7e-3, DEFAULT_DT
    zc = p.stiction_mu / max(p.stiction_stiffness, 1e-300)
    z0 = rng.uniform(-zc, zc, (m, 4)) if law.n_states else np.zeros((m, 4))
    c = FrictionCoeffs(np.ones((m, 1)), np.ones((m, 1)), scale)
    cond = SimpleNamespace(friction=c, load=load)
    v, fric, _ = _solve_stick(law, cond, normal, w, h, g, vn, z0, dt)

    def rho(x):
        f = _brute_force_friction(law, c, normal, w - x[:, None], h, z0, dt)
        return x - vn - g * (f.sum(axis=1) - load)

    lo, hi = np.full(m, -10.0), np.full(m, 10.0)
    for _ in range(120):
        mid = 0.5 * (lo + hi)
        up = rho(mid) > 0.0
        lo, hi = np.where(up, lo, mid), np.where(up, mid, hi)
    vb = 0.5 * (lo + hi)
    np.testing.assert_allclose(v, vb, rtol=1e-12, atol=1e-15)
    fb = _brute_force_friction(law, c, normal, w - vb[:, None], h, z0, dt)
    np.testing.assert_allclose(fric, fb, rtol=0, atol=1e-9)
    assert np.any(np.abs(fric) < normal * law.stick_level(c) * 0.999)  # some legs stick
    assert np.any(np.abs(fric) > normal * law.stick_level(c) * 1.001)  # some slide


def test_no_stick_level_is_the_slip_solve():
    """The stick solve with mu_c = 0 and a rigid contact gives the slip law's solve (the
    same breakpoints, fewer of them): rod velocity and frictions to 1e-12 relative on
    random contacts, and 10^4 steps of the paper trapezoid to 1e-12 relative."""
    p = CAL.replace(stiction_mu=0.0, stiction_stiffness=0.0,
                    stiction_slope=CAL.friction_slope_lift, stiction_mu_max=CAL.friction_mu_max)
    stick, slip = make_law("stiction", p), make_law("slip", p)
    normal, w, vn, g, load, scale, _ = _random_contacts(5, m=200)
    m = normal.shape[0]
    c = FrictionCoeffs(np.full((m, 1), p.friction_slope_lift), np.full((m, 1), p.friction_mu_max),
                       scale)

    cond = SimpleNamespace(friction=c, load=load)
    z0 = np.zeros((m, 4))
    v1, f1, _ = _solve_stick(stick, cond, normal, w, 2.7e-3, g, vn, z0, DEFAULT_DT)
    v2, f2, _ = _solve_saturated(slip, cond, normal, w, 2.7e-3, g, vn, z0, DEFAULT_DT)
    np.testing.assert_allclose(v1, v2, rtol=1e-12, atol=1e-12 * np.abs(v2).max())
    np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=1e-12 * np.abs(f2).max())
    d = Trapezoid()
    a = simulate(p, d, load=[0.0, 3.0, 6.0], duration=10_000 * DEFAULT_DT, friction="stiction",
                 backend="numpy", record_every=10)
    b = simulate(p, d, load=[0.0, 3.0, 6.0], duration=10_000 * DEFAULT_DT, friction="slip",
                 backend="numpy", record_every=10)
    for name in ("rod_x", "rod_v", "friction", "tip"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * np.abs(y).max(), err_msg=name)


# --- energy, step, backends --------------------------------------------------------------


@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_energy_balance(direction):
    """Electrical in = mechanical out + damping + friction + stored change within 2 %
    over 10 steady cycles (the elastic-plastic element's energy, periodic, is counted in
    the friction term)."""
    eb = energy_balance(CAL, (0.0, 3.0, 6.0), direction=direction, friction="stiction")
    assert np.all(np.abs(eb["residual_rel"]) < 0.02), eb["residual_rel"]
    assert np.all(eb["friction"] > 0.0)


@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_halving_the_step(direction):
    """The mean speed over the paper trapezoid's last 5 of 14 cycles changes by < 1 % when
    dt is halved, at 0-6 N."""
    d = Trapezoid(direction=direction)
    loads = [0.0, 2.0, 4.0, 6.0]
    a, b = (simulate(CAL, d, load=loads, duration=14 / d.frequency, friction="stiction",
                     dt=h).mean_speed(5) for h in (DEFAULT_DT, DEFAULT_DT / 2))
    np.testing.assert_allclose(a, b, rtol=0.01)


@pytest.mark.parametrize("stiffness", [None, 0.0])
def test_numba_agrees_with_numpy(stiffness):
    """Every output of every step and the final state (bristle deflections included) over
    10^4 steps, multi-rate, per-motor load, direction, preload, friction scale and
    actuation: numba = numpy to 1e-10 relative (each field against its largest magnitude)."""
    p = CAL if stiffness is None else CAL.replace(stiction_stiffness=stiffness)
    dts = (DEFAULT_DT, DEFAULT_DT / 2)
    tables = motor_tables(p, dts, "stiction")
    m = 7
    rng = np.random.default_rng(0)
    cond = tables.conditions(m, load=rng.uniform(0.0, 12.0, m),
                             direction=np.where(np.arange(m) % 3 == 2, "lower", "lift"),
                             preload=p.preload * rng.uniform(0.8, 1.2, m),
                             friction_scale=rng.uniform(0.8, 1.2, m),
                             actuation=rng.uniform(0.9, 1.1, m))
    rate = np.arange(m) % 2
    ks = np.arange(10_001) * dts[0]
    per_rate = np.stack([Trapezoid().electrodes(ks * (d / dts[0])) for d in dts])
    volts = np.ascontiguousarray(per_rate[rate].transpose(1, 0, 2))
    st = tables.initial_state(m)
    ra = get_backend("numba").run(tables, st, volts, cond, rate, record_every=1)
    rb = NP.run(tables, st, volts, cond, rate, record_every=1)

    def close(name, a, b):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * np.abs(b).max() + 1e-300,
                                   err_msg=name)

    for name in StepOutputs._fields:
        close(name, ra.records[name], rb.records[name])
    for name in rb.state._fields:
        close("state." + name, getattr(ra.state, name), getattr(rb.state, name))
    assert np.ptp(rb.records["rod_x"]) > 0.0
    if stiffness is None:
        assert np.abs(rb.state.friction_z).max() > 0.0


# --- calibration targets -----------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_speeds():
    return model_speeds(CAL, PAPER_DATA, friction="stiction")


def test_lifting_follows_eq22(paper_speeds):
    """Lifting under the paper trapezoid within 0.25 mm/s of eq. 22, 0-6 N."""
    lift, _ = paper_speeds
    loads = np.asarray(PAPER_DATA.lift_load)
    sel = loads <= 6.0
    dev = lift[sel] * 1e3 - (5.072 - 0.64 * loads[sel])
    assert np.abs(dev).max() < 0.25, dev


def test_lowering_slope(paper_speeds):
    """Lowering: the speed rises with the load (the text's trend) with a slope within 25 %
    of 0.49 mm/s per N (least-squares line, 0-6 N), one friction slope for both
    directions."""
    _, lower = paper_speeds
    loads = np.asarray(PAPER_DATA.lower_load)
    sel = loads <= 6.0
    slope = np.polyfit(loads[sel], lower[sel] * 1e3, 1)[0]
    assert 0.75 * 0.49 < slope < 1.25 * 0.49, slope


def test_holding_force_over_stall_load():
    """The holding force mu_c N is 1.0-1.3 times the stored stall load of the tuned
    trapezoid, and the stall is where the stored record puts it: the best trapezoid of
    the search still lifts 0.5 N below it and no longer lifts (STALL_SPEED) 0.5 N above."""
    st = calibration_record()["stiction"]
    stall = st["stall"]["stall_load_n"]
    assert 1.0 <= HOLD / stall <= 1.3
    v, _ = tuned_speeds(CAL, [stall - 0.5, stall + 0.5], "stiction")
    assert v[0] > STALL_SPEED and v[1] <= STALL_SPEED, v


@pytest.mark.slow
def test_stall_search_reproduces_the_stored_stall():
    """A fresh stall search (~1 min) finds the stored stall load within 0.1 N."""
    st = calibration_record()["stiction"]
    got = tuned_stall_load(CAL, "stiction")["stall_load_n"]
    assert got == pytest.approx(st["stall"]["stall_load_n"], abs=0.1)
