"""Friction laws at the leg-rod contacts, behind one small interface.

A law maps the end-of-step slip velocity v_s = (tip velocity - rod velocity) [m/s] to a
friction coefficient mu (force on the rod = mu * n, n the normal force [N]) and its slope
d mu / d v_s [s/m]. Piecewise-linear laws (``piecewise_linear = True``) also give their
``band`` (slope, saturation), for which :mod:`.motor` solves the implicit step exactly;
the others are solved by Newton on their linearisation. Laws with internal state (LuGre)
return the state at the end of the step, updated implicitly over dt. Every array is
(motors, legs); per-motor coefficients are (motors, 1).

Each law also carries its compiled scalar form, which the ``numba`` backend compiles once
(a C callback, cached on disk) and calls from its kernel through a function pointer, so a
new law needs no change in any backend:

* ``constants()``: the law's own parameters, a tuple of floats;
* ``compiled_eval(v, z, dt, p, out)``: one contact, p -> [slope, mu_max, scale,
  *constants()] of its motor, writes out[0:3] = (mu, dmu/dv, z at the step end); the same
  arithmetic as ``__call__``;
* ``compiled_band(p, out)`` (piecewise-linear laws): writes out[0:2] = ``band``.

p and out are raw float64 pointers (numba ``CPointer``); only element access is used.

Laws:
* ``slip``: the paper's slip-velocity law mu = k v_s, saturated at +/- mu_max;
  k differs for lifting and lowering (eq. 22/23 slopes).
* ``coulomb``: regularised Coulomb, mu = mu_c clip(v_s / v_reg, -1, 1).
* ``lugre``: LuGre (Canudas de Wit et al. 1995) with coefficients per newton of normal load.

Readings, defaults and their provenance: docs/model.md#friction-laws.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .params import MotorParams

__all__ = ["FrictionCoeffs", "SlipVelocityLaw", "CoulombLaw", "LuGreLaw", "StictionLaw", "LAWS",
           "DEFAULT_FRICTION", "make_law"]


class FrictionCoeffs(NamedTuple):
    """Per-motor friction coefficients, each (motors, 1)."""

    slope: np.ndarray
    """Slip-velocity slope k [s/m] (slip law)."""
    mu_max: np.ndarray
    """Saturation [-] (slip law)."""
    scale: np.ndarray
    """Multiplier on mu for domain randomisation [-] (all laws)."""


class SlipVelocityLaw:
    """mu = clip(k v_s, -mu_max, mu_max) (paper, eq. 20-21 with saturation)."""

    name = "slip"
    n_states = 0
    piecewise_linear = True

    def __init__(self, params: MotorParams):
        self.params = params

    def band(self, c: FrictionCoeffs):
        """(slope k [s/m], saturation mu_max [-]) of mu = clip(k v, -mu_max, mu_max)."""
        return c.slope * c.scale, c.mu_max * c.scale

    def __call__(self, v, z, dt, c: FrictionCoeffs):
        raw = c.slope * v
        inside = np.abs(raw) < c.mu_max
        mu = np.clip(raw, -c.mu_max, c.mu_max) * c.scale
        dmu = np.where(inside, c.slope * c.scale, 0.0)
        return mu, dmu, z

    def constants(self) -> tuple[float, ...]:
        return ()

    @staticmethod
    def compiled_eval(v, z, dt, p, out):
        slope, mu_max, scale = p[0], p[1], p[2]
        raw = slope * v
        out[0] = min(max(raw, -mu_max), mu_max) * scale
        out[1] = slope * scale if abs(raw) < mu_max else 0.0
        out[2] = z

    @staticmethod
    def compiled_band(p, out):
        out[0] = p[0] * p[2]
        out[1] = p[1] * p[2]


class CoulombLaw:
    """Regularised Coulomb: mu = mu_c * clip(v_s / v_reg, -1, 1).

    The regularisation is linear inside |v_s| < v_reg: piecewise linear, so the implicit
    contact solve is exact (a tanh regularisation made Newton cycle at steps above ~2 us)."""

    name = "coulomb"
    n_states = 0
    piecewise_linear = True

    def __init__(self, params: MotorParams):
        self.mu_c = params.coulomb_mu
        self.v_reg = params.coulomb_velocity

    def band(self, c: FrictionCoeffs):
        """(slope [s/m], saturation [-]) of the linear regularisation."""
        return self.mu_c / self.v_reg * c.scale, self.mu_c * c.scale

    def __call__(self, v, z, dt, c: FrictionCoeffs):
        u = v / self.v_reg
        mu = self.mu_c * np.clip(u, -1.0, 1.0) * c.scale
        dmu = np.where(np.abs(u) < 1.0, self.mu_c / self.v_reg, 0.0) * c.scale
        return mu, dmu, z

    def constants(self) -> tuple[float, ...]:
        return (self.mu_c, self.v_reg)

    @staticmethod
    def compiled_eval(v, z, dt, p, out):
        scale, mu_c, v_reg = p[2], p[3], p[4]
        u = v / v_reg
        out[0] = mu_c * min(max(u, -1.0), 1.0) * scale
        out[1] = (mu_c / v_reg if abs(u) < 1.0 else 0.0) * scale
        out[2] = z

    @staticmethod
    def compiled_band(p, out):
        out[0] = p[3] / p[4] * p[2]
        out[1] = p[3] * p[2]


class LuGreLaw:
    """LuGre: dz/dt = v - sigma0 |v| z / g(v), mu = sigma0 z + sigma1 dz/dt + sigma2 v,
    g(v) = mu_c + (mu_s - mu_c) exp(-(v/v_s)^2). Bristle state z [m], implicit Euler."""

    name = "lugre"
    n_states = 1
    piecewise_linear = False

    def __init__(self, params: MotorParams):
        p = params
        self.s0, self.s1, self.s2 = p.lugre_sigma0, p.lugre_sigma1, p.lugre_sigma2
        self.mu_c, self.mu_s, self.vs = p.coulomb_mu, p.lugre_mu_static, p.lugre_stribeck_velocity

    def g(self, v):
        """Steady-state coefficient g(v) [-]."""
        return self.mu_c + (self.mu_s - self.mu_c) * np.exp(-((v / self.vs) ** 2))

    def __call__(self, v, z, dt, c: FrictionCoeffs):
        ex = np.exp(-((v / self.vs) ** 2))
        g = self.mu_c + (self.mu_s - self.mu_c) * ex
        dg = (self.mu_s - self.mu_c) * ex * (-2.0 * v / self.vs**2)
        av = np.abs(v)
        den = 1.0 + dt * self.s0 * av / g
        dden = dt * self.s0 * (np.sign(v) / g - av * dg / g**2)
        z1 = (z + dt * v) / den
        dz1 = (dt * den - (z + dt * v) * dden) / den**2
        mu = (self.s0 * z1 + self.s1 * (z1 - z) / dt + self.s2 * v) * c.scale
        dmu = ((self.s0 + self.s1 / dt) * dz1 + self.s2) * c.scale
        return mu, dmu, z1

    def constants(self) -> tuple[float, ...]:
        return (self.s0, self.s1, self.s2, self.mu_c, self.mu_s, self.vs)

    @staticmethod
    def compiled_eval(v, z, dt, p, out):
        scale, s0, s1, s2, mu_c, mu_s, vs = p[2], p[3], p[4], p[5], p[6], p[7], p[8]
        u = v / vs
        ex = math.exp(-(u * u))
        g = mu_c + (mu_s - mu_c) * ex
        dg = (mu_s - mu_c) * ex * (-2.0 * v / (vs * vs))
        av = abs(v)
        sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        den = 1.0 + dt * s0 * av / g
        dden = dt * s0 * (sgn / g - av * dg / (g * g))
        z1 = (z + dt * v) / den
        dz1 = (dt * den - (z + dt * v) * dden) / (den * den)
        out[0] = (s0 * z1 + s1 * (z1 - z) / dt + s2 * v) * scale
        out[1] = ((s0 + s1 / dt) * dz1 + s2) * scale
        out[2] = z1


class StictionLaw:
    """Slip-velocity friction with true stiction: mu = clip(k v_s + phi, -mu_max, mu_max),
    phi an elastic-plastic (Prandtl / Jenkins) element of stiffness sigma0 per newton of
    normal load and yield level mu_c: phi = sigma0 z, dz/dt = v_s while |phi| < mu_c,
    phi = +/- mu_c (z at +/- mu_c / sigma0) while it slides.

    At rest (v_s = 0) the contact carries any |f| <= mu_c n through phi with no creep; in
    gross sliding mu = sign(v_s) min(mu_max, mu_c + k |v_s|): the paper's slip-velocity slope
    on top of the kinetic level mu_c (static limit = kinetic level at zero slip).
    ``stiffness`` 0 is the rigid limit (phi set-valued in [-mu_c, mu_c] at v_s = 0,
    no state); mu_c = 0 with a rigid contact is the slip law.

    The implicit step is exact: with z advanced by implicit Euler and clipped to the yield,
    each leg's friction is a continuous, monotone, piecewise-linear function of the rod's
    end velocity with four nodes (``numpy_backend.stick_nodes``). ``band`` gives
    (k, mu_max), ``stick_level`` mu_c and ``stiffness`` sigma0, each times the friction
    scale. ``__call__`` (the smooth-law interface; not used by the solver) evaluates mu
    at slip v for the deflection z over dt."""

    name = "stiction"
    piecewise_linear = True

    def __init__(self, params: MotorParams):
        self.mu_c = params.stiction_mu
        self.k = params.stiction_slope
        self.mu_max = params.stiction_mu_max
        self.s0 = params.stiction_stiffness
        self.n_states = 1 if self.s0 > 0.0 else 0

    def band(self, c: FrictionCoeffs):
        """(slope k [s/m], saturation mu_max [-]), times the scale."""
        return self.k * c.scale, self.mu_max * c.scale

    def stick_level(self, c: FrictionCoeffs):
        """Yield level of the elastic-plastic element = static limit mu_c [-], scaled."""
        return self.mu_c * c.scale

    def stiffness(self, c: FrictionCoeffs):
        """Elastic-plastic stiffness sigma0 per newton of normal load [1/m], scaled."""
        return self.s0 * c.scale

    def __call__(self, v, z, dt, c: FrictionCoeffs):
        k, mu_max, mu_c = self.k * c.scale, self.mu_max * c.scale, self.mu_c * c.scale
        if self.n_states:
            zc = self.mu_c / self.s0
            z1 = np.clip(z + dt * v, -zc, zc)
            phi = self.s0 * c.scale * z1
            dphi = np.where(np.abs(z + dt * v) < zc, self.s0 * c.scale * dt, 0.0)
        else:
            z1 = z
            phi = np.sign(v) * mu_c
            dphi = np.zeros_like(v)
        raw = k * v + phi
        mu = np.clip(raw, -mu_max, mu_max)
        dmu = np.where(np.abs(raw) < mu_max, k + dphi, 0.0)
        return mu, dmu, z1

    def constants(self) -> tuple[float, ...]:
        return (self.mu_c, self.k, self.mu_max, self.s0)

    @staticmethod
    def compiled_eval(v, z, dt, p, out):
        scale, mu_c, k, mu_max, s0 = p[2], p[3], p[4], p[5], p[6]
        if s0 > 0.0:
            zc = mu_c / s0
            zt = z + dt * v
            z1 = min(max(zt, -zc), zc)
            phi = s0 * scale * z1
            dphi = s0 * scale * dt if abs(zt) < zc else 0.0
        else:
            z1 = z
            phi = (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)) * mu_c * scale
            dphi = 0.0
        raw = k * scale * v + phi
        lim = mu_max * scale
        out[0] = min(max(raw, -lim), lim)
        out[1] = k * scale + dphi if abs(raw) < lim else 0.0
        out[2] = z1

    @staticmethod
    def compiled_band(p, out):
        out[0] = p[4] * p[2]
        out[1] = p[5] * p[2]
        out[2] = p[3] * p[2]
        if p[6] > 0.0:  # rigid contacts leave out[3] alone
            out[3] = p[6] * p[2]


LAWS = {"slip": SlipVelocityLaw, "coulomb": CoulombLaw, "lugre": LuGreLaw,
        "stiction": StictionLaw}

DEFAULT_FRICTION = "stiction"
"""The law used where none is named: it holds the load at rest (no creep) and meets the
paper's load-speed lines with the calibrated set (docs/model.md#friction-laws); 'slip' is
the paper's own law."""


def make_law(name: str, params: MotorParams):
    """The friction law called ``name`` ('slip', 'coulomb', 'lugre' or 'stiction')."""
    if name not in LAWS:
        raise ValueError(f"friction must be one of {sorted(LAWS)}, got {name!r}")
    return LAWS[name](params)
