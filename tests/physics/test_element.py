"""Tests of the coupled-field Timoshenko bimorph leg (piezo_env.physics.element).

Every expected value comes from an independent oracle: a closed form of beam or
piezoelectric theory (in ``oracles.py`` or written out in the test), never from the FEM
itself. Each test states its tolerance and the source of the expected value.
"""

from __future__ import annotations

import numpy as np
import pytest
from beam_oracles import (
    EULER_BERNOULLI_CANTILEVER_ROOTS,
    bimorph_free_deflection,
    euler_bernoulli_cantilever_frequencies,
    han_clamped_free,
    rod_cantilever_axial_frequencies,
    timoshenko_cantilever_frequencies,
    timoshenko_cantilever_frequencies_det,
    timoshenko_cutoff_frequency,
    timoshenko_tip_deflection,
)

from piezo_env.physics.element import LegFEM
from piezo_env.physics.params import TABLE1, MotorParams

SLENDER = TABLE1.replace(length=0.054, name="slender")
"""Same section as Table 1 (depth 2h = 2.7 mm) but L = 54 mm: L / depth = 20."""


def _section(p: MotorParams):
    return (
        p.youngs_modulus,
        p.shear_modulus,
        p.shear_coefficient,
        p.density,
        p.area,
        p.second_moment,
        p.length,
    )


def _bending_frequencies(leg: LegFEM, n: int) -> np.ndarray:
    k = 4 * n + 4
    f = leg.natural_frequencies(k)
    kinds = np.array(leg.mode_kind(k))
    bending = f[kinds == "bending"]
    assert bending.size >= n
    return bending[:n]


def _axial_frequencies(leg: LegFEM, n: int) -> np.ndarray:
    k = 4 * n + 8
    f = leg.natural_frequencies(k)
    axial = f[np.array(leg.mode_kind(k)) == "axial"]
    assert axial.size >= n
    return axial[:n]


@pytest.fixture(scope="module")
def leg8() -> LegFEM:
    return LegFEM(TABLE1, 8)


# --- the oracles themselves -------------------------------------------------------------


def test_oracle_han_equation_reduces_to_euler_bernoulli():
    """Han et al.'s equation with r = s = 0 is 2 + 2 cos(x) cosh(x) = 0, b = x^2: its roots
    are the tabulated beta_n L = 1.8751, 4.6941, 7.8548, 10.9956 (to 1e-4, the table's
    precision)."""
    f = timoshenko_cantilever_frequencies(1.0, 1e30, 1.0, 1.0, 1.0, 1e-30, 1.0, n=4)
    beta_l = np.sqrt(2 * np.pi * f / np.sqrt(1e-30))  # omega = b sqrt(EI / (rho A L^4))
    np.testing.assert_allclose(beta_l, EULER_BERNOULLI_CANTILEVER_ROOTS, atol=1e-4)
    x = np.array(EULER_BERNOULLI_CANTILEVER_ROOTS)
    np.testing.assert_allclose(han_clamped_free(x**2, 0.0, 0.0), 2 + 2 * np.cos(x) * np.cosh(x))


@pytest.mark.parametrize("p", [TABLE1, SLENDER], ids=["stubby", "slender"])
def test_oracle_han_equation_matches_boundary_determinant(p):
    """Han et al.'s closed-form frequency equation and the independent 4x4 boundary-value
    determinant of the Timoshenko equations give the same roots (relative 1e-8), including
    the third root of the stubby leg, which lies above the cutoff frequency (second
    spectrum branch, alpha imaginary)."""
    han = timoshenko_cantilever_frequencies(*_section(p), n=3)
    det = timoshenko_cantilever_frequencies_det(*_section(p), f_max=1.05 * han[-1])
    assert det.size == 3
    np.testing.assert_allclose(det, han, rtol=1e-8)
    if p is TABLE1:
        f_cut = timoshenko_cutoff_frequency(p.shear_modulus, p.shear_coefficient, p.density,
                                            p.area, p.second_moment)
        assert han[1] < f_cut < han[2]


# --- 1. bending frequencies -------------------------------------------------------------


@pytest.mark.parametrize("p", [TABLE1, SLENDER], ids=["stubby", "slender"])
def test_bending_frequencies_match_timoshenko_cantilever(p):
    """First three bending frequencies (24 elements) within 1 % of the roots of the
    clamped-free Timoshenko frequency equation (Han, Benaroya & Wei, JSV 225(5) 1999 935),
    with shear and rotary inertia, as the FEM mass and stiffness carry. The condensed K is
    the short-circuit stiffness (c^E), so the oracle uses E = youngs_modulus directly."""
    fem = _bending_frequencies(LegFEM(p, 24), 3)
    oracle = timoshenko_cantilever_frequencies(*_section(p), n=3)
    np.testing.assert_allclose(fem, oracle, rtol=0.01)


def test_slender_bending_frequencies_near_euler_bernoulli():
    """L / depth = 20: the Timoshenko values lie below Euler-Bernoulli, (beta_n L)^2
    sqrt(EI / (rho A L^4)) with beta_n L = 1.8751, 4.6941, 7.8548, by at most the shear and
    rotary-inertia correction: 0.5 %, 2 %, 5 % for modes 1, 2, 3 (the closed-form
    Timoshenko values are 0.23 %, 1.6 %, 3.6 % below)."""
    p = SLENDER
    fem = _bending_frequencies(LegFEM(p, 24), 3)
    eb = euler_bernoulli_cantilever_frequencies(p.youngs_modulus, p.density, p.area,
                                                p.second_moment, p.length)
    assert np.all(fem < eb)
    assert np.all(fem / eb - 1.0 > -np.array([0.005, 0.02, 0.05]))


def test_axial_frequencies_match_rod():
    """First two axial frequencies (24 elements) within 1 % of the clamped-free rod,
    f_n = (2n - 1) sqrt(E / rho) / (4L) (axial and bending decouple in the condensed K)."""
    p = TABLE1
    fem = _axial_frequencies(LegFEM(p, 24), 2)
    oracle = rod_cantilever_axial_frequencies(p.youngs_modulus, p.density, p.length, 2)
    np.testing.assert_allclose(fem, oracle, rtol=0.01)


# --- 5, 6. the Table 1 leg --------------------------------------------------------------


def test_table1_first_bending_frequency_in_band(leg8):
    """Table 1 leg (L = 3.5 mm, depth 2h = 2.7 mm): first bending mode between 65 and
    85 kHz. The paper quotes about 77 kHz; the Timoshenko closed form gives 72.0 kHz
    (docs/model.md#geometry)."""
    f1 = _bending_frequencies(leg8, 1)[0]
    assert 65e3 < f1 < 85e3


def test_mesh_convergence_first_bending():
    """First bending frequency changes by less than 0.5 % from 8 to 16 elements."""
    f8 = _bending_frequencies(LegFEM(TABLE1, 8), 1)[0]
    f16 = _bending_frequencies(LegFEM(TABLE1, 16), 1)[0]
    assert abs(f8 / f16 - 1.0) < 0.005


# --- 2. static tip loads -------------------------------------------------------------------


@pytest.mark.parametrize("p", [TABLE1, SLENDER], ids=["stubby", "slender"])
def test_static_transverse_tip_force(p):
    """Tip force F along +y: nodal deflections within 0.5 % of the Timoshenko cantilever
    v(x) = F x^2 (3L - x)/(6EI) + F x/(kappa G A) (tip: F L^3/(3EI) + F L/(kappa G A)),
    tip rotation F L^2/(2EI); no axial displacement (relative 1e-9 of the deflection)."""
    leg = LegFEM(p, 8)
    force = 1.0
    x = leg.static([0.0, 0.0], [0.0, force])
    E, G, kap, A, I, L = (p.youngs_modulus, p.shear_modulus, p.shear_coefficient, p.area,
                          p.second_moment, p.length)
    tip_oracle = force * L**3 / (3 * E * I) + force * L / (kap * G * A)
    axial, transverse = leg.tip(x)
    assert transverse == pytest.approx(tip_oracle, rel=0.005)
    nodes = np.arange(1, leg.n_elements + 1) * L / leg.n_elements
    np.testing.assert_allclose(
        x[1::3], timoshenko_tip_deflection(force, E, G, kap, A, I, nodes, L), rtol=0.005
    )
    assert x[leg.tip_rotation] == pytest.approx(force * L**2 / (2 * E * I), rel=0.005)
    assert abs(axial) < 1e-9 * tip_oracle


def test_static_axial_tip_force(leg8):
    """Axial tip force F: tip displacement within 0.5 % of F L / (E A), uniform strain
    (node j at F x_j / (EA)), and no transverse motion."""
    p = TABLE1
    force = 1.0
    x = leg8.static([0.0, 0.0], [force, 0.0])
    ea = p.youngs_modulus * p.area
    axial, transverse = leg8.tip(x)
    assert axial == pytest.approx(force * p.length / ea, rel=0.005)
    nodes = np.arange(1, leg8.n_elements + 1) * p.length / leg8.n_elements
    np.testing.assert_allclose(x[0::3], force * nodes / ea, rtol=0.005)
    assert abs(transverse) < 1e-9 * abs(axial)


# --- 3. piezo actuation -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("p", "v_upper", "v_lower"),
    [
        (TABLE1, 24.0, 0.0),
        (TABLE1, 0.0, 24.0),
        (TABLE1, 24.0, 10.0),
        (TABLE1.replace(actuation_scale=0.7), 24.0, 0.0),
        (SLENDER, 24.0, 0.0),
    ],
    ids=["upper", "lower", "mixed", "scaled", "slender"],
)
def test_free_tip_stroke(p, v_upper, v_lower):
    """Free bimorph stroke within 1 % of the bonded-stack closed form, with free strains
    eps_i = d33 * actuation_scale * V_i / L: transverse |v| = 3 L^2 (eps1 - eps2)/(8h),
    towards -y when the upper stack extends (element.py's axis convention), axial
    L (eps1 + eps2)/2; the nodal profile follows 3 x^2 (eps1 - eps2)/(8h) (pure moment).
    MotorParams.free_tip_transverse / free_tip_axial must state the same numbers (1e-12)."""
    leg = LegFEM(p, 8)
    L, h = p.length, p.stack_height
    e1 = p.d33 * p.actuation_scale * v_upper / L
    e2 = p.d33 * p.actuation_scale * v_lower / L
    transverse_oracle = 3 * L**2 * (e1 - e2) / (8 * h)
    axial_oracle = L * (e1 + e2) / 2
    assert p.free_tip_transverse(v_upper, v_lower) == pytest.approx(transverse_oracle, rel=1e-12)
    assert p.free_tip_axial(v_upper, v_lower) == pytest.approx(axial_oracle, rel=1e-12)

    x = leg.static([v_upper, v_lower])
    axial, transverse = leg.tip(x)
    assert -transverse == pytest.approx(transverse_oracle, rel=0.01)
    assert axial == pytest.approx(axial_oracle, rel=0.01)
    nodes = np.arange(1, leg.n_elements + 1) * L / leg.n_elements
    np.testing.assert_allclose(-x[1::3], bimorph_free_deflection(e1, e2, h, nodes), rtol=0.01)


def test_table1_free_tip_stroke_value(leg8):
    """Table 1 numbers: 24 V on the upper stack moves the tip 1.11 um transversely
    (docs/model.md#bending; the paper reports 1.24 um, the difference left to calibration) and
    0.571 um axially (half of 1.14 um). Tolerance 1 %."""
    axial, transverse = leg8.tip(leg8.static([24.0, 0.0]))
    assert abs(transverse) == pytest.approx(1.1107e-6, rel=0.01)
    assert axial == pytest.approx(0.5712e-6, rel=0.01)


# --- 4. stiffness, coupling and capacitances ---------------------------------------------------


def test_condensed_stiffness_spd_and_short_circuit(leg8):
    """K symmetric (exactly) and positive definite (Cholesky succeeds, M likewise); K equals
    the stiffness of the same leg with the piezo coupling switched off (d33 = 1e-12:
    e^2/eps^S is 1e-13 of c^E), i.e. the short-circuit c^E stiffness, to 1e-9 relative.
    The uncondensed K_uu is the open-circuit (D = 0) stiffness: its axial tip stiffness is
    c^D A / L with c^D = c^E + e^2 / eps^S (uniform strain, exact, 1e-9)."""
    K = leg8.K
    np.testing.assert_array_equal(K, K.T)
    np.linalg.cholesky(K)
    np.linalg.cholesky(leg8.M)
    passive = LegFEM(TABLE1.replace(d33=1e-12), 8)
    np.testing.assert_allclose(K, passive.K, rtol=0, atol=1e-9 * np.abs(K).max())
    p = TABLE1
    c_d = p.youngs_modulus + p.e33**2 / p.permittivity
    tip = np.zeros(leg8.ndof)
    tip[leg8.tip_axial] = 1.0
    compliance = tip @ np.linalg.solve(leg8.K_uu, tip)
    assert 1.0 / compliance == pytest.approx(c_d * p.area / p.length, rel=1e-9)


def test_coupling_factor_and_capacitances(leg8):
    """0 < k^2 < 1 (params.coupling_k2 = e^2/(c^E eps^S + e^2), 0.74 for Table 1).

    Clamped capacitance: diagonal, each stack eps^S w h / L (relative 1e-9).
    Free capacitance: both electrodes at the same V, the leg extends freely without bending;
    the charge per volt of each electrode is eps^T w h / L with eps^T = eps^S + d e, exactly
    (uniform free strain; tolerance 1e-6 relative), > clamped > 0, and
    1 - C_clamped / C_free = k^2 (1e-9). The 2x2 free-capacitance matrix
    C_clamped + P^T K^-1 P exceeds the clamped one by a positive-definite matrix.
    """
    p = TABLE1
    k2 = p.coupling_k2
    assert 0.0 < k2 < 1.0
    c_clamped = p.permittivity * p.width * p.stack_height / p.length
    np.testing.assert_allclose(leg8.clamped_capacitance, np.diag([c_clamped, c_clamped]),
                               rtol=1e-9, atol=1e-9 * c_clamped)
    assert p.stack_capacitance_clamped == pytest.approx(c_clamped, rel=1e-12)

    volts = 10.0
    x = leg8.static([volts, volts])
    c_free = leg8.charge([volts, volts], x) / volts
    eps_t = p.permittivity + p.d_effective * p.e33
    c_free_oracle = eps_t * p.width * p.stack_height / p.length
    np.testing.assert_allclose(c_free, [c_free_oracle, c_free_oracle], rtol=1e-6)
    assert p.stack_capacitance_free == pytest.approx(c_free_oracle, rel=1e-12)
    assert np.all(c_free > c_clamped) and c_clamped > 0.0
    np.testing.assert_allclose(1.0 - c_clamped / c_free, k2, rtol=1e-9)

    extra = leg8.piezo_load.T @ np.linalg.solve(leg8.K, leg8.piezo_load)
    assert np.all(np.linalg.eigvalsh(0.5 * (extra + extra.T)) > 0.0)


# --- 8. charge, reciprocity and energy -----------------------------------------------------------


def test_charge_identity_and_energy(leg8):
    """charge(V, x) = C_clamped V + P^T x for arbitrary V and x (relative 1e-9, an algebraic
    identity of eq. 18-19); under a piezo load the strain energy x^T K x / 2 equals half the
    work V^T P^T x of the (linear) load (Clapeyron), and the charge drawn above the clamped
    one, V^T (Q - C_clamped V), equals 2 x the strain energy (1e-9)."""
    rng = np.random.default_rng(0)
    scale = np.abs(leg8.static([24.0, 0.0])).max()
    for _ in range(3):
        v = rng.uniform(-30, 30, 2)
        x = rng.normal(size=leg8.ndof) * scale
        q = leg8.charge(v, x)
        expected = leg8.clamped_capacitance @ v + leg8.piezo_load.T @ x
        np.testing.assert_allclose(q, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    v = np.array([24.0, 7.0])
    x = leg8.static(v)
    energy = 0.5 * x @ leg8.K @ x
    assert energy > 0
    assert energy == pytest.approx(0.5 * v @ (leg8.piezo_load.T @ x), rel=1e-9)
    q = leg8.charge(v, x)
    assert v @ (q - leg8.clamped_capacitance @ v) == pytest.approx(2 * energy, rel=1e-9)


def test_direct_effect_under_tip_forces(leg8):
    """Short-circuited electrodes (V = 0), direct piezo effect, closed forms:
    * axial tip force F: each stack carries F/2 at uniform strain F/(EA), so
      Q = e w h F/(EA) = d F / 2 per electrode;
    * transverse tip force F: the stack mean strain is -+(h/2) M(x)/(EI), M = F (L - x), so
      Q_upper = -Q_lower = -(w h e / L)(h/2) F L^2/(2EI) = -3 d F L/(8h).
    The latter equals the transverse tip stroke per volt of the upper stack (Maxwell-Betti
    reciprocity, -3 L d / (8h)). Tolerance 1e-6 relative (both are exact for the element:
    linear D and linear mean stack strain)."""
    p = TABLE1
    d, L, h = p.d_effective, p.length, p.stack_height
    force = 2.0
    q_axial = leg8.charge([0.0, 0.0], leg8.static([0.0, 0.0], [force, 0.0]))
    np.testing.assert_allclose(q_axial, [d * force / 2, d * force / 2], rtol=1e-6)
    q_bend = leg8.charge([0.0, 0.0], leg8.static([0.0, 0.0], [0.0, force]))
    q_oracle = 3 * d * force * L / (8 * h)
    np.testing.assert_allclose(q_bend, [-q_oracle, q_oracle], rtol=1e-6)
    stroke_per_volt = leg8.tip(leg8.static([1.0, 0.0]))[1]
    assert stroke_per_volt == pytest.approx(q_bend[0] / force, rel=1e-6)


# --- 9. electrical DOF recovery ------------------------------------------------------------


def test_electric_displacement_uniform_under_free_extension(leg8):
    """Eq. 19 with x = static([V, V]): every stack is at its free strain d V / L, so
    D = e S + eps^S E = (eps^S + d e) V / L = eps^T V / L in every element-local DOF
    (relative 1e-9)."""
    p = TABLE1
    volts = 24.0
    x = leg8.static([volts, volts])
    D = leg8.electric_displacement([volts, volts], x)
    assert D.shape == (4 * leg8.n_elements,)
    eps_t = p.permittivity + p.d_effective * p.e33
    np.testing.assert_allclose(D, eps_t * volts / p.length, rtol=1e-9)


# --- 7. Newmark -----------------------------------------------------------------------------


def test_newmark_ramp_and_hold_converges_to_static(leg8):
    """Voltage ramped linearly over 100 us (5 damping times beta = 20 us) to (24, 10) V, then
    held for 500 us (25 beta; every mode is overdamped and its slow pole is ~ -1/beta), with
    dt = 1 us: the final tip equals static() within 0.1 % (of the larger component). A
    tip-force ramp is checked the same way."""
    p = TABLE1
    assert p.damping_beta == pytest.approx(2e-5)
    dt = 1e-6
    t = np.arange(0.0, 600e-6, dt)
    ramp = np.clip(t / 100e-6, 0.0, 1.0)
    target = np.array([24.0, 10.0])
    hist = leg8.newmark(dt, ramp[:, None] * target)
    assert hist.shape == (t.size, leg8.ndof)
    np.testing.assert_array_equal(hist[0], 0.0)
    tip_static = leg8.tip(leg8.static(target))
    np.testing.assert_allclose(leg8.tip(hist[-1]), tip_static,
                               rtol=0, atol=1e-3 * np.abs(tip_static).max())

    forces = np.array([0.0, 0.5])
    hist = leg8.newmark(dt, np.zeros((t.size, 2)), ramp[:, None] * forces)
    tip_static = leg8.tip(leg8.static([0.0, 0.0], forces))
    np.testing.assert_allclose(leg8.tip(hist[-1]), tip_static,
                               rtol=0, atol=1e-3 * np.abs(tip_static).max())
