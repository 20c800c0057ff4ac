"""The motor kernel's data: precomputed tables, per-motor conditions, state and outputs.

Four reduced legs and the drive rod: normal load sharing, friction, hanging weight.

Geometry: all four legs stand side by side under the rod; their tips move axially (towards
the rod, +a) and transversely (along the rod axis, +x = up, against gravity). The rollers
press the rod onto the tips with the constant preload N; the rod's normal position z is
quasi-static (it has no normal inertia in this model), so at every step

    n_i = k_c * max(0, a_i - z),   sum_i n_i = N,

with a_i the tip's axial position at the end of the step, which itself yields under n_i
through the leg's exact step compliance. The normal load therefore moves from pair to pair
as their tips rise and fall: the hand-over is mechanics, not a schedule.

Along the rod: (m_rod + L0/g) x'' = sum_i f_i - L0, f_i = mu(v_s,i) n_i, v_s,i = y'_i - x',
and each tip feels -f_i. The contact forces are implicit in the end-of-step state (the
trapezoidal rule: forces linear over the step between the known start value and the
unknown end value), so the stiff leg-friction coupling is stable at any step and the
scheme is second order (halving dt from 12.5 us changes the speed by < 0.5 %). For the
piecewise-linear laws the implicit step is solved exactly; for LuGre by Newton.

Time stepping: each leg's modal oscillators are stepped exactly (matrix exponential with
a first-order hold on voltages and tip forces); the rod velocity by the trapezoidal rule.
All arrays carry a leading motor axis; no Python loop runs over motors, legs or modes in
a backend's ``step``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from . import model_cache
from .element import LegFEM
from .friction import DEFAULT_FRICTION, LAWS, FrictionCoeffs, make_law
from .params import GRAVITY, MotorParams
from .reduction import DiscreteLeg, ReducedLeg, discretise, reduce_leg

__all__ = ["N_LEGS", "N_ELECTRODES", "NEWTON_ITERATIONS", "NEWTON_MARGIN", "Conditions",
    "MotorState", "StepOutputs", "Ramp", "MotorTables", "motor_tables"]

N_LEGS = 4
N_ELECTRODES = 8
NEWTON_ITERATIONS = 8
"""Fixed Newton count of the implicit contact step for smooth laws (every backend)."""
NEWTON_MARGIN = 1e-3
"""Slack on the passive slip bound in the Newton safeguard [m/s] (every backend)."""


class Conditions(NamedTuple):
    """Per-motor operating conditions (leading axis: motors)."""

    load: np.ndarray
    """Hanging weight L0 [N], (M,), >= 0; pulls the rod down (-x)."""
    preload: np.ndarray
    """Normal preload N [N], (M,)."""
    mass: np.ndarray
    """Moving mass m_rod + L0/g [kg], (M,)."""
    friction: FrictionCoeffs
    """Friction coefficients, each (M, 1)."""
    actuation: np.ndarray
    """Relative actuation (d33) multiplier [-], (M, 1, 1)."""


class MotorState(NamedTuple):
    """State of M motors."""

    legs: np.ndarray
    """Leg modal state [q, q'] per leg, (M, 4, 2r) [sqrt(kg) m, sqrt(kg) m/s]."""
    rod_x: np.ndarray
    """Rod position along its axis, up positive [m], (M,)."""
    rod_v: np.ndarray
    """Rod velocity [m/s], (M,)."""
    friction_z: np.ndarray
    """Friction internal state per contact (LuGre bristle deflection [m]), (M, 4)."""
    slip: np.ndarray
    """Slip velocity of each contact at the end of the last step [m/s], (M, 4)."""
    charge: np.ndarray
    """Charge on each electrode [C], (M, 8)."""
    forces: np.ndarray
    """Contact forces on each leg tip at the end of the last step (axial, transverse) [N],
    (M, 4, 2): minus the normal and friction forces on the rod."""
    damping_power: np.ndarray
    """Leg damping power at the end of the last step [W], (M,)."""


class Ramp(NamedTuple):
    """Electrode voltages that ramp linearly over one control period: the compact form of
    the voltage array the ramp driver plays, which a backend's ``run`` takes in place of it
    (the compiled backend then never builds the array).

    Channel c goes from u0 to u0 + dv over ``substeps`` steps; at the step boundaries
    j = 0 .. n it is u0, u0 + dv * (j / n) for 0 < j < n, u0 + dv; electrode e carries
    channel e mod C (``copies`` = 8 / C for a backend: the wiring of four channels to eight
    electrodes repeats the channels)."""

    u0: np.ndarray
    """Channel voltages at the start [V], (M, C), C = 4 or 8."""
    dv: np.ndarray
    """Change over the period [V], (M, C)."""
    substeps: int
    """Physics steps n of the period, >= 1."""
    copies: int
    """Times the C channels repeat side by side: C x copies voltages per motor."""

    def voltages(self) -> np.ndarray:
        """The voltages at the n + 1 step boundaries, (n + 1, M, copies x C) [V]."""
        u0, dv, n, copies = self.u0, self.dv, self.substeps, self.copies
        m, c = u0.shape
        volts = np.empty((n + 1, m, copies, c))
        volts[0] = u0.reshape(m, 1, c)  # (each row into every copy: one broadcast copy)
        for j in range(1, n):  # a few substeps; vectorised over motors and channels
            volts[j] = (u0 + dv * (j / n)).reshape(m, 1, c)
        volts[n] = (u0 + dv).reshape(m, 1, c)
        return volts.reshape(n + 1, m, copies * c)


class StepOutputs(NamedTuple):
    """What one step reports, per motor (end-of-step values unless 'mean over the step')."""

    rod_x: np.ndarray
    """Rod position [m], (M,)."""
    rod_v: np.ndarray
    """Rod velocity [m/s], (M,)."""
    tip: np.ndarray
    """Tip (axial, transverse) displacement of each leg [m], (M, 4, 2)."""
    tip_velocity: np.ndarray
    """Tip transverse velocity [m/s], (M, 4)."""
    normal: np.ndarray
    """Normal force of each leg on the rod [N], (M, 4)."""
    friction: np.ndarray
    """Friction force of each leg on the rod, up positive [N], (M, 4)."""
    slip: np.ndarray
    """Slip velocity tip - rod [m/s], (M, 4)."""
    charge: np.ndarray
    """Electrode charge [C], (M, 8)."""
    current: np.ndarray
    """Electrode current, mean over the step [A], (M, 8)."""
    electrical_power: np.ndarray
    """Electrical input power, mean over the step [W], (M,)."""
    mechanical_power: np.ndarray
    """Mechanical output power L0 * v (lifting the weight) [W], (M,)."""
    friction_power: np.ndarray
    """Power dissipated at the contacts, sum f_i v_s,i [W], (M,)."""
    damping_power: np.ndarray
    """Power dissipated by [C] = beta [K] in the legs, mean over the step [W], (M,)."""


class MotorTables:
    """The precomputed reduced motor for one parameter set, physics step(s) and friction law:
    everything a backend's pure ``step(tables, state, v0, v1, cond, rate)`` reads, built
    once with scipy and never changed.

    ``dt`` is one physics step [s], or a tuple of them (multi-rate: each motor picks its
    step per call through ``rate``, e.g. a drive cycle of fixed sample count at a
    per-motor frequency). Build with :func:`motor_tables` (cached).
    """

    def __init__(self, params: MotorParams, dt, friction: str = DEFAULT_FRICTION):
        dts = _steps(dt)
        self.params = params
        self.dts = dts
        """Physics step(s) [s], (G,)."""
        self.dt = float(dts[0])
        """The physics step [s] used when ``rate`` is None."""
        self.law = make_law(friction, params)
        self.friction_name = friction
        self.fem = LegFEM(params)
        self.leg: ReducedLeg = reduce_leg(self.fem)
        discs = [discretise(self.leg, float(h)) for h in dts]
        self.disc: DiscreteLeg = discs[0]
        sens = np.stack([d.out.T @ d.BF1 for d in discs])  # d(a, y, y')_end / d(F)_end
        self.axial_step_compliance = sens[:, 0, 0].copy()
        """End-of-step tip axial displacement per newton of axial tip force [m/N], (G,)."""
        self.transverse_step_mobility = sens[:, 2, 1].copy()
        """End-of-step tip transverse velocity per newton of transverse force [m/(N s)], (G,)."""
        cross = np.max(np.abs(sens[:, 0, 1]) / np.abs(sens[:, 1, 1]))
        cross = max(cross, np.max(np.abs(sens[:, 2, 0]) / np.abs(sens[:, 2, 1])))
        if cross > 1e-6:  # axial and bending decouple for the symmetric section
            raise RuntimeError(f"unexpected axial-bending coupling {cross:.2e} in the leg")
        kc = params.contact_stiffness
        self.contact_step_stiffness = kc / (1.0 + kc * self.axial_step_compliance)
        """Series stiffness of contact and leg over one step [N/m], (G,)."""
        self.cap = self.leg.clamped_capacitance.T.copy()
        self.r = r = self.leg.r
        # fused maps: [q, q', V0, V1, F0] -> [s_free, tip outputs, motional charge] and
        # F1 -> the same, so one matrix product per phase of the step
        post = np.hstack([np.eye(2 * r), self.disc.out, self.disc.charge])  # (2r, 2r+5)
        self.W = np.stack([np.vstack([d.A.T, d.BV0.T, d.BV1.T, d.BF0.T]) @ post for d in discs])
        self.E = np.stack([d.BF1.T @ post for d in discs])
        self.damping = self.disc.damping
        self.damping_legs = np.tile(self.damping, N_LEGS)  # the four legs side by side

    # --- set-up helpers ---
    def conditions(
        self,
        n_motors: int,
        load=0.0,
        direction="lift",
        preload=None,
        friction_scale=1.0,
        actuation=1.0,
    ) -> Conditions:
        """Per-motor conditions; scalars broadcast. ``direction`` picks the friction slope
        ('lift' or 'lower', scalar or per motor); L0 >= 0 always pulls down."""
        p = self.params
        n = int(n_motors)
        load = _per_motor("load", load, n, 0.0, 1e3)
        preload = _per_motor("preload", p.preload if preload is None else preload, n, 0.0, 1e4)
        scale = _per_motor("friction_scale", friction_scale, n, 0.0, 10.0)
        act = _per_motor("actuation", actuation, n, 0.0, 10.0)
        dirs = np.broadcast_to(np.asarray(direction), (n,))
        bad = set(dirs.tolist()) - {"lift", "lower"}
        if bad:
            raise ValueError(f"direction must be 'lift' or 'lower', got {sorted(bad)}")
        slope = np.where(dirs == "lift", p.friction_slope_lift, p.friction_slope_lower)
        coeffs = FrictionCoeffs(
            slope=slope[:, None].astype(float),
            mu_max=np.full((n, 1), p.friction_mu_max),
            scale=scale[:, None],
        )
        return Conditions(load, preload, p.rod_mass + load / GRAVITY, coeffs, act[:, None, None])

    def initial_state(self, n_motors: int) -> MotorState:
        """All motors at rest, legs undeformed, voltages zero."""
        n = int(n_motors)
        return MotorState(
            legs=np.zeros((n, N_LEGS, 2 * self.r)),
            rod_x=np.zeros(n),
            rod_v=np.zeros(n),
            friction_z=np.zeros((n, N_LEGS)),
            slip=np.zeros((n, N_LEGS)),
            charge=np.zeros((n, N_ELECTRODES)),
            forces=np.zeros((n, N_LEGS, 2)),
            damping_power=np.zeros(n),
        )

def _steps(dt) -> np.ndarray:
    """The physics step(s) [s] as a (G,) array, checked."""
    dts = np.atleast_1d(np.asarray(dt, dtype=float))
    if dts.ndim != 1 or dts.size == 0:
        raise ValueError(f"dt must be a step or a 1-D sequence of steps, got {dt!r}")
    if not np.all(np.isfinite(dts) & (dts >= 1e-8) & (dts <= 1e-2)):
        raise ValueError(f"dt = {dt!r} s is outside the allowed range [1e-8, 1e-2]")
    return dts


def _per_motor(name: str, value, n: int, lo: float, hi: float) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    arr = np.broadcast_to(arr, (n,)).astype(float)
    if not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi):
        raise ValueError(f"{name} must be finite and within [{lo}, {hi}], got {value!r}")
    return arr



@lru_cache(maxsize=32)
def motor_tables(params: MotorParams, dt, friction: str = DEFAULT_FRICTION) -> MotorTables:
    """Cached :class:`MotorTables` for (params, dt, friction); dt: a step or a tuple [s].

    Cached in the process and on disk (:mod:`piezo_env.physics.model_cache`): a fresh
    process loads a model built before without importing scipy. Built with one BLAS
    thread (a few ms): threaded BLAS on these small eigen- and exponential problems only
    spins, and many processes building at once (subprocess vector envs) then starve each
    other."""
    dts = _steps(dt)
    if friction not in LAWS:
        raise ValueError(f"friction must be one of {sorted(LAWS)}, got {friction!r}")
    key = model_cache.cache_key(params, dts, friction, LAWS[friction])

    def build() -> MotorTables:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1, user_api="blas"):
            return MotorTables(params, dt, friction)

    return model_cache.load_or_build(key, build)
