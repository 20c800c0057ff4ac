"""Reduced leg (piezo_env.physics.reduction) against the full condensed leg FEM.

The oracle is the full FEM of :mod:`piezo_env.physics.element` (already checked against
beam and piezo closed forms in test_element.py): its eigenvalues, its static solve and
its Newmark average-acceleration time response at a step ten times smaller. Each test
states its tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_env.physics.drives import PAPER_TRAPEZOID, Sinusoid
from piezo_env.physics.element import LegFEM
from piezo_env.physics.params import TABLE1, calibrated_params
from piezo_env.physics.reduction import discretise, reduce_leg
from piezo_env.physics.simulate import DEFAULT_DT

SETS = {"table1": TABLE1, "calibrated": calibrated_params()}


@pytest.fixture(scope="module")
def fem() -> LegFEM:
    return LegFEM(TABLE1)


@pytest.mark.parametrize("n_modes", [1, 3, 5])
@pytest.mark.parametrize("name", list(SETS))
def test_kept_mode_frequencies(name, n_modes):
    """The first ``n_modes`` reduced frequencies equal the FEM natural frequencies within
    1 % (the Rayleigh-Ritz basis contains the exact modes, so they agree to
    rounding in practice). The static-correction coordinates lie above the kept modes."""
    f = LegFEM(SETS[name])
    leg = reduce_leg(f, n_modes)
    assert leg.n_modes == n_modes
    f_red = leg.omega / (2 * np.pi)
    np.testing.assert_allclose(f_red[:n_modes], f.natural_frequencies(n_modes), rtol=0.01)
    assert np.all(f_red[n_modes:] >= f_red[n_modes - 1] * (1 - 1e-9))


VOLTS = [(24.0, 0.0), (0.0, 24.0), (24.0, 24.0), (-10.0, 37.0)]
FORCES = [(0.0, 0.0), (-25.0, 0.0), (0.0, 2.5), (-25.0, -2.5)]


@pytest.mark.parametrize("volts", VOLTS)
@pytest.mark.parametrize("forces", FORCES)
def test_static_tip_equals_fem(fem, volts, forces):
    """ReducedLeg.static_tip equals the FEM static tip (LegFEM.static) for voltages and tip
    forces, to 1e-9 of the response size: the static responses to every load are in the
    Ritz basis, so the reduction is statically exact."""
    leg = reduce_leg(fem)
    ref = fem.tip(fem.static(volts, forces))
    got = leg.static_tip(volts, forces)
    np.testing.assert_allclose(got, ref, atol=1e-9 * np.max(np.abs(ref)))


def test_discrete_leg_steady_state_equals_fem_static(fem):
    """The discrete leg (matrix exponential, first-order hold) under constant inputs has
    the fixed point s* = (I - A)^-1 (BV0 + BV1) V + (BF0 + BF1) F whose tip outputs equal
    the FEM static tip to 1e-8 relative, and its tip velocity is zero."""
    d = discretise(reduce_leg(fem), DEFAULT_DT)
    v, f = np.array([24.0, 5.0]), np.array([-25.0, 2.5])
    rhs = (d.BV0 + d.BV1) @ v + (d.BF0 + d.BF1) @ f
    s = np.linalg.solve(np.eye(d.A.shape[0]) - d.A, rhs)
    o = d.out.T @ s
    ref = fem.tip(fem.static(v, f))
    np.testing.assert_allclose(o[:2], ref, rtol=1e-8)
    assert abs(o[2]) < 1e-9 * np.max(np.abs(ref)) / DEFAULT_DT


def _leg1_voltages(drive, t):
    return drive.electrodes(t)[:, 0:2]


def _fig8_forces(t, drive, axial=25.0, shear=2.5):
    """Rectangular contact forces during the half cycle the leg is extended (phase 0.25 to
    0.75 for leg 1 of the paper trapezoid): -axial along the leg, -shear transversely."""
    ph = np.mod(t * drive.frequency, 1.0)
    inside = (ph >= 0.25) & (ph < 0.75)
    return np.stack([np.where(inside, -axial, 0.0), np.where(inside, -shear, 0.0)], axis=1)


def _reduced_and_full(fem, drive, cycles, dt, sub, forces=None):
    """Tip histories of the reduced discrete leg (step dt, stepped here in numpy with its
    A/BV0/BV1/BF0/BF1 matrices) and of LegFEM.newmark at dt/sub, on the same input: the
    dt-samples of voltage and force, linear in between (the discrete leg's first-order
    hold, exact for piecewise-linear input)."""
    d = discretise(reduce_leg(fem), dt)
    n = int(round(cycles / drive.frequency / dt))
    tc = np.arange(n + 1) * dt
    vc = _leg1_voltages(drive, tc)
    fc = np.zeros((n + 1, 2)) if forces is None else forces(tc, drive)
    s = np.zeros(d.A.shape[0])
    red = np.zeros((n + 1, 2))
    for k in range(n):
        s = d.A @ s + d.BV0 @ vc[k] + d.BV1 @ vc[k + 1] + d.BF0 @ fc[k] + d.BF1 @ fc[k + 1]
        red[k + 1] = d.out[:, :2].T @ s
    tf = np.arange(n * sub + 1) * (dt / sub)
    vf = np.stack([np.interp(tf, tc, vc[:, j]) for j in range(2)], axis=1)
    ff = np.stack([np.interp(tf, tc, fc[:, j]) for j in range(2)], axis=1)
    full = fem.tip(fem.newmark(dt / sub, vf, ff))[::sub]
    last = tc >= tc[-1] - 1.0 / drive.frequency + 0.5 * dt  # one steady cycle
    return red[last], full[last]


def _rms_rel(red, full):
    amp = 0.5 * (full.max(axis=0) - full.min(axis=0))
    return np.sqrt(np.mean((red - full) ** 2, axis=0)) / amp


@pytest.mark.parametrize("forces", [None, _fig8_forces], ids=["free", "fig8-forces"])
def test_trapezoid_response_matches_full_fem(fem, forces):
    """Paper trapezoid (24 V, 925 Hz), third cycle: the reduced leg at the production step
    12.5 us and the full FEM Newmark at 1.25 us agree within 2 % RMS of the response
    amplitude (half peak-to-peak), axial and transverse, free and under the
    Fig. 8 contact forces (25 N axial, 2.5 N shear during the contact half cycle)."""
    red, full = _reduced_and_full(fem, PAPER_TRAPEZOID, 3, DEFAULT_DT, 10, forces)
    rms = _rms_rel(red, full)
    assert np.all(rms < 0.02), rms
    # the responses are not trivially zero: a micrometre-sized path
    assert 0.5 * (full[:, 1].max() - full[:, 1].min()) > 0.9e-6


def test_fast_sinusoid_response_matches_full_fem(fem):
    """A harder case for a modal reduction: a 20 kHz sinusoid (a quarter of f1, where the
    leg's inertia matters), reduced at 2.5 us vs Newmark at 0.25 us, 2 % RMS of the
    amplitude over the fourth cycle."""
    drive = Sinusoid(frequency=20e3)
    red, full = _reduced_and_full(fem, drive, 4, 2.5e-6, 10)
    rms = _rms_rel(red, full)
    assert np.all(rms < 0.02), rms


def test_reduction_needs_the_static_correction(fem):
    """Control of the test above: dropping the static-correction coordinates (modes only)
    leaves an error well above 2 % for the trapezoid, so the 2 % check has teeth."""
    leg = reduce_leg(fem)
    n = leg.n_modes
    phi = fem.mode_shapes(n)
    t = np.linspace(0, 1 / 925, 200, endpoint=False)
    v = _leg1_voltages(PAPER_TRAPEZOID, t)
    loads = v @ fem.piezo_load.T  # (nt, ndof)
    q_static = (loads @ phi) / (2 * np.pi * fem.natural_frequencies(n)) ** 2
    modal_only = fem.tip(q_static @ phi.T)
    full = fem.tip(np.linalg.solve(fem.K, loads.T).T)
    rel = _rms_rel(modal_only, full)
    assert np.max(rel) > 0.02
