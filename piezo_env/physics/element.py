"""Coupled-field Timoshenko bimorph element (paper eqs. 2-19) and the assembled leg.

Per node: axial u, transverse v, rotation theta (mechanical) and the electric
displacements D^U, D^L of the upper and lower stack (electrical). Interpolation as eq. 2:
u linear, v cubic, theta quadratic, with the interdependent (locking-free) shape functions
of Friedman & Kosmatka (1993), phi = 12 EI / (kappa G A l^2); D linear (eq. 4).

Readings (docs/model.md#piezoelectric-constants):
* e-form constitutive law with eps = eps^S (clamped) and e = d c^E; the uncondensed
  stiffness carries the piezo-stiffening e^2/eps^S of each stack's mean strain, so that
  condensing D for voltage-driven electrodes (eq. 18) gives exactly the short-circuit
  stiffness c^E, as a voltage amplifier imposes.
* The electrical DOF are element-local (D may jump between elements, as it does across
  the internal electrodes of a multilayer stack); each element condenses its own.
* A stack is one effective layer of length L with field E3 = V / L, so the work of the
  electrode voltage is (V / L) * w h * integral(delta D) dx (eq. 16) and the electrode
  charge is Q = (w h / L) * integral(D) dx.
Axis: x along the leg from the clamp, y transverse (the rod's axis); the upper stack
sits at y in (0, h), so it bends the leg towards -y when it extends.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .params import MotorParams

__all__ = ["ElementMatrices", "element_matrices", "LegFEM"]

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)


def _shape(xi: float, le: float, phi: float):
    """Shape functions at xi in [0, 1]: rows (N_u, N_v, N_theta) and x-derivatives.

    Element DOF order: [u1, v1, th1, u2, v2, th2].
    """
    c = 1.0 / (1.0 + phi)
    n = np.zeros((3, 6))
    dn = np.zeros((3, 6))
    n[0, 0], n[0, 3] = 1 - xi, xi
    dn[0, 0], dn[0, 3] = -1 / le, 1 / le
    n[1, 1] = c * (2 * xi**3 - 3 * xi**2 - phi * xi + 1 + phi)
    n[1, 2] = c * le * (xi**3 - (2 + phi / 2) * xi**2 + (1 + phi / 2) * xi)
    n[1, 4] = c * (-2 * xi**3 + 3 * xi**2 + phi * xi)
    n[1, 5] = c * le * (xi**3 - (1 - phi / 2) * xi**2 - (phi / 2) * xi)
    dn[1, 1] = c * (6 * xi**2 - 6 * xi - phi) / le
    dn[1, 2] = c * (3 * xi**2 - (4 + phi) * xi + (1 + phi / 2))
    dn[1, 4] = c * (-6 * xi**2 + 6 * xi + phi) / le
    dn[1, 5] = c * (3 * xi**2 - (2 - phi) * xi - phi / 2)
    n[2, 1] = c * 6 * (xi**2 - xi) / le
    n[2, 2] = c * (3 * xi**2 - (4 + phi) * xi + 1 + phi)
    n[2, 4] = c * 6 * (-(xi**2) + xi) / le
    n[2, 5] = c * (3 * xi**2 - (2 - phi) * xi)
    dn[2, 1] = c * 6 * (2 * xi - 1) / le**2
    dn[2, 2] = c * (6 * xi - (4 + phi)) / le
    dn[2, 4] = c * 6 * (-2 * xi + 1) / le**2
    dn[2, 5] = c * (6 * xi - (2 - phi)) / le
    return n, dn


@dataclass(frozen=True)
class ElementMatrices:
    """Matrices of one element (SI). kuu/muu: 6x6 on [u1 v1 th1 u2 v2 th2];
    kud: 4x6 and kdd: 4x4 on [DU1 DU2 DL1 DL2]; qd: 4x2 electrical load per volt
    (columns: upper, lower electrode)."""

    kuu: np.ndarray
    muu: np.ndarray
    kud: np.ndarray
    kdd: np.ndarray
    qd: np.ndarray


def element_matrices(p: MotorParams, le: float) -> ElementMatrices:
    """Element matrices for a bimorph element of length ``le`` [m] (eqs. 8, 11, 14-16)."""
    E, G, rho, kap = p.youngs_modulus, p.shear_modulus, p.density, p.shear_coefficient
    A, I, h, w = p.area, p.second_moment, p.stack_height, p.width
    eps, e = p.permittivity, p.e33
    phi = 12.0 * E * I / (kap * G * A * le**2)
    a_s = w * h  # one stack's section
    kuu = np.zeros((6, 6))
    muu = np.zeros((6, 6))
    kud = np.zeros((4, 6))
    kdd = np.zeros((4, 4))
    qd = np.zeros((4, 2))
    for gx, gw in zip(_GAUSS_X, _GAUSS_W, strict=True):
        xi = 0.5 * (gx + 1.0)
        wq = 0.5 * gw * le
        n, dn = _shape(xi, le, phi)
        gam = dn[1] - n[2]  # shear strain v' - theta
        kuu += wq * (E * A * np.outer(dn[0], dn[0]) + E * I * np.outer(dn[2], dn[2]))
        kuu += wq * kap * G * A * np.outer(gam, gam)
        muu += wq * rho * (A * (np.outer(n[0], n[0]) + np.outer(n[1], n[1])))
        muu += wq * rho * I * np.outer(n[2], n[2])
        nd = np.array([1 - xi, xi])
        for s, sign in ((0, -1.0), (1, +1.0)):  # upper stack centroid y=+h/2, lower y=-h/2
            b = dn[0] + sign * (h / 2) * dn[2]  # mean axial strain of the stack
            rows = slice(2 * s, 2 * s + 2)
            kuu += wq * (e**2 / eps) * a_s * np.outer(b, b)  # piezo-stiffening (D-form)
            kud[rows] += wq * (e / eps) * a_s * np.outer(nd, b)
            kdd[rows, rows] += wq * (a_s / eps) * np.outer(nd, nd)
            qd[rows, s] += wq * (a_s / p.length) * nd
    return ElementMatrices(kuu, muu, kud, kdd, qd)


class LegFEM:
    """Assembled clamped-free bimorph leg with the electrical DOF condensed (eq. 18).

    Mechanical DOF of nodes 1..n (node 0 clamped): index 3*(j-1) + (0 u, 1 v, 2 theta).
    Electrical DOF: 4 per element, element-local. Loads: the two electrode voltages
    [V] and the tip forces [N] (axial along +x, transverse along +y).
    """

    def __init__(self, params: MotorParams, n_elements: int | None = None):
        self.params = params
        self.n_elements = int(n_elements or params.n_elements)
        ne = self.n_elements
        le = params.length / ne
        em = element_matrices(params, le)
        nd = 3 * (ne + 1)
        kD = np.zeros((nd, nd))
        m = np.zeros((nd, nd))
        kud = np.zeros((4 * ne, nd))
        kdd = np.zeros((4 * ne, 4 * ne))
        qd = np.zeros((4 * ne, 2))
        for j in range(ne):  # assembly (set-up only, not in any step path)
            s = slice(3 * j, 3 * j + 6)
            r = slice(4 * j, 4 * j + 4)
            kD[s, s] += em.kuu
            m[s, s] += em.muu
            kud[r, s] = em.kud
            kdd[r, r] = em.kdd
            qd[r] = em.qd
        free = slice(3, nd)
        self.K_uu = kD[free, free]
        """Uncondensed (D-form) mechanical stiffness [N/m, N, N m] on free DOF."""
        self.M = m[free, free]
        """Consistent mass with rotary inertia [kg, kg m, kg m^2]."""
        self.K_ud = kud[:, free]
        self.K_dd = kdd
        self.Q_d = qd
        """Electrical load per volt, (4n, 2) for [upper, lower] electrode."""
        kdd_inv_kud = np.linalg.solve(kdd, self.K_ud)
        kdd_inv_qd = np.linalg.solve(kdd, qd)
        self.K = self.K_uu - self.K_ud.T @ kdd_inv_kud
        """Condensed (short-circuit) stiffness, eq. 18."""
        self.K = 0.5 * (self.K + self.K.T)
        self.piezo_load = self.K_ud.T @ kdd_inv_qd
        """Mechanical load per volt, (3n, 2): K_ud^T K_dd^-1 Q_d (eq. 18 right side)."""
        self.clamped_capacitance = qd.T @ kdd_inv_qd
        """Clamped capacitance matrix of the two electrodes [F], (2, 2)."""
        self.C = params.damping_beta * self.K
        """Damping [C] = beta [K] [N s/m]."""
        n = nd - 3
        self.ndof = n
        self.tip_axial, self.tip_transverse, self.tip_rotation = n - 3, n - 2, n - 1
        self.tip_force_load = np.zeros((n, 2))
        """Load of unit tip forces, (n, 2): columns axial, transverse."""
        self.tip_force_load[self.tip_axial, 0] = 1.0
        self.tip_force_load[self.tip_transverse, 1] = 1.0

    # --- loads and recovery ---
    def load(self, voltages, tip_forces=(0.0, 0.0)) -> np.ndarray:
        """Mechanical load vector(s) for voltages (..., 2) [V] and tip forces (..., 2) [N]."""
        v = np.asarray(voltages, float)
        f = np.asarray(tip_forces, float)
        return v @ self.piezo_load.T + f @ self.tip_force_load.T

    def static(self, voltages, tip_forces=(0.0, 0.0)) -> np.ndarray:
        """Static displacement (n,) under voltages [V] and tip forces [N]."""
        return np.linalg.solve(self.K, self.load(voltages, tip_forces))

    def tip(self, x) -> np.ndarray:
        """Tip (axial, transverse) displacement [m] of displacement(s) x (..., n)."""
        x = np.asarray(x)
        return np.stack([x[..., self.tip_axial], x[..., self.tip_transverse]], axis=-1)

    def electric_displacement(self, voltages, x) -> np.ndarray:
        """Recovered electrical DOF (eq. 19) [C/m^2], (4n,)."""
        rhs = self.Q_d @ np.asarray(voltages, float) + self.K_ud @ np.asarray(x, float)
        return np.linalg.solve(self.K_dd, rhs)

    def charge(self, voltages, x) -> np.ndarray:
        """Charge on the (upper, lower) electrode [C]: Q = Q_d^T D = C_clamped V + P^T x."""
        return self.Q_d.T @ self.electric_displacement(voltages, x)

    @cached_property
    def _modes(self):
        import scipy.linalg  # lazily: a process that loads cached tables never needs it

        w2, vecs = scipy.linalg.eigh(self.K, self.M)
        return np.sqrt(np.maximum(w2, 0.0)), vecs

    def natural_frequencies(self, k: int | None = None) -> np.ndarray:
        """Undamped natural frequencies [Hz], ascending (first k)."""
        return self._modes[0][:k] / (2 * np.pi)

    def mode_shapes(self, k: int | None = None) -> np.ndarray:
        """Mass-normalised mode shapes, (n, k)."""
        return self._modes[1][:, :k]

    def mode_kind(self, k: int | None = None) -> list[str]:
        """'axial' or 'bending' for each of the first k modes (by tip participation)."""
        shapes = self.mode_shapes(k)
        ax = np.abs(shapes[0::3]).sum(axis=0)
        tr = np.abs(shapes[1::3]).sum(axis=0) + np.abs(shapes[2::3]).sum(axis=0) * 1e-3
        return ["axial" if a > t else "bending" for a, t in zip(ax, tr, strict=True)]

    # --- time response of the full model (validation oracle for the reduction) ---
    def newmark(self, dt: float, voltages, tip_forces=None, x0=None) -> np.ndarray:
        """Newmark average-acceleration response (gamma=1/2, beta=1/4), as the paper.

        voltages: (nt, 2) [V] at t = k dt; tip_forces: (nt, 2) [N] or None.
        Returns the displacement history (nt, n), starting at rest (or x0).
        """
        v = np.asarray(voltages, float)
        nt = v.shape[0]
        f = np.zeros((nt, 2)) if tip_forces is None else np.asarray(tip_forces, float)
        loads = self.load(v, f)
        import scipy.linalg

        K, M, C = self.K, self.M, self.C
        x = np.zeros(self.ndof) if x0 is None else np.asarray(x0, float).copy()
        xd = np.zeros(self.ndof)
        xdd = np.linalg.solve(M, loads[0] - K @ x)
        a0, a1 = 4.0 / dt**2, 2.0 / dt
        keff = K + a0 * M + a1 * C
        lu = scipy.linalg.lu_factor(keff)
        out = np.empty((nt, self.ndof))
        out[0] = x
        for k in range(1, nt):  # time loop of the oracle only
            rhs = loads[k] + M @ (a0 * x + 4.0 / dt * xd + xdd) + C @ (a1 * x + xd)
            xn = scipy.linalg.lu_solve(lu, rhs)
            xdn = a1 * (xn - x) - xd
            xdd = a0 * (xn - x) - 4.0 / dt * xd - xdd
            x, xd = xn, xdn
            out[k] = x
        return out
