"""The motor (piezo_env.physics.motor / simulate) against the paper and against itself.

Expected values: the paper's text and eqs. 22-23 (read as in docs/model.md#friction),
the full FEM (Newmark) for the free leg, and conservation laws (energy, normal force).
Each test states its tolerance and the source of the expected value.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from piezo_env.physics.drives import PAPER_TRAPEZOID, Trapezoid
from piezo_env.physics.element import LegFEM
from piezo_env.physics.params import TABLE1, MotorParams, calibrated_params
from piezo_env.physics.simulate import DEFAULT_DT, simulate
from piezo_env.validate import (
    energy_balance,
    free_leg_response,
    rhombus_metrics,
    run_validation,
)

CAL = calibrated_params()
CYCLES = 14  # as the calibration: 14 cycles, speed over the last 5
PERIOD = 1.0 / PAPER_TRAPEZOID.frequency
PAPER_LOADS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


@cache
def _speeds(params: MotorParams, direction: str, loads: tuple, dt: float = DEFAULT_DT,
            friction: str = "slip"):
    """Mean rod speed [m/s] over the last 5 of 14 cycles, all loads in one batched run."""
    drive = Trapezoid(direction=direction)
    res = simulate(params, drive, load=np.array(loads), duration=CYCLES * PERIOD, dt=dt,
                   friction=friction)
    return res.mean_speed(cycles=5)


# --- convergence -------------------------------------------------------------------------


@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_halving_the_step_changes_speed_by_under_one_percent(direction):
    """Paper trapezoid, calibrated set, loads 0, 2, 4, 6 N: the mean rod speed at
    dt = 12.5 us and at 6.25 us differ by less than 1 % of the speed."""
    loads = (0.0, 2.0, 4.0, 6.0)
    v1 = _speeds(CAL, direction, loads, DEFAULT_DT)
    v2 = _speeds(CAL, direction, loads, DEFAULT_DT / 2)
    rel = np.abs(v1 / v2 - 1.0)
    assert np.all(rel < 0.01), rel


# --- paper trapezoid: free leg -------------------------------------------------------------


@pytest.fixture(scope="module")
def free_raw():
    return free_leg_response(TABLE1)


def test_free_tip_path_is_a_rhombus(free_raw):
    """Fig. 5: the free tip (full FEM, raw set, steady cycle) traces a rhombus with its
    vertices on the axes: at the axial maximum the transverse position is within 10 % of
    the amplitude from its mean; at the transverse extremes the axial position is within
    10 % of the axial amplitude from its mid level; and the path correlates with the
    quasi-static rhombus (the static FEM tip of each voltage sample) with r > 0.98 in both
    components (the leg lags by ~beta = 20 us, 2 % of a cycle)."""
    m = rhombus_metrics(free_raw)
    assert abs(m["transverse_at_axial_max_rel"]) < 0.10
    assert abs(m["axial_at_transverse_max_rel"]) < 0.10
    assert abs(m["axial_at_transverse_min_rel"]) < 0.10
    assert m["corr_axial_with_rhombus"] > 0.98
    assert m["corr_transverse_with_rhombus"] > 0.98


def test_free_tip_rhombus_vertex_order(free_raw):
    """The vertices come in the drive order (phase 0: rest, 0.25: transverse extreme,
    0.5: axial maximum, 0.75: other transverse extreme), each within 0.05 of a cycle
    after its quasi-static phase (lag ~ beta f = 0.02)."""
    sel = free_raw["last"]
    ph = free_raw["phase"][sel]
    a, y = free_raw["tip"][sel, 0], free_raw["tip"][sel, 1]

    def lag(i, nominal):
        return (ph[i] - nominal) % 1.0

    assert lag(np.argmax(a), 0.5) < 0.05
    assert lag(np.argmin(a), 0.0) < 0.05
    assert lag(np.argmin(y), 0.25) < 0.05  # upper stack extended: tip towards -y
    assert lag(np.argmax(y), 0.75) < 0.05


def test_free_tip_transverse_amplitude_near_paper(free_raw):
    """Raw Table 1 set, free leg, steady cycle of the paper trapezoid: transverse amplitude
    (half peak-to-peak) within 15 % of the paper's 1.24 um. Note: the static
    closed form is 1.111 um and the beta = 2e-5 s damping lags the triangular transverse
    drive by ~20 us, so the dynamic value is ~1.054 um, -15.0 %: at the edge of the band."""
    y = free_raw["tip"][free_raw["last"], 1]
    amp = 0.5 * (y.max() - y.min())
    assert abs(amp / 1.24e-6 - 1.0) < 0.15, amp


def test_reduced_motor_leg_matches_free_fem_amplitude(free_raw):
    """The unloaded motor with no preload (the rod never touches: preload 0 N) leaves its
    legs free; leg 1's tip path in the reduced motor model equals the full FEM free leg
    within 1 % of the amplitude (max abs difference, same voltage samples)."""
    p = TABLE1.replace(preload=0.0)
    res = simulate(p, PAPER_TRAPEZOID, load=0.0, duration=3 * PERIOD)
    t = res.t
    sel = t > t[-1] - PERIOD + 1e-12
    tip = res.tip[sel, 0, 0, :]  # (T, 2) axial, transverse
    ref_t = free_raw["t"]
    ref = np.stack([np.interp(t[sel], ref_t, free_raw["tip"][:, j]) for j in range(2)], 1)
    amp = 0.5 * (ref.max(axis=0) - ref.min(axis=0))
    assert np.all(np.max(np.abs(tip - ref), axis=0) < 0.01 * amp)


# --- paper trapezoid: speed against load ------------------------------------------------------


def test_calibrated_lifting_speed_follows_eq22():
    """Calibrated (default) set, lifting, L0 = 0..6 N: speed within 0.25 mm/s of eq. 22,
    v = 5.072 - 0.64 L0 mm/s."""
    v = _speeds(CAL, "lift", PAPER_LOADS)
    eq22 = (5.072 - 0.64 * np.array(PAPER_LOADS)) * 1e-3
    assert np.all(np.abs(v - eq22) < 0.25e-3), (v - eq22) * 1e3


def test_calibrated_lowering_speed_rises_with_load():
    """Calibrated set, lowering, L0 = 0..6 N: the rod moves down (v < 0), its speed rises
    with load at every step, and the least-squares slope is within 25 % of the 0.49 mm/s/N
    of eq. 23 (magnitude, with the text's rising trend; docs/model.md#friction)."""
    v = _speeds(CAL, "lower", PAPER_LOADS)
    assert np.all(v < 0.0)
    mag = -v
    assert np.all(np.diff(mag) > 0.0)
    slope = np.polyfit(PAPER_LOADS, mag, 1)[0]
    assert abs(slope / 0.49e-3 - 1.0) < 0.25, slope


def test_unloaded_speed_near_kinematic_limit():
    """Unloaded, lifting: the rod cannot outrun the tips: the mean speed stays below the
    kinematic 4 A f (A: free transverse amplitude, FEM) and above 80 % of it (stick at
    zero load, the paper's text; hand-over losses take the rest). Raw set."""
    amp = free_leg_response(TABLE1)
    y = amp["tip"][amp["last"], 1]
    kin = 4 * 0.5 * (y.max() - y.min()) * PAPER_TRAPEZOID.frequency
    v0 = _speeds(TABLE1, "lift", PAPER_LOADS)[0]
    assert 0.8 * kin < v0 < kin, (v0, kin)


# --- energy ------------------------------------------------------------------------------------


@pytest.mark.parametrize("friction", ["slip", "coulomb", "lugre"])
@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_energy_balance(friction, direction):
    """Over 10 steady cycles (after 10): electrical energy in = mechanical work L0 dx +
    leg damping + contact friction + change of stored energy (leg modal, capacitive,
    rod kinetic, contact springs, roller preload N z) within 2 % of the input;
    loads 0, 2, 4, 6 N, calibrated set. The stored change itself stays below 1 % of the
    input (whole cycles), and damping and friction dissipate (>= 0)."""
    loads = (0.0, 2.0, 4.0, 6.0)
    eb = energy_balance(CAL, loads, direction=direction, friction=friction)
    assert np.all(np.abs(eb["residual_rel"]) < 0.02), eb["residual_rel"]
    assert np.all(np.abs(eb["stored_change"]) < 0.01 * eb["electrical"])
    assert np.all(eb["damping"] > 0.0)
    assert np.all(eb["friction"] >= 0.0), eb["friction"]


def test_energy_balance_error_is_discretisation():
    """The small energy residual (~0.7 % at 12.5 us) is the time discretisation: halving
    the step reduces it at least twofold (slip law, lifting, 0 and 4 N)."""
    e1 = energy_balance(CAL, (0.0, 4.0), cycles=5, warm_cycles=5)["residual_rel"]
    e2 = energy_balance(CAL, (0.0, 4.0), cycles=5, warm_cycles=5,
                        dt=DEFAULT_DT / 2)["residual_rel"]
    assert np.all(np.abs(e2) < 0.5 * np.abs(e1)), (e1, e2)


@pytest.mark.parametrize("friction", ["slip", "coulomb", "lugre"])
@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_implicit_contact_step_stays_physical(friction, direction):
    """Loads 0 to 8 N in 0.5 N steps, 20 cycles, calibrated set: the implicit contact
    solve stays physical: every slip velocity below 0.1 m/s (ten times the fastest tip,
    ~6 mm/s) and the friction dissipation over the last 5 cycles >= 0 for every load. A
    solve that fails to converge in some step shows up as m/s slips and energy created
    at the contacts."""
    loads = np.arange(0.0, 8.01, 0.5)
    res = simulate(CAL, Trapezoid(direction=direction), load=loads, duration=20 * PERIOD,
                   friction=friction)
    max_slip = np.abs(res.slip).max(axis=(0, 2))
    report = dict(zip(loads.tolist(), max_slip.round(4).tolist(), strict=True))
    assert np.all(max_slip < 0.1), report
    assert np.all(res.mean("friction_power", 5) >= 0.0)


# --- normal load sharing ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def sharing():
    p = CAL.replace(preload=40.0)
    return p, simulate(p, PAPER_TRAPEZOID, load=[0.0, 4.0], duration=6 * PERIOD)


def test_normal_forces_sum_to_preload(sharing):
    """At every step the four normal forces sum to the preload (40 N here) to 1e-9
    relative, and none is negative (contact only pushes)."""
    p, res = sharing
    n = res.normal
    np.testing.assert_allclose(n.sum(axis=2), p.preload, rtol=1e-9)
    assert np.all(n >= 0.0)


def test_pairs_hand_over_the_load(sharing):
    """Legs 1 and 3 (pair A) and legs 2 and 4 (pair B) carry the load alternately: in the
    middle of leg 1's extended half (phase 0.4 to 0.6) pair A carries over 95 % of N, in
    the other half's middle (0.9 to 1.1) pair B does; legs of a pair share equally (1e-9);
    the hand-over happens twice per cycle."""
    p, res = sharing
    sel = res.t > res.t[-1] - 3 * PERIOD
    ph = np.mod(res.t[sel] * PAPER_TRAPEZOID.frequency, 1.0)
    n = res.normal[sel]
    pair_a = n[..., 0] + n[..., 2]
    pair_b = n[..., 1] + n[..., 3]
    mid_a = (ph > 0.4) & (ph < 0.6)
    mid_b = (ph > 0.9) | (ph < 0.1)
    assert np.all(pair_a[mid_a] > 0.95 * p.preload)
    assert np.all(pair_b[mid_b] > 0.95 * p.preload)
    np.testing.assert_allclose(n[..., 0], n[..., 2], atol=1e-9 * p.preload)
    np.testing.assert_allclose(n[..., 1], n[..., 3], atol=1e-9 * p.preload)
    a_major = pair_a > 0.5 * p.preload
    changes = np.count_nonzero(np.diff(a_major.astype(int), axis=0), axis=0)
    assert np.all(changes == 6)  # 3 cycles, two hand-overs each


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize("load", [-1.0, math.nan, math.inf, [0.0, -0.5]])
def test_bad_load_raises(load):
    """A negative or non-finite hanging load: ValueError naming 'load'."""
    with pytest.raises(ValueError, match="load"):
        simulate(CAL, load=load, duration=PERIOD)


def test_load_shape_must_match_motor_count():
    """load with 3 entries for 2 motors: ValueError naming 'load' (not a silent use of
    the first entry)."""
    with pytest.raises(ValueError, match="load"):
        simulate(CAL, load=[1.0, 2.0, 3.0], n_motors=2, duration=PERIOD)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_voltage_raises(bad):
    """Electrode voltages with NaN or inf: ValueError naming the voltages."""
    def volts(t):
        v = np.zeros((2, 8))
        v[1, 3] = bad
        return v

    with pytest.raises(ValueError, match="voltage"):
        simulate(CAL, load=[0.0, 1.0], duration=PERIOD, electrodes=volts)


@pytest.mark.parametrize("shape", [(2, 6), (3, 8), (2, 4, 2), (4,)])
def test_wrong_voltage_shape_raises(shape):
    """Electrode voltages of the wrong shape: ValueError naming the voltages and shape."""
    with pytest.raises(ValueError, match="voltage.*shape|shape.*voltage"):
        simulate(CAL, load=[0.0, 1.0], duration=PERIOD,
                 electrodes=lambda t: np.zeros(shape))


@pytest.mark.parametrize(
    "field, value",
    [
        ("length", -1e-3), ("width", 0.0), ("stack_height", math.nan),
        ("d33", math.inf), ("youngs_modulus", 1.0), ("density", -7600.0),
        ("permittivity", 0.0), ("shear_modulus", math.nan), ("shear_coefficient", 1.5),
        ("damping_beta", -1e-5), ("damping_beta", 1.0), ("actuation_scale", 0.0),
        ("n_elements", 0), ("n_elements", 2.5), ("n_modes", 0), ("preload", -1.0),
        ("rod_mass", 0.0), ("contact_stiffness", math.inf), ("friction_slope_lift", -1.0),
        ("friction_slope_lower", math.nan), ("friction_mu_max", 0.0), ("coulomb_mu", -0.1),
        ("coulomb_velocity", 0.0), ("lugre_sigma0", math.nan), ("lugre_sigma1", -1.0),
        ("lugre_sigma2", math.inf), ("lugre_mu_static", -1.0),
        ("lugre_stribeck_velocity", 0.0), ("length", True), ("length", "3.5e-3"),
    ],
)
def test_params_out_of_range_name_the_field(field, value):
    """MotorParams with a value outside its physical range, non-finite, non-integer where
    an integer is needed, or not a number: ValueError naming the field."""
    with pytest.raises(ValueError, match=field):
        TABLE1.replace(**{field: value})
    with pytest.raises(ValueError, match=field):
        MotorParams(**{field: value})


def test_params_unknown_field():
    """replace() with an unknown field: ValueError naming it."""
    with pytest.raises(ValueError, match="not_a_field"):
        TABLE1.replace(not_a_field=1.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [({"duration": -1.0}, "duration"), ({"duration": math.nan}, "duration"),
     ({"dt": 0.0}, "dt"), ({"dt": math.nan}, "dt"), ({"friction": "viscous"}, "friction"),
     ({"direction": "sideways"}, "direction"), ({"record_every": 0}, "record_every")],
)
def test_bad_simulate_arguments(kwargs, name):
    """simulate() with a bad duration, step, friction law, direction or record stride:
    ValueError naming the argument."""
    args = {"duration": PERIOD, **kwargs}
    with pytest.raises(ValueError, match=name):
        simulate(CAL, **args)


# --- the validation report ------------------------------------------------------------------


def test_run_validation_report(tmp_path):
    """run_validation: JSON-ready, the expected keys present, the figures written, and its
    numbers consistent with the requirements checked above (eq. 22 within 0.25 mm/s, lower
    slope within 25 %, energy within 2 %, amplitude within 15 % of 1.24 um, stall within
    10 % of eq. 22's 7.925 N extrapolation, bracketed between simulated loads)."""
    r = run_validation(tmp_path)
    json.dumps(r)
    for key in ("f1_hz", "tip_transverse_amplitude_m", "tip_axial_amplitude_m",
                "unloaded_speed_mps", "lift_speed_mps", "lower_speed_mps",
                "lift_slope_mps_per_n", "lower_slope_mps_per_n", "stall_load_lift_n",
                "capacitance_per_channel_f", "electrical_power_w", "efficiency", "params"):
        assert key in r, key
    assert set(r["unloaded_speed_mps"]) == {"raw", "calibrated"}
    assert len(r["lift_speed_mps"]) == 8 and len(r["lower_speed_mps"]) == 8
    assert r["params"]["set"] == "calibrated"
    assert 65e3 < r["f1_hz"] < 85e3
    assert abs(r["tip_transverse_amplitude_m"] / 1.24e-6 - 1) < 0.15
    assert r["lift_max_abs_dev_from_eq22_mps"] < 0.25e-3
    assert abs(r["lower_slope_mps_per_n"] / 0.49e-3 - 1) < 0.25
    assert abs(r["stall_load_lift_n"] / (5.072 / 0.64) - 1) < 0.10
    assert max(abs(v) for v in r["energy_balance_rel_error"].values()) < 0.02
    c = r["capacitance_per_channel_f"]
    assert c["free"] > c["clamped"] > 0
    assert r["efficiency"]["0"] == 0.0 and 0.0 < r["efficiency"]["4"] < 1.0
    assert len(r["figures"]) == 4
    for f in r["figures"]:
        assert Path(f).parent == tmp_path and Path(f).stat().st_size > 10_000


def test_stall_speed_changes_sign_at_reported_load():
    """The reported stall load is a zero of the simulated lifting speed: 0.1 N below it
    the rod still rises, 0.1 N above it slides down (calibrated set, slip law: with
    stiction the rod stops instead of sliding back)."""
    from piezo_env.validate import stall_load

    loads = (6.0, 7.0, 8.0, 9.0)
    s = stall_load(CAL, loads, _speeds(CAL, "lift", loads), friction="slip")
    v = _speeds(CAL, "lift", (s - 0.1, s + 0.1))
    assert v[0] > 0.0 > v[1], (s, v)


def test_fem_newmark_is_the_reference():
    """Sanity of the Fig. 5 source: LegFEM.newmark settles to the static solution under
    a voltage step (to 1e-5 relative after 0.5 ms, ~25 beta). Not tighter: average
    acceleration is not L-stable, so the stiff, overdamped high modes excited by the step
    ring with a per-step factor near -1 and decay slowly (1.3e-6 left here)."""
    fem = LegFEM(TABLE1)
    v = np.tile([24.0, 0.0], (401, 1))
    x = fem.newmark(1.25e-6, v)
    np.testing.assert_allclose(fem.tip(x[-1]), fem.tip(fem.static([24.0, 0.0])),
                               rtol=1e-5, atol=1e-15)
