"""The numpy backend: the reference implementation of the motor step.

``step(tables, state, v0, v1, cond, rate)`` advances M motors by one physics step; it is
pure (inputs are never written) and vectorised over motors, legs and modes (no Python
loop over them). The physics is described in :mod:`piezo_env.physics.kernel`.
"""

from __future__ import annotations

from contextlib import contextmanager
from functools import lru_cache

import numpy as np

from ..kernel import (
    N_ELECTRODES,
    N_LEGS,
    NEWTON_ITERATIONS,
    NEWTON_MARGIN,
    Conditions,
    MotorState,
    MotorTables,
    Ramp,
    StepOutputs,
)
from . import RunResult

__all__ = ["BLAS_SWITCH_WORK", "one_blas_thread", "step", "run"]

_BLAS: list | None = None


BLAS_SWITCH_WORK = 256
"""Motor-steps from which a run switches BLAS to one thread (a switch costs ~25 us)."""


@contextmanager
def one_blas_thread(work: int = BLAS_SWITCH_WORK):
    """Run the block with one BLAS thread, then restore the process's setting.

    The step's matrix products are small ((4 M, ~16) @ (~16, ~15)); threaded BLAS only
    loses on them, and its spinning threads slow every other process on a busy machine
    (many vectorised envs, subprocess workers). The library handles are found once
    (threadpoolctl). Switching costs ~25 us, so runs of fewer than
    :data:`BLAS_SWITCH_WORK` motor-steps (``work``) leave the setting alone."""
    global _BLAS
    if work < BLAS_SWITCH_WORK:
        yield
        return
    if _BLAS is None:
        from threadpoolctl import ThreadpoolController

        _BLAS = ThreadpoolController().select(user_api="blas").lib_controllers
    before = [lib.num_threads for lib in _BLAS]
    for lib, n in zip(_BLAS, before, strict=True):
        if n != 1:
            lib.set_num_threads(1)
    try:
        yield
    finally:
        for lib, n in zip(_BLAS, before, strict=True):
            if n != 1:
                lib.set_num_threads(n)


_INV_COUNT = 1.0 / np.arange(1, N_LEGS + 1)
# running sums along a short last axis as one matrix product (x @ _PREFIX[n])[:, j] =
# sum_{i <= j} x[:, i]: numpy's cumsum over rows of 4 or 8 costs several times more
_PREFIX = {n: np.triu(np.ones((n, n))) for n in (N_LEGS, 2 * N_LEGS - 1, 2 * N_LEGS)}


def _solve_newton(law, state, cond, normal, w, h, g, vn, dt):
    """Implicit step for a smooth law: Newton on its linearisation, a fixed number of
    times; each linear solve is closed-form over the four legs (Sherman-Morrison)."""
    vs, z = state.slip, state.friction_z
    for _ in range(NEWTON_ITERATIONS):  # fixed count, vectorised over motors and legs
        mu, dmu, _ = law(vs, z, dt, cond.friction)
        c = normal * dmu
        den = 1.0 + c * h
        alpha = (normal * (mu - dmu * vs) + c * w) / den
        gamma = c / den
        v_new = (vn + g * (alpha.sum(axis=1) - cond.load)) / (1.0 + g * gamma.sum(axis=1))
        # safeguard: a passive contact cannot slip faster than the free slip w - v
        # (plus a margin for bristle relaxation); keeps Newton off far, folded branches
        free = w - v_new[:, None]
        fric = alpha - gamma * v_new[:, None]
        vs = w - h * fric - v_new[:, None]
        guess = np.minimum(np.maximum(vs, np.minimum(free, 0.0) - NEWTON_MARGIN),
                           np.maximum(free, 0.0) + NEWTON_MARGIN)
        vs_lin, vs = vs, guess
    _, _, z_new = law(vs_lin, z, dt, cond.friction)
    return v_new, fric, vs_lin, z_new



def step(
    tables: MotorTables,
    state: MotorState,
    v0: np.ndarray,
    v1: np.ndarray,
    cond: Conditions,
    rate: np.ndarray | None = None,
) -> tuple[MotorState, StepOutputs]:
    """Advance M motors by one physics step. v0, v1: electrode voltages [V] at the
    start and end of the step, (M, 8), linear in between. rate: (M,) indices into
    ``dts`` (multi-rate models), None for ``dts[0]`` for every motor."""
    m = state.rod_x.shape[0]
    r2 = 2 * tables.r
    act = cond.actuation.reshape(m, 1)
    x_in = np.concatenate(
        [
            state.legs.reshape(m * N_LEGS, r2),
            (v0 * act).reshape(m * N_LEGS, 2),
            (v1 * act).reshape(m * N_LEGS, 2),
            state.forces.reshape(m * N_LEGS, 2),
        ],
        axis=1,
    )
    if rate is None:
        dt, k, h = tables.dt, tables.contact_step_stiffness[0], tables.transverse_step_mobility[0]
        dtc = dt
        E = tables.E[0]
        y = x_in @ tables.W[0]
    else:
        dt = tables.dts[rate]
        k = tables.contact_step_stiffness[rate][:, None]
        h = tables.transverse_step_mobility[rate][:, None]
        dtc = dt[:, None]
        E = tables.E[rate]
        y = (x_in.reshape(m, N_LEGS, -1) @ tables.W[rate]).reshape(m * N_LEGS, -1)
    # prediction of the legs without this step's end forces (start forces known)
    a_free = y[:, r2].reshape(m, N_LEGS)
    w = y[:, r2 + 2].reshape(m, N_LEGS)
    # normal load sharing at the step end, sum_i k (a_i - z)^+ = N, solved exactly by
    # the sorted-prefix rule
    srt = np.sort(a_free, axis=1)[:, ::-1]
    zc = (srt @ _PREFIX[N_LEGS] - cond.preload[:, None] / k) * _INV_COUNT
    count = (srt > zc).sum(axis=1)
    z_rod = zc[_rows(m), np.maximum(count - 1, 0)]
    normal = np.maximum(a_free - z_rod[:, None], 0.0)
    normal *= k
    # friction, implicit in the end-of-step slip velocity; the rod integrates the mean
    # of the start and end forces (trapezoidal), so its known half goes into v_half
    g = (0.5 * dt) / cond.mass
    v_half = state.rod_v - g * (state.forces[..., 1].sum(axis=1) + cond.load)
    if tables.law.piecewise_linear:
        v_new, fric, z_new = _solve_saturated(tables.law, cond, normal, w, h, g, v_half,
                                              state.friction_z, dtc)
        vs = w - h * fric - v_new[:, None]
    else:
        v_new, fric, vs, z_new = _solve_newton(tables.law, state, cond, normal, w, h, g,
                                               v_half, dtc)
    # legs take the end-of-step contact forces
    forces = np.empty((m, N_LEGS, 2))
    forces[..., 0] = -normal
    forces[..., 1] = -fric
    if rate is None:
        y += forces.reshape(m * N_LEGS, 2) @ E
    else:
        y += (forces @ E).reshape(m * N_LEGS, -1)
    legs = y[:, :r2].reshape(m, N_LEGS, r2)
    tip_o = y[:, r2 : r2 + 3].reshape(m, N_LEGS, 3)
    x_new = state.rod_x + 0.5 * dt * (state.rod_v + v_new)
    # electrodes: Q = C_clamped V + P^T q (eq. 19)
    charge = (v1.reshape(m * N_LEGS, 2) @ tables.cap).reshape(m, N_ELECTRODES)
    charge += act * y[:, r2 + 3 :].reshape(m, N_ELECTRODES)
    current = (charge - state.charge) / dtc
    p_el = 0.5 * np.einsum("ij,ij->i", v0 + v1, current)
    qd = y[:, tables.r : r2].reshape(m, N_LEGS * tables.r)
    p_damp_end = np.einsum("ij,ij,j->i", qd, qd, tables.damping_legs)
    p_damp = 0.5 * (state.damping_power + p_damp_end)
    new_state = MotorState(legs, x_new, v_new, z_new, vs, charge, forces, p_damp_end)
    out = StepOutputs(
        rod_x=x_new,
        rod_v=v_new,
        tip=tip_o[..., :2],
        tip_velocity=tip_o[..., 2],
        normal=normal,
        friction=fric,
        slip=vs,
        charge=charge,
        current=current,
        electrical_power=p_el,
        mechanical_power=cond.load * v_new,
        friction_power=np.einsum("ij,ij->i", fric, vs),
        damping_power=p_damp,
    )
    return new_state, out




@lru_cache(maxsize=64)
def _rows(m: int) -> np.ndarray:
    return np.arange(m)


def _solve_saturated(law, cond, normal, w, h, g, vn, z0=None, dt=None):
    """Exact implicit step for mu = clip(k v_s, -mu_max, mu_max); laws with a stick level
    (``stick_level``) go to :func:`_solve_stick`. Returns (v, friction, friction state).

    Given the rod's end velocity v, each leg's slip solves u + h n mu(u) = w - v, so its
    friction is f_i(v) = n_i mu_max clip((w_i - v) / B_i, -1, 1), B_i = (mu_max/k)(1 + h n_i k).
    The rod balance rho(v) = v - vn - g (sum_i f_i(v) - L0) = 0 is then piecewise linear and
    increasing in v: evaluate it at the 8 breakpoints w_i +/- B_i and interpolate.
    """
    if getattr(law, "stick_level", None) is not None:
        return _solve_stick(law, cond, normal, w, h, g, vn, z0, dt)
    k, mu_max = law.band(cond.friction)
    m = normal.shape[0]
    fmax = normal * mu_max
    half = (mu_max / k) * (1.0 + (h * k) * normal)
    # breakpoints and the change of rho's slope at each (+ entering, - leaving the band)
    dslope = fmax / half
    dslope *= g[:, None]
    bp_all = np.concatenate([w - half, w + half], axis=1)  # (M, 8)
    d_all = np.concatenate([dslope, -dslope], axis=1)
    order = np.argsort(bp_all, axis=1)
    idx = (order + _rows(m)[:, None] * 8).ravel()
    bp = bp_all.ravel()[idx].reshape(m, 8)
    slope = d_all.ravel()[idx].reshape(m, 8) @ _PREFIX[8]
    slope += 1.0  # slope of rho right of each breakpoint
    r = np.empty_like(bp)
    r[:, 0] = bp[:, 0] - vn - g * (fmax.sum(axis=1) - cond.load)  # all legs at +fmax
    r[:, 1:] = (slope[:, :-1] * np.diff(bp, axis=1)) @ _PREFIX[7]
    r[:, 1:] += r[:, :1]
    j = (r < 0.0).sum(axis=1)  # breakpoints below the root
    jl = np.maximum(j - 1, 0) + _rows(m) * 8
    s_lo = slope.ravel()[jl]
    s_lo[j == 0] = 1.0  # slope 1 left of the first breakpoint
    v = bp.ravel()[jl] - r.ravel()[jl] / s_lo  # rho is linear with slope s_lo right of b_lo
    u = w - v[:, None]
    u /= half
    fric = fmax * np.minimum(np.maximum(u, -1.0), 1.0)
    return v, fric, z0


def stick_nodes(k, mu_max, mu_c, sigma0, normal, h, z0, dt):
    """The four nodes (s_j, f_j), j = 1..4, of one contact's implicit friction f(s) and the
    slopes of its segments, for mu = clip(k u + phi, -mu_max, mu_max) with phi the
    elastic-plastic element (stiffness sigma0 per newton, yield mu_c, deflection z;
    sigma0 None: rigid, phi in [-mu_c, mu_c] set-valued at u = 0), u the slip at the step
    end and s = u + h n mu the free slip. Below s_1 f = -n mu_max, above s_4 f = +n mu_max;
    on [s_1, s_2] and [s_3, s_4] phi = -/+ mu_c (sliding, slope a_pl), on [s_2, s_3] the
    element is elastic (sticking, slope a_el); a segment may be empty (saturation inside
    the elastic range, or mu_c = 0 with a rigid contact). Arrays broadcast; returns
    (s1, s2, s3, s4, f1, f2, f3, f4, a_pl, a_el)."""
    hn = h * normal
    if sigma0 is None:  # rigid: the elastic range is u = 0
        e_lo = e_hi = np.zeros_like(normal * z0)
        m2, m3 = -mu_c, mu_c
        a2, a3 = e_lo, e_hi
        ke = None
    else:
        zc = mu_c / sigma0
        e_lo = (-zc - z0) / dt
        e_hi = (zc - z0) / dt
        ke = k + sigma0 * dt
        # saturation inside the elastic range empties that side's sliding segment
        in_hi = k * e_hi + mu_c > mu_max
        in_lo = k * e_lo - mu_c < -mu_max
        a3 = np.where(in_hi, (mu_max - sigma0 * z0) / ke, e_hi)
        a2 = np.where(in_lo, (-mu_max - sigma0 * z0) / ke, e_lo)
        m3 = np.where(in_hi, mu_max, k * e_hi + mu_c)
        m2 = np.where(in_lo, -mu_max, k * e_lo - mu_c)
    a4 = np.maximum((mu_max - mu_c) / k, a3)
    a1 = np.minimum((mu_c - mu_max) / k, a2)
    s1 = a1 - hn * mu_max
    s2 = a2 + hn * m2
    s3 = a3 + hn * m3
    s4 = a4 + hn * mu_max
    a_pl = normal * k / (1.0 + hn * k)
    a_el = 1.0 / h if ke is None else normal * ke / (1.0 + hn * ke)
    return (s1, s2, s3, s4, -normal * mu_max, normal * m2, normal * m3, normal * mu_max,
            a_pl, a_el)


def stick_friction(nodes, s):
    """f(s) of one contact from its :func:`stick_nodes` (arrays broadcast)."""
    s1, s2, s3, s4, f1, f2, f3, f4, a_pl, a_el = nodes
    return np.where(s <= s1, f1, np.where(s <= s2, f1 + a_pl * (s - s1), np.where(
        s <= s3, f2 + a_el * (s - s2), np.where(s <= s4, f3 + a_pl * (s - s3), f4))))


def _solve_stick(law, cond, normal, w, h, g, vn, z0, dt):
    """Exact implicit step for a law with a stick level (``StictionLaw``): each leg's
    friction f_i(s), s = w_i - v, is continuous, monotone and piecewise linear with four
    nodes (:func:`stick_nodes`), so rho(v) = v - vn - g (sum_i f_i(w_i - v) - L0) is
    piecewise linear and increasing: evaluate it at the 16 breakpoints v = w_i - s_j, take
    the largest with rho < 0 and the smallest with rho >= 0 (neighbours) and interpolate
    (slope 1 beyond them, where every leg is saturated). The elastic-plastic deflection
    is updated from the solved slip; a contact without normal load is released (z = 0)."""
    c = cond.friction
    k, mu_max = law.band(c)
    mu_c = law.stick_level(c)
    sigma0 = law.stiffness(c) if law.n_states else None
    hk = h if np.ndim(h) == 0 else h[..., None]
    dtk = dt if np.ndim(dt) == 0 else dt[..., None]
    nodes = stick_nodes(k[..., None], mu_max[..., None], mu_c[..., None],
                        None if sigma0 is None else sigma0[..., None], normal[..., None], hk,
                        z0[..., None], dtk)  # (M, 4, 1) each
    bp = (w[..., None] - np.concatenate(nodes[:4], axis=2)).reshape(w.shape[0], 1, 16)
    # rho at every breakpoint: friction of every leg (M, 4, 16) summed over the legs
    f_at = stick_friction(nodes, w[..., None] - bp)
    rho = bp[:, 0] - vn[:, None] - g[:, None] * (f_at.sum(axis=1) - cond.load[:, None])
    bp = bp[:, 0]
    neg = rho < 0.0
    b_lo = np.where(neg, bp, -np.inf).max(axis=1)
    b_hi = np.where(neg, np.inf, bp).min(axis=1)
    r_lo = np.where(bp == b_lo[:, None], rho, -np.inf).max(axis=1)
    r_hi = np.where(bp == b_hi[:, None], rho, np.inf).min(axis=1)
    lo_ok, hi_ok = np.isfinite(b_lo), np.isfinite(b_hi)
    both = lo_ok & hi_ok
    # beyond the outermost breakpoint every leg is saturated: slope 1
    b_lo, r_lo = np.where(lo_ok, b_lo, b_hi), np.where(lo_ok, r_lo, r_hi)
    b_hi, r_hi = np.where(hi_ok, b_hi, b_lo), np.where(hi_ok, r_hi, r_lo)
    v = b_lo - r_lo * np.where(both, (b_hi - b_lo) / np.where(both, r_hi - r_lo, 1.0), 1.0)
    s = w - v[:, None]
    fric = stick_friction(nodes, s[..., None])[..., 0]
    if law.n_states:
        zc = mu_c / sigma0
        z_new = np.clip(z0 + dt * (s - h * fric), -zc, zc)
        z_new = np.where(normal > 0.0, z_new, 0.0)
    else:
        z_new = z0
    return v, fric, z_new




def run(
    tables: MotorTables,
    state: MotorState,
    volts: np.ndarray | Ramp,
    cond: Conditions,
    rate: np.ndarray | None = None,
    record_every: int = 0,
    fields: tuple[str, ...] = (),
):
    """S = len(volts) - 1 steps through electrode voltages (S + 1, M, 8), or (S + 1, 1, 8)
    shared by all motors, [V] at the step boundaries, or a :class:`~.kernel.Ramp` (its
    voltages spelled out) (see :mod:`piezo_env.physics.backends`)."""
    if isinstance(volts, Ramp):
        volts = volts.voltages()
    n1, m = volts.shape[0], state.rod_x.shape[0]
    if volts.ndim != 3 or volts.shape[1] not in (1, m) or volts.shape[2] != 8:
        raise ValueError(f"volts must have shape (S + 1, {m}, 8) for the state's {m} motors, "
                         f"or (S + 1, 1, 8) shared by all, got {volts.shape}")
    if volts.shape[1] != m:  # one drive for all: the same values in every motor's row
        volts = np.broadcast_to(volts, (n1, m) + volts.shape[2:])
    if n1 < 2:
        raise ValueError(f"volts must hold at least two step boundaries, got {n1}")
    if (n1 - 1) * m >= BLAS_SWITCH_WORK:
        with one_blas_thread((n1 - 1) * m):
            return _run(tables, state, volts, cond, rate, record_every, fields)
    return _run(tables, state, volts, cond, rate, record_every, fields)


def _run(tables, state, volts, cond, rate, record_every, fields):
    dt = tables.dt if rate is None else tables.dts[rate]
    energy = 0.0
    out = None
    if not record_every:  # the env's case: a control period or a drive cycle
        for k in range(1, volts.shape[0]):  # the time loop; motors are batched in step
            state, out = step(tables, state, volts[k - 1], volts[k], cond, rate)
            energy = energy + out.electrical_power * dt
        return RunResult(state, out, energy, {})
    names = fields or StepOutputs._fields
    rec: dict[str, list] = {k: [] for k in names}
    for k in range(1, volts.shape[0]):
        state, out = step(tables, state, volts[k - 1], volts[k], cond, rate)
        energy = energy + out.electrical_power * dt
        if k % record_every == 0:
            for name in names:
                rec[name].append(getattr(out, name))
    records = {k: np.stack(v) for k, v in rec.items() if v}
    return RunResult(state, out, energy, records)
