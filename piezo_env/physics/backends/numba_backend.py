"""The numba backend: the numpy backend's arithmetic, compiled.

``run`` is one compiled call over all S steps: motors run in parallel (``prange``, no
reduction across motors, so results do not depend on the thread count or the batch size),
each motor's steps in a loop whose state stays in registers and small local arrays. The
step is the reference's (:mod:`.numpy_backend`, physics in :mod:`piezo_env.physics.kernel`):
the fused leg maps W and E, the sorted-prefix normal-load sharing, the exact saturated solve
of piecewise-linear friction laws, the safeguarded Newton of smooth ones, the rod, charges,
currents and powers; results agree with it to rounding (~1e-13 relative after 10^4 steps).

Friction laws are not compiled into the kernel: each law's scalar form
(:mod:`piezo_env.physics.friction`, ``compiled_eval`` / ``compiled_band``) is compiled once
as a C callback and called through its address, so a law added to ``friction.py`` works
here unchanged and the on-disk cache of the kernel never goes stale with the laws.

The wrapper is thin (the single env calls ``run`` with one motor and two steps): the
tables' arrays are prepared once per :class:`~piezo_env.physics.kernel.MotorTables`, and
each call allocates only its outputs. Batches under :data:`PARALLEL_MIN_MOTORS` motors run
on the calling thread. Every kernel is compiled with ``cache=True``: the first use in a
fresh environment compiles for some seconds (the serial and the parallel kernel ~10 s
each), later processes load the machine code from ``__pycache__`` (``NUMBA_CACHE_DIR``
moves it). Inputs of another dtype, layout or writability (a read-only or strided view)
compile one more specialisation: ``run`` makes volts contiguous, the rest is taken as is.
"""

from __future__ import annotations

import os
import threading

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..kernel import (
    N_ELECTRODES,
    N_LEGS,
    NEWTON_ITERATIONS,
    NEWTON_MARGIN,
    Conditions,
    MotorState,
    MotorTables,
    StepOutputs,
)
from . import RunResult

__all__ = ["step", "run", "PARALLEL_MIN_MOTORS"]

PARALLEL_MIN_MOTORS = 16
"""Batches of at least this many motors run in parallel; smaller ones skip the thread
pool's start-up cost (the arithmetic is the same either way)."""

_PARALLEL_LOCK = threading.Lock()
# numba's 'workqueue' threading layer aborts the process when two Python threads enter
# parallel code at once: parallel runs from several threads take turns
_PARALLEL = {"used": False, "ok": True}


def _after_fork_in_child():
    # GNU OpenMP (numba's 'omp' layer) cannot run parallel code in a child forked after
    # the parent did: such a child runs every batch on the serial kernel (same results)
    if _PARALLEL["used"]:
        _PARALLEL["ok"] = False


os.register_at_fork(after_in_child=_after_fork_in_child)

_FIELDS = StepOutputs._fields
_FIELD_INDEX = {k: i for i, k in enumerate(_FIELDS)}
_FIELD_SIZE = {"rod_x": 1, "rod_v": 1, "tip": 2 * N_LEGS, "tip_velocity": N_LEGS,
               "normal": N_LEGS, "friction": N_LEGS, "slip": N_LEGS, "charge": N_ELECTRODES,
               "current": N_ELECTRODES, "electrical_power": 1, "mechanical_power": 1,
               "friction_power": 1, "damping_power": 1}
_FIELD_SHAPE = {k: (() if n == 1 else (N_LEGS, 2) if k == "tip" else (n,))
                for k, n in _FIELD_SIZE.items()}
# the per-motor output vector of one step, fields side by side in StepOutputs order
_FIELD_AT = {}
_at = 0
for _k in _FIELDS:
    _FIELD_AT[_k] = _at
    _at += _FIELD_SIZE[_k]
N_OUT = _at
del _at, _k
_NO_RECORD = np.full((len(_FIELDS), 3), -1, np.int64)

_EVAL_SIG = types.void(types.float64, types.float64, types.float64,
                       types.CPointer(types.float64), types.CPointer(types.float64))
_BAND_SIG = types.void(types.CPointer(types.float64), types.CPointer(types.float64))


# --- calls through a law's C callback ---------------------------------------------------
@intrinsic
def _call_eval(typingctx, fn, v, z, dt, p, out):
    """fn(v, z, dt, p, out) for the address fn of a ``compiled_eval`` callback; p and out
    are the addresses of float64 buffers."""
    sig = types.void(fn, v, z, dt, p, out)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [dbl, dbl, dbl, dbl.as_pointer(),
                                               dbl.as_pointer()])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [args[1], args[2], args[3],
                         builder.inttoptr(args[4], dbl.as_pointer()),
                         builder.inttoptr(args[5], dbl.as_pointer())])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_band(typingctx, fn, p, out):
    """fn(p, out) for the address fn of a ``compiled_band`` callback."""
    sig = types.void(fn, p, out)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [dbl.as_pointer(), dbl.as_pointer()])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], dbl.as_pointer()),
                         builder.inttoptr(args[2], dbl.as_pointer())])
        return context.get_dummy_value()

    return sig, codegen


_LAW_CALLBACKS: dict[type, tuple[object, object]] = {}


def _law_callbacks(law) -> tuple[int, int]:
    """Addresses of the law's compiled (eval, band) callbacks (band 0 for smooth laws)."""
    cls = type(law)
    cbs = _LAW_CALLBACKS.get(cls)
    if cbs is None:
        ev = nb.cfunc(_EVAL_SIG, cache=True)(cls.compiled_eval)
        band = nb.cfunc(_BAND_SIG, cache=True)(cls.compiled_band) if law.piecewise_linear \
            else None
        cbs = _LAW_CALLBACKS[cls] = (ev, band)  # kept alive: the kernel holds raw addresses
    ev, band = cbs
    return ev.address, (0 if band is None else band.address)


# --- the per-motor kernel ---------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _sort8(bp, d, bs, ds):
    """bs, ds = bp, d sorted by bp (stable insertion sort; ties keep their order)."""
    for i in range(8):
        b = bp[i]
        x = d[i]
        j = i
        while j > 0 and bs[j - 1] > b:
            bs[j] = bs[j - 1]
            ds[j] = ds[j - 1]
            j -= 1
        bs[j] = b
        ds[j] = x


@nb.njit(cache=True, inline="always")
def _take(buf, at, n):
    return buf[at:at + n]


@nb.njit(cache=True, inline="always")
def _scratch_size(r2, ny, n_p, n_out):
    # q, f, y; z, vs, a_free, ..., half (12 per leg); charges; p and law outputs; xin;
    # six per-breakpoint arrays; the step's outputs
    return (N_LEGS * (r2 + 2 + ny + 12) + N_ELECTRODES + (3 + n_p) + 3 + (r2 + 6)
            + 6 * 2 * N_LEGS + n_out)


@nb.njit(cache=True)
def _motor(i, W, E, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
           legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
           o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
           o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every):
    """Motor i through all steps; writes its final state, last outputs and energy.

    tf: the tables' floats [cap (2x2), Newton margin, damping (r), dts (G), contact step
    stiffness (G), transverse step mobility (G), law constants]; ti: the ints [eval
    callback, band callback, piecewise linear, Newton iterations, r, G]."""
    law_eval = ti[0]
    law_band = ti[1]
    piecewise = ti[2] != 0
    n_newton = ti[3]
    r = ti[4]
    n_g = ti[5]
    r2 = 2 * r
    cap = tf[0:4].reshape((2, 2))
    margin = tf[4]
    damping = tf[5:5 + r]
    at_steps = 5 + r
    law_p = tf[at_steps + 3 * n_g:]
    n_out = N_OUT
    ny = W.shape[2]  # 2r + 5: [q, q', a, y, y', motional charge (2)]
    n_steps = volts.shape[0] - 1
    m = rod_x.shape[0]
    n_rec = rec_off.shape[0]
    g_rate = rate[i]
    dt = tf[at_steps + g_rate]
    kc = tf[at_steps + n_g + g_rate]
    h = tf[at_steps + 2 * n_g + g_rate]
    Wg = W[g_rate]
    Eg = E[g_rate]
    a_i = act[i, 0, 0]
    m_i = mass[i]
    load_i = load[i]
    pre_k = preload[i] / kc
    gg = (0.5 * dt) / m_i
    # local state and scratch: views of one buffer (one allocation per motor)
    buf = np.empty(_scratch_size(r2, ny, law_p.shape[0], n_out))
    at = 0
    q = _take(buf, at, N_LEGS * r2).reshape((N_LEGS, r2))
    at += N_LEGS * r2
    for l in range(N_LEGS):
        for j in range(r2):
            q[l, j] = legs[i, l, j]
    x = rod_x[i]
    v = rod_v[i]
    z = _take(buf, at, N_LEGS)
    at += N_LEGS
    vs = _take(buf, at, N_LEGS)
    at += N_LEGS
    f = _take(buf, at, N_LEGS * 2).reshape((N_LEGS, 2))
    at += N_LEGS * 2
    for l in range(N_LEGS):
        z[l] = fz[i, l]
        vs[l] = slip[i, l]
        f[l, 0] = forces[i, l, 0]
        f[l, 1] = forces[i, l, 1]
    chg = _take(buf, at, N_ELECTRODES)
    at += N_ELECTRODES
    for e in range(N_ELECTRODES):
        chg[e] = charge[i, e]
    pd = pdamp[i]
    # the law's per-motor parameters [slope, mu_max, scale, *constants] and its outputs
    p = _take(buf, at, 3 + law_p.shape[0])
    at += 3 + law_p.shape[0]
    p[0] = slope[i, 0]
    p[1] = mu_max[i, 0]
    p[2] = scale[i, 0]
    for j in range(law_p.shape[0]):
        p[3 + j] = law_p[j]
    lo = _take(buf, at, 3)
    at += 3
    p_addr = p.ctypes.data
    lo_addr = lo.ctypes.data
    kb = 0.0
    mub = 0.0
    if piecewise:
        _call_band(law_band, p_addr, lo_addr)
        kb = lo[0]
        mub = lo[1]
    # scratch
    xin = _take(buf, at, r2 + 6)
    at += r2 + 6
    y = _take(buf, at, N_LEGS * ny).reshape((N_LEGS, ny))
    at += N_LEGS * ny
    a_free = _take(buf, at, N_LEGS)
    at += N_LEGS
    w = _take(buf, at, N_LEGS)
    at += N_LEGS
    srt = _take(buf, at, N_LEGS)
    at += N_LEGS
    normal = _take(buf, at, N_LEGS)
    at += N_LEGS
    fric = _take(buf, at, N_LEGS)
    at += N_LEGS
    alpha = _take(buf, at, N_LEGS)
    at += N_LEGS
    gamma = _take(buf, at, N_LEGS)
    at += N_LEGS
    vs_lin = _take(buf, at, N_LEGS)
    at += N_LEGS
    fmax = _take(buf, at, N_LEGS)
    at += N_LEGS
    half = _take(buf, at, N_LEGS)
    at += N_LEGS
    bp = _take(buf, at, 2 * N_LEGS)
    at += 2 * N_LEGS
    dsl = _take(buf, at, 2 * N_LEGS)
    at += 2 * N_LEGS
    bs = _take(buf, at, 2 * N_LEGS)
    at += 2 * N_LEGS
    ds = _take(buf, at, 2 * N_LEGS)
    at += 2 * N_LEGS
    sl = _take(buf, at, 2 * N_LEGS)
    at += 2 * N_LEGS
    rr = _take(buf, at, 2 * N_LEGS)
    at += 2 * N_LEGS
    out = _take(buf, at, n_out)
    at += n_out
    e_acc = 0.0
    t_rec = 0
    for k in range(1, n_steps + 1):
        v0 = volts[k - 1, i]
        v1 = volts[k, i]
        # legs: y = [q, q', V0, V1, F0] @ W
        for l in range(N_LEGS):
            for j in range(r2):
                xin[j] = q[l, j]
            xin[r2] = v0[2 * l] * a_i
            xin[r2 + 1] = v0[2 * l + 1] * a_i
            xin[r2 + 2] = v1[2 * l] * a_i
            xin[r2 + 3] = v1[2 * l + 1] * a_i
            xin[r2 + 4] = f[l, 0]
            xin[r2 + 5] = f[l, 1]
            for c in range(ny):
                y[l, c] = xin[0] * Wg[0, c]
            for j in range(1, r2 + 6):
                xj = xin[j]
                for c in range(ny):
                    y[l, c] += xj * Wg[j, c]
            a_free[l] = y[l, r2]
            w[l] = y[l, r2 + 2]
        # normal load sharing: sorted-prefix rule
        for l in range(N_LEGS):
            b = a_free[l]
            j = l
            while j > 0 and srt[j - 1] < b:
                srt[j] = srt[j - 1]
                j -= 1
            srt[j] = b
        cum = 0.0
        count = 0
        for j in range(N_LEGS):
            cum += srt[j]
            if srt[j] > (cum - pre_k) * (1.0 / (j + 1)):
                count += 1
        jz = max(count - 1, 0)  # z_rod = zc[max(count - 1, 0)]
        cum = 0.0
        for j in range(jz + 1):
            cum += srt[j]
        z_rod = (cum - pre_k) * (1.0 / (jz + 1))
        for l in range(N_LEGS):
            normal[l] = max(a_free[l] - z_rod, 0.0) * kc
        # friction, implicit in the end-of-step slip; the rod's known half in v_half
        sf = f[0, 1]
        for l in range(1, N_LEGS):
            sf += f[l, 1]
        v_half = v - gg * (sf + load_i)
        if piecewise:
            # exact saturated solve: rho(v) piecewise linear, increasing
            for l in range(N_LEGS):
                fmax[l] = normal[l] * mub
                half[l] = (mub / kb) * (1.0 + (h * kb) * normal[l])
                dd = fmax[l] / half[l]
                dd *= gg
                bp[l] = w[l] - half[l]
                bp[N_LEGS + l] = w[l] + half[l]
                dsl[l] = dd
                dsl[N_LEGS + l] = -dd
            _sort8(bp, dsl, bs, ds)
            cum = 0.0
            for j in range(2 * N_LEGS):
                cum += ds[j]
                sl[j] = cum + 1.0
            sfm = fmax[0]
            for l in range(1, N_LEGS):
                sfm += fmax[l]
            r0 = bs[0] - v_half - gg * (sfm - load_i)
            rr[0] = r0
            cum = 0.0
            for j in range(1, 2 * N_LEGS):
                cum += sl[j - 1] * (bs[j] - bs[j - 1])
                rr[j] = cum + r0
            jn = 0
            for j in range(2 * N_LEGS):
                if rr[j] < 0.0:
                    jn += 1
            jl = max(jn - 1, 0)
            s_lo = sl[jl] if jn > 0 else 1.0
            v_new = bs[jl] - rr[jl] / s_lo
            for l in range(N_LEGS):
                u = (w[l] - v_new) / half[l]
                fric[l] = fmax[l] * min(max(u, -1.0), 1.0)
                vs_lin[l] = w[l] - h * fric[l] - v_new
        else:
            # safeguarded Newton on the law's linearisation (Sherman-Morrison over legs)
            v_new = v
            for _ in range(n_newton):
                sa = 0.0
                sg = 0.0
                for l in range(N_LEGS):
                    _call_eval(law_eval, vs[l], z[l], dt, p_addr, lo_addr)
                    mu = lo[0]
                    dmu = lo[1]
                    c = normal[l] * dmu
                    den = 1.0 + c * h
                    alpha[l] = (normal[l] * (mu - dmu * vs[l]) + c * w[l]) / den
                    gamma[l] = c / den
                    sa += alpha[l]
                    sg += gamma[l]
                v_new = (v_half + gg * (sa - load_i)) / (1.0 + gg * sg)
                for l in range(N_LEGS):
                    free = w[l] - v_new
                    fric[l] = alpha[l] - gamma[l] * v_new
                    s = w[l] - h * fric[l] - v_new
                    vs_lin[l] = s
                    vs[l] = min(max(s, min(free, 0.0) - margin), max(free, 0.0) + margin)
            for l in range(N_LEGS):
                _call_eval(law_eval, vs_lin[l], z[l], dt, p_addr, lo_addr)
                z[l] = lo[2]
        # legs take the end-of-step contact forces
        for l in range(N_LEGS):
            f[l, 0] = -normal[l]
            f[l, 1] = -fric[l]
            for c in range(ny):
                y[l, c] += f[l, 0] * Eg[0, c] + f[l, 1] * Eg[1, c]
            for j in range(r2):
                q[l, j] = y[l, j]
            vs[l] = vs_lin[l]
        x = x + 0.5 * dt * (v + v_new)
        v = v_new
        # outputs of the step
        out[0] = x
        out[1] = v
        fp = 0.0
        pe = 0.0
        pde = 0.0
        for l in range(N_LEGS):
            out[2 + 2 * l] = y[l, r2]
            out[3 + 2 * l] = y[l, r2 + 1]
            out[10 + l] = y[l, r2 + 2]
            out[14 + l] = normal[l]
            out[18 + l] = fric[l]
            out[22 + l] = vs_lin[l]
            fp += fric[l] * vs_lin[l]
            for e in range(2):
                ee = 2 * l + e
                qn = (v1[2 * l] * cap[0, e] + v1[2 * l + 1] * cap[1, e]) + a_i * y[l, r2 + 3 + e]
                cur = (qn - chg[ee]) / dt
                chg[ee] = qn
                out[26 + ee] = qn
                out[34 + ee] = cur
                pe += (v0[ee] + v1[ee]) * cur
            for j in range(r):
                qd = y[l, r + j]
                pde += qd * qd * damping[j]
        pe *= 0.5
        out[42] = pe
        out[43] = load_i * v
        out[44] = fp
        out[45] = 0.5 * (pd + pde)
        pd = pde
        e_acc = e_acc + pe * dt
        if rec_every > 0 and k % rec_every == 0:
            for fi in range(n_rec):
                off = rec_off[fi, 0]
                if off >= 0:
                    at = rec_off[fi, 1]
                    n = rec_off[fi, 2]
                    base = off + (t_rec * m + i) * n
                    for j in range(n):
                        rec[base + j] = out[at + j]
            t_rec += 1
    # final state and last outputs
    for l in range(N_LEGS):
        for j in range(r2):
            o_legs[i, l, j] = q[l, j]
        o_slip[i, l] = vs[l]
        o_forces[i, l, 0] = f[l, 0]
        o_forces[i, l, 1] = f[l, 1]
        if not piecewise:
            o_fz[i, l] = z[l]
    for e in range(N_ELECTRODES):
        o_charge[i, e] = chg[e]
    o_x[i] = x
    o_v[i] = v
    o_pdamp[i] = pd
    for l in range(N_LEGS):
        o_tip[i, l, 0] = out[2 + 2 * l]
        o_tip[i, l, 1] = out[3 + 2 * l]
        o_leg[0, i, l] = out[10 + l]
        o_leg[1, i, l] = out[14 + l]
        o_leg[2, i, l] = out[18 + l]
    for e in range(N_ELECTRODES):
        o_cur[i, e] = out[34 + e]
    for j in range(4):
        o_pow[j, i] = out[42 + j]
    energy[i] = e_acc


@nb.njit(cache=True)
def _check(volts, rate, n_rates, load, preload, mass, slope, mu_max, scale, act, legs):
    m = legs.shape[0]
    if volts.ndim != 3 or volts.shape[1] != m or volts.shape[2] != N_ELECTRODES:
        raise ValueError("volts must have shape (S + 1, M, 8) for the state's M motors")
    if rate.shape[0] != m or load.shape[0] != m or preload.shape[0] != m \
            or mass.shape[0] != m or slope.shape[0] != m or mu_max.shape[0] != m \
            or scale.shape[0] != m or act.shape[0] != m:
        raise ValueError("rate and every condition must have one entry per motor")
    for i in range(m):
        if rate[i] < 0 or rate[i] >= n_rates:
            raise IndexError("rate indexes beyond the tables' physics steps")


@nb.njit(cache=True)
def _run_serial(W, E, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
                legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
                o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every):
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs)
    for i in range(rod_x.shape[0]):
        _motor(i, W, E, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
               legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
               o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
               o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every)


@nb.njit(cache=True, parallel=True)
def _run_parallel(W, E, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
                  legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                  o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
                  o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every):
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs)
    for i in nb.prange(rod_x.shape[0]):  # motors are independent: no reduction across them
        _motor(i, W, E, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
               legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
               o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
               o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every)


# --- the Python side --------------------------------------------------------------------
class _Prepared:
    """The tables' arrays as the kernel takes them (one per tables, made once)."""

    __slots__ = ("W", "E", "tf", "ti", "piecewise", "r2", "zero_rates")

    def __init__(self, tables: MotorTables):
        c = np.ascontiguousarray
        self.W = c(tables.W, dtype=float)
        self.E = c(tables.E, dtype=float)
        law = tables.law
        law_eval, law_band = _law_callbacks(law)
        self.piecewise = bool(law.piecewise_linear)
        self.tf = np.concatenate([
            np.asarray(tables.cap, float).reshape(4), [NEWTON_MARGIN],
            np.asarray(tables.damping, float).reshape(tables.r), tables.dts,
            tables.contact_step_stiffness, tables.transverse_step_mobility,
            np.asarray(law.constants(), dtype=float).reshape(-1)])
        self.ti = np.array([law_eval, law_band, self.piecewise, NEWTON_ITERATIONS, tables.r,
                            tables.dts.size], np.int64)
        self.r2 = 2 * tables.r
        self.zero_rates: dict[int, np.ndarray] = {}


_TOKEN = object()  # a tables' prepared arrays belong to this process (never pickled along)


def _prepared(tables: MotorTables) -> _Prepared:
    prep = tables.__dict__.get("_numba_prepared")
    if prep is None or prep[0] is not _TOKEN:
        prep = (_TOKEN, _Prepared(tables))
        tables._numba_prepared = prep
    return prep[1]


def _record_layout(names, n_rec: int, m: int):
    offs = np.full((len(_FIELDS), 3), -1, np.int64)
    at = 0
    for fi, name in enumerate(_FIELDS):
        offs[fi, 1] = _FIELD_AT[name]
        offs[fi, 2] = _FIELD_SIZE[name]
        if name in names:
            offs[fi, 0] = at
            at += n_rec * m * _FIELD_SIZE[name]
    return offs, at


def run(
    tables: MotorTables,
    state: MotorState,
    volts: np.ndarray,
    cond: Conditions,
    rate: np.ndarray | None = None,
    record_every: int = 0,
    fields: tuple[str, ...] = (),
):
    """S = len(volts) - 1 steps through electrode voltages (S + 1, M, 8) [V] at the step
    boundaries (see :mod:`piezo_env.physics.backends`), in one compiled call."""
    pr = _prepared(tables)
    m = state.rod_x.shape[0]
    volts = np.ascontiguousarray(volts, dtype=np.float64)
    if rate is None:
        rates = pr.zero_rates.get(m)
        if rates is None:
            rates = pr.zero_rates[m] = np.zeros(m, np.int64)
    else:
        rates = np.asarray(rate, dtype=np.int64)
    n_steps = volts.shape[0] - 1
    if n_steps <= 0:
        return RunResult(state, None, np.zeros(m), {})
    if record_every:
        names = fields or _FIELDS
        bad = set(names) - set(_FIELDS)
        if bad:
            raise AttributeError(f"StepOutputs has no fields {sorted(bad)}")
        n_rec = n_steps // int(record_every) if n_steps > 0 else 0
        rec_off, size = _record_layout(names, n_rec, m)
        rec = np.empty(size)
    else:
        names, n_rec, rec_off, rec = (), 0, _NO_RECORD, _EMPTY
    e = np.empty
    f = cond.friction
    legs = e((m, N_LEGS, pr.r2))
    x = e(m)
    v = e(m)
    fz = state.friction_z if pr.piecewise else e((m, N_LEGS))
    slip = e((m, N_LEGS))
    charge = e((m, N_ELECTRODES))
    forces = e((m, N_LEGS, 2))
    pdamp = e(m)
    tip = e((m, N_LEGS, 2))
    current = e((m, N_ELECTRODES))
    per_leg = e((3, m, N_LEGS))  # tip velocity, normal, friction
    power = e((4, m))  # electrical, mechanical, friction, damping
    energy = e(m)
    args = (pr.W, pr.E, pr.tf, pr.ti, volts, rates, cond.load, cond.preload, cond.mass,
            f.slope, f.mu_max, f.scale, cond.actuation, state.legs, state.rod_x, state.rod_v,
            state.friction_z, state.slip, state.charge, state.forces, state.damping_power,
            legs, x, v, fz, slip, charge, forces, pdamp, tip, current, per_leg, power, energy,
            rec, rec_off, int(record_every))
    if m < PARALLEL_MIN_MOTORS or not _PARALLEL["ok"]:
        _run_serial(*args)
    else:
        with _PARALLEL_LOCK:
            _PARALLEL["used"] = True
            _run_parallel(*args)
    new_state = MotorState(legs, x, v, fz, slip, charge, forces, pdamp)
    last = StepOutputs(x, v, tip, per_leg[0], per_leg[1], per_leg[2], slip, charge, current,
                       power[0], power[1], power[2], power[3])
    records = {}
    if n_rec:
        for name in names:  # in the order asked for, as the numpy backend
            off = rec_off[_FIELD_INDEX[name], 0]
            n = _FIELD_SIZE[name]
            records[name] = rec[off:off + n_rec * m * n].reshape(
                (n_rec, m) + _FIELD_SHAPE[name])
    return RunResult(new_state, last, energy, records)


_EMPTY = np.empty(0)


def step(
    tables: MotorTables,
    state: MotorState,
    v0: np.ndarray,
    v1: np.ndarray,
    cond: Conditions,
    rate: np.ndarray | None = None,
) -> tuple[MotorState, StepOutputs]:
    """Advance M motors by one physics step (see :func:`.numpy_backend.step`)."""
    m = state.rod_x.shape[0]
    volts = np.empty((2, m, N_ELECTRODES))
    volts[0] = v0
    volts[1] = v1
    res = run(tables, state, volts, cond, rate)
    return res.state, res.last
