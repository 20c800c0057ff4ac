"""Reduced-order leg: modal truncation with static correction, as decoupled modal oscillators.

The Ritz basis is the first ``n_modes`` vibration modes of the condensed leg (eq. 18) plus
the static responses to every load the leg sees (the two electrode voltages and the two
tip forces), M-orthogonalised against the modes. A Rayleigh-Ritz solve on that basis gives
r decoupled coordinates q_j (mass-normalised) with

    q_j'' + beta w_j^2 q_j' + w_j^2 q_j = psi_j^T (P V + F_tip f),

where the first ``n_modes`` w_j are the exact FEM frequencies and the static response to
every input is exact. Outputs are the tip axial and transverse displacement c^T q and the
electrode charges Q = C_clamped V + (Psi^T P)^T q (eq. 19, reciprocity).

Each oscillator is discretised exactly (matrix exponential) with a first-order hold on the
voltages and on the tip forces: :class:`DiscreteLeg`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .element import LegFEM

__all__ = ["ReducedLeg", "reduce_leg", "DiscreteLeg", "discretise"]


@dataclass(frozen=True)
class ReducedLeg:
    """Modal reduced leg (SI). r coordinates; Pm, Fm: modal load per volt and per newton."""

    omega: np.ndarray
    """Natural angular frequencies w_j [rad/s], (r,)."""
    beta: float
    """Damping [C] = beta [K] [s]: modal damping beta * w_j^2."""
    Pm: np.ndarray
    """Modal load per electrode volt, (r, 2) [upper, lower]."""
    Fm: np.ndarray
    """Modal load per tip newton, (r, 2) [axial, transverse]."""
    c_tip: np.ndarray
    """Tip displacement per modal coordinate, (2, r) [axial, transverse]."""
    clamped_capacitance: np.ndarray
    """Clamped capacitance of the two electrodes [F], (2, 2)."""
    n_modes: int
    """How many of the coordinates are true vibration modes (the rest: static correction)."""
    psi: np.ndarray
    """Ritz vectors in FEM DOF (n, r), for diagnostics."""

    @property
    def r(self) -> int:
        return self.omega.size

    def static_tip(self, voltages, tip_forces=(0.0, 0.0)) -> np.ndarray:
        """Static tip (axial, transverse) [m] of the reduced model."""
        g = self.Pm @ np.asarray(voltages, float) + self.Fm @ np.asarray(tip_forces, float)
        return self.c_tip @ (g / self.omega**2)


def reduce_leg(fem: LegFEM, n_modes: int | None = None) -> ReducedLeg:
    """Reduce the condensed leg FEM to modes + static correction (see module doc)."""
    n_modes = int(n_modes or fem.params.n_modes)
    K, M = fem.K, fem.M
    phi = fem.mode_shapes(n_modes)
    B = np.hstack([fem.piezo_load, fem.tip_force_load])
    S = np.linalg.solve(K, B)
    S = S - phi @ (phi.T @ (M @ S))  # remove the kept modes' part
    g = S.T @ M @ S
    lam, vec = np.linalg.eigh(0.5 * (g + g.T))
    keep = lam > 1e-9 * lam.max()
    S = S @ (vec[:, keep] / np.sqrt(lam[keep]))
    T = np.hstack([phi, S])
    kr, mr = T.T @ K @ T, T.T @ M @ T
    import scipy.linalg  # lazily: a process that loads cached tables never needs it

    w2, v = scipy.linalg.eigh(0.5 * (kr + kr.T), 0.5 * (mr + mr.T))
    psi = T @ v  # mass-normalised Ritz vectors
    omega = np.sqrt(w2)
    c_tip = np.vstack([psi[fem.tip_axial], psi[fem.tip_transverse]])
    return ReducedLeg(
        omega=omega,
        beta=fem.params.damping_beta,
        Pm=psi.T @ fem.piezo_load,
        Fm=psi.T @ fem.tip_force_load,
        c_tip=c_tip,
        clamped_capacitance=fem.clamped_capacitance.copy(),
        n_modes=n_modes,
        psi=psi,
    )


@dataclass(frozen=True)
class DiscreteLeg:
    """Exact step of the reduced leg over dt, in the leg state s = [q, q'] (2r).

    s1 = s0 @ A.T + V0 @ BV0.T + V1 @ BV1.T + F0 @ BF0.T + F1 @ BF1.T,
    with V0, V1 the electrode voltages and F0, F1 the tip forces at the start and end of
    the step, each linear in between (first-order hold: the trapezoidal rule's accuracy).
    """

    dt: float
    A: np.ndarray  # (2r, 2r)
    BV0: np.ndarray  # (2r, 2)
    BV1: np.ndarray  # (2r, 2)
    BF0: np.ndarray  # (2r, 2)
    BF1: np.ndarray  # (2r, 2)
    out: np.ndarray  # (2r, 3): tip axial, tip transverse, tip transverse velocity
    charge: np.ndarray  # (2r, 2): motional charge of the electrodes
    damping: np.ndarray  # (r,) modal damping coefficients beta w^2 [1/s]
    stiffness: np.ndarray  # (r,) w^2


def discretise(leg: ReducedLeg, dt: float) -> DiscreteLeg:
    """Exact discretisation of each modal oscillator, first-order hold on every input."""
    import scipy.linalg

    r = leg.r
    A = np.zeros((2 * r, 2 * r))
    BV0 = np.zeros((2 * r, 2))
    BV1 = np.zeros((2 * r, 2))
    BF0 = np.zeros((2 * r, 2))
    BF1 = np.zeros((2 * r, 2))
    for j in range(r):  # set-up only
        w2 = leg.omega[j] ** 2
        a = np.array([[0.0, 1.0], [-w2, -leg.beta * w2]])
        aug = np.zeros((4, 4))
        aug[:2, :2] = a * dt
        aug[1, 2] = dt
        aug[2, 3] = 1.0
        e = scipy.linalg.expm(aug)
        phi, ga, gb = e[:2, :2], e[:2, 2], e[:2, 3]
        idx = [j, r + j]
        A[np.ix_(idx, idx)] = phi
        BV0[idx] = np.outer(ga - gb, leg.Pm[j])
        BV1[idx] = np.outer(gb, leg.Pm[j])
        BF0[idx] = np.outer(ga - gb, leg.Fm[j])
        BF1[idx] = np.outer(gb, leg.Fm[j])
    out = np.zeros((2 * r, 3))
    out[:r, 0] = leg.c_tip[0]
    out[:r, 1] = leg.c_tip[1]
    out[r:, 2] = leg.c_tip[1]
    charge = np.zeros((2 * r, 2))
    charge[:r] = leg.Pm
    damping = leg.beta * leg.omega**2
    return DiscreteLeg(dt, A, BV0, BV1, BF0, BF1, out, charge, damping, leg.omega**2)
