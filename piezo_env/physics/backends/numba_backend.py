"""The numba backend: the numpy backend's arithmetic, compiled.

``run`` is one compiled call over all S steps: motors run in parallel (``prange``, no
reduction across motors, so results do not depend on the thread count or the batch size),
each motor's steps in a loop whose state stays in registers and small local arrays. The
step is the reference's (:mod:`.numpy_backend`, physics in :mod:`piezo_env.physics.kernel`):
the fused leg maps W and E (the four legs at once as 4-wide vectors, over W's non-zero
entries only: the same sums), the sorted-prefix normal-load sharing, the exact saturated solve
of piecewise-linear friction laws, the safeguarded Newton of smooth ones, the rod, charges,
currents and powers; results agree with it to rounding (~1e-13 relative after 10^4 steps).

Friction laws are not compiled into the kernel: each law's scalar form
(:mod:`piezo_env.physics.friction`, ``compiled_eval`` / ``compiled_band``) is compiled once
as a C callback and called through its address, so a law added to ``friction.py`` works
here unchanged and the on-disk cache of the kernel never goes stale with the laws.

The wrapper is thin (the single env calls ``run`` with one motor and two steps): the
tables' arrays are prepared once per :class:`~piezo_env.physics.kernel.MotorTables`, and
each call allocates only its outputs (and, on numba's threads, one scratch buffer per
thread; serial runs reuse the tables' own). Runs of fewer than
:data:`PARALLEL_MIN_MOTORS` motors or :data:`PARALLEL_MIN_WORK` motor-steps
(:data:`PARALLEL_MIN_WORK_IDLE` while the machine's other processes leave a core idle)
run on the calling thread; larger ones on numba's threads, which take chunks of motors from a shared
counter (a thread slowed by other work on its core takes fewer). Every kernel is compiled
with ``cache=True``: the first use in a fresh environment compiles for some seconds (the
serial and the parallel kernel ~10 s each), later processes load the machine code from
``__pycache__`` (``NUMBA_CACHE_DIR`` moves it). Inputs of another dtype, layout or
writability (a read-only or strided view) compile one more specialisation: ``run`` makes
volts contiguous, the rest is taken as is.
"""

from __future__ import annotations

import os
import threading

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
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
from . import RunResult, cpu_idle

__all__ = ["step", "run", "PARALLEL_MIN_MOTORS", "PARALLEL_MIN_WORK", "PARALLEL_MIN_WORK_IDLE"]

PARALLEL_MIN_MOTORS = 16
"""Batches of at least this many motors run in parallel; smaller ones skip the thread
pool's start-up cost (the arithmetic is the same either way)."""

PARALLEL_MIN_WORK = 16384
"""Runs of fewer motor-steps (motors x steps) than this run on the calling thread (~5 ms of
work): waking the thread pool costs more than it saves there, up to a scheduler time slice
(milliseconds) when another process holds the other core. An env step of N motors is 2
physics steps: serial up to N = 8191."""

PARALLEL_MIN_WORK_IDLE = 2048
"""The threshold instead of :data:`PARALLEL_MIN_WORK` while the other processes on the
machine leave at least one core idle (see :func:`.cpu_idle.cores_idle`): then the pool's threads
find free cores and N = 1024 env steps already gain about 1.4 x from two threads."""


PARALLEL_CHUNK = 16
"""Motors a thread takes from the shared counter at a time (fewer on small batches)."""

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



# --- the modal map, the four legs side by side ------------------------------------------
# The leg maps run on (4,)-vectors of the four legs: X (n_in, 4) holds the map's inputs
# [q, q', V0, V1, F0] row by row, Y (ny, 4) its outputs. Each column of W is summed over
# its non-zero rows in ascending order: the dense product's sums term for term (the
# skipped terms are exact zeros). The vector arithmetic is written as LLVM vector IR
# (numba does not vectorise four-wide straight-line code); mul and add stay separate
# (no FMA): results equal the scalar code's bit for bit.
_VEC4 = ir.VectorType(ir.DoubleType(), 4)
_I64 = ir.IntType(64)


def _splat4(builder, x):
    v = builder.insert_element(ir.Constant(_VEC4, ir.Undefined), x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(v, ir.Constant(_VEC4, ir.Undefined),
                                  ir.Constant(ir.VectorType(ir.IntType(32), 4), [0] * 4))


@intrinsic
def _map_legs(typingctx, y, x, terms, ptr, ny):
    """Y[c] = sum of X[j] * w over the terms (j, w) of column c, in order, for c < ny.

    y, x: addresses of Y (ny, 4) and X (n_in, 4); terms: address of the flat (row as
    int64, value as float64) pairs; ptr: address of ny + 1 int64 pair indices (column c
    has the pairs ptr[c] <= t < ptr[c + 1])."""
    sig = types.void(y, x, terms, ptr, ny)

    def codegen(context, builder, signature, args):
        yp = builder.inttoptr(args[0], _VEC4.as_pointer())
        xp = builder.inttoptr(args[1], _VEC4.as_pointer())
        ti = builder.inttoptr(args[2], _I64.as_pointer())
        tv = builder.inttoptr(args[2], ir.DoubleType().as_pointer())
        pp = builder.inttoptr(args[3], _I64.as_pointer())
        acc = cgutils.alloca_once(builder, _VEC4)
        one = ir.Constant(_I64, 1)
        with cgutils.for_range(builder, args[4]) as col:
            c = col.index
            t0 = builder.load(builder.gep(pp, [c]))
            t1 = builder.load(builder.gep(pp, [builder.add(c, one)]))
            builder.store(ir.Constant(_VEC4, [0.0] * 4), acc)
            with cgutils.for_range_slice(builder, t0, t1, one) as (t, _):
                tt = builder.shl(t, one)
                j = builder.load(builder.gep(ti, [tt]))
                w = _splat4(builder, builder.load(builder.gep(tv, [builder.add(tt, one)])))
                xj = builder.load(builder.gep(xp, [j]), align=8)
                builder.store(builder.fadd(builder.load(acc), builder.fmul(xj, w)), acc)
            builder.store(builder.load(acc), builder.gep(yp, [c]), align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _add_forces(typingctx, y, f, e, ny):
    """Y[c] += F[0] * E[0, c] + F[1] * E[1, c] for c < ny: the legs' response to their
    end-of-step forces F (2, 4); y, f, e: addresses of Y (ny, 4), F and E (2, ny)."""
    sig = types.void(y, f, e, ny)

    def codegen(context, builder, signature, args):
        yp = builder.inttoptr(args[0], _VEC4.as_pointer())
        fp = builder.inttoptr(args[1], _VEC4.as_pointer())
        ep = builder.inttoptr(args[2], ir.DoubleType().as_pointer())
        f0 = builder.load(fp, align=8)
        f1 = builder.load(builder.gep(fp, [ir.Constant(_I64, 1)]), align=8)
        with cgutils.for_range(builder, args[3]) as col:
            c = col.index
            e0 = _splat4(builder, builder.load(builder.gep(ep, [c])))
            e1 = _splat4(builder, builder.load(builder.gep(ep, [builder.add(c, args[3])])))
            yc = builder.gep(yp, [c])
            d = builder.fadd(builder.fmul(f0, e0), builder.fmul(f1, e1))
            builder.store(builder.fadd(builder.load(yc, align=8), d), yc, align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _fetch_add(typingctx, addr, n):
    """The int64 at addr, then addr += n (atomically): hands out chunks of motors."""
    sig = types.int64(addr, n)

    def codegen(context, builder, signature, args):
        p = builder.inttoptr(args[0], _I64.as_pointer())
        return builder.atomic_rmw("add", p, args[1], "monotonic")

    return sig, codegen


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
def _stick_f(nd, o, s):
    """f(s) of one contact from its nodes nd[o:o + 10] = (s1..s4, f1..f4, a_pl, a_el)
    (numpy_backend.stick_friction)."""
    if s <= nd[o]:
        return nd[o + 4]
    if s <= nd[o + 1]:
        return nd[o + 4] + nd[o + 8] * (s - nd[o])
    if s <= nd[o + 2]:
        return nd[o + 5] + nd[o + 9] * (s - nd[o + 1])
    if s <= nd[o + 3]:
        return nd[o + 6] + nd[o + 8] * (s - nd[o + 2])
    return nd[o + 7]


@nb.njit(cache=True, inline="always")
def _take(buf, at, n):
    return buf[at:at + n]


@nb.njit(cache=True, inline="always")
def _scratch_size(r2, ny, n_p, n_out):
    # q, f, y; z, vs, a_free, ..., half (12 per leg); charges; p and law outputs (4);
    # xin; six per-breakpoint arrays; the step's outputs
    return (N_LEGS * (r2 + 2 + ny + 12) + N_ELECTRODES + (3 + n_p) + 4 + (r2 + 6)
            + 6 * 2 * N_LEGS + n_out)


# _motor and the two kernels are compiled without numba's reference counting (_nrt=False):
# with it, every array argument costs an atomic increment and decrement per motor (~1.2 us
# per motor and call, more than two steps' arithmetic). So nothing in them allocates: the
# scratch comes from ``buf`` (run() allocates it, _buf_size long, one per thread).
@nb.njit(cache=True, _nrt=False)
def _motor(i, MT, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
           legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
           o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
           o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every, buf):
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
    MI = MT.view(np.int64)
    ny = MI[0]  # 2r + 5: [q, q', a, y, y', motional charge (2)]
    n_in = MI[1]  # 2r + 6: [q, q', V0 (2), V1 (2), F0 (2)]
    n_steps = volts.shape[0] - 1
    n_rec = rec_off.shape[0]
    # records are motor-major, (M, records, ...) per field: each motor writes its own
    # consecutive rows (time-major writes would land a page apart, one TLB miss each);
    # run() hands them out as (records, M, ...) views
    n_records = n_steps // rec_every if rec_every > 0 else 0
    g_rate = rate[i]
    dt = tf[at_steps + g_rate]
    kc = tf[at_steps + n_g + g_rate]
    h = tf[at_steps + 2 * n_g + g_rate]
    mt_at = MI[3 + g_rate]  # this rate's column pointers, then E, in the modal table
    mt_addr = MT.ctypes.data
    w_ptr = mt_addr + 8 * mt_at
    w_e = mt_addr + 8 * MI[mt_at + ny + 1]
    a_i = act[i, 0, 0]
    m_i = mass[i]
    load_i = load[i]
    pre_k = preload[i] / kc
    gg = (0.5 * dt) / m_i
    # local state and scratch: views of one buffer (the caller's, reused motor after motor)
    at = 0
    Xf = _take(buf, at, n_in * N_LEGS)  # the modal map's inputs X (n_in, 4) ...
    X = Xf.reshape((n_in, N_LEGS))
    q = X[:r2].T  # ... of which the legs' modal state q[l] = X[:2r, l]
    at += n_in * N_LEGS
    for l in range(N_LEGS):
        for j in range(r2):
            q[l, j] = legs[i, l, j]
    x = rod_x[i]
    v = rod_v[i]
    z = _take(buf, at, N_LEGS)
    at += N_LEGS
    vs = _take(buf, at, N_LEGS)
    at += N_LEGS
    f = X[r2 + 4:].T  # and the contact forces f[l] = X[2r + 4:, l]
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
    lo = _take(buf, at, 4)
    at += 4
    p_addr = p.ctypes.data
    lo_addr = lo.ctypes.data
    kb = 0.0
    mub = 0.0
    muc = -1.0
    s0b = -1.0
    if piecewise:
        # band: (slope, saturation), then the stick level and the elastic-plastic
        # stiffness (each left at -1 by laws without one; rigid contacts have none)
        lo[2] = -1.0
        lo[3] = -1.0
        _call_band(law_band, p_addr, lo_addr)
        kb = lo[0]
        mub = lo[1]
        muc = lo[2]
        s0b = lo[3]
    stick = muc >= 0.0
    stateful = stick and s0b >= 0.0
    zc = muc / s0b if stateful else 0.0
    ke = kb + s0b * dt
    # stick solve: the four nodes (s, f) of each leg, its two slopes, 16 breakpoints
    stk = _take(buf, buf.shape[0] - 14 * N_LEGS, 14 * N_LEGS)  # (the end of buf)
    # scratch
    Yf = _take(buf, at, N_LEGS * ny)
    Y = Yf.reshape((ny, N_LEGS))  # the map's outputs, legs side by side: y[l] = Y[:, l]
    y = Y.T
    x_addr = X.ctypes.data
    y_addr = Y.ctypes.data
    f_addr = x_addr + 8 * N_LEGS * (r2 + 4)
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
    iv = i if volts.shape[1] > 1 else 0  # (S + 1, 1, 8): one drive for every motor
    for k in range(1, n_steps + 1):
        v0 = volts[k - 1, iv]
        v1 = volts[k, iv]
        # legs: y = [q, q', V0, V1, F0] @ W (q and F0 are in X already)
        for l in range(N_LEGS):
            X[r2, l] = v0[2 * l] * a_i
            X[r2 + 1, l] = v0[2 * l + 1] * a_i
            X[r2 + 2, l] = v1[2 * l] * a_i
            X[r2 + 3, l] = v1[2 * l + 1] * a_i
        _map_legs(y_addr, x_addr, mt_addr, w_ptr, ny)
        for l in range(N_LEGS):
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
        if stick:
            # exact solve with a stick level (numpy_backend._solve_stick): each leg's f(s)
            # has four nodes, rho(v) is evaluated at the 16 breakpoints v = w - s_j
            for l in range(N_LEGS):
                nl = normal[l]
                hn = h * nl
                if stateful:
                    zl = z[l]
                    e_lo = (-zc - zl) / dt
                    e_hi = (zc - zl) / dt
                    if kb * e_hi + muc > mub:
                        a3 = (mub - s0b * zl) / ke
                        m3 = mub
                    else:
                        a3 = e_hi
                        m3 = kb * e_hi + muc
                    if kb * e_lo - muc < -mub:
                        a2 = (-mub - s0b * zl) / ke
                        m2 = -mub
                    else:
                        a2 = e_lo
                        m2 = kb * e_lo - muc
                    a_el = nl * ke / (1.0 + hn * ke)
                else:
                    a2 = 0.0
                    a3 = 0.0
                    m2 = -muc
                    m3 = muc
                    a_el = 1.0 / h
                a4 = max((mub - muc) / kb, a3)
                a1 = min((muc - mub) / kb, a2)
                o = 10 * l
                stk[o] = a1 - hn * mub
                stk[o + 1] = a2 + hn * m2
                stk[o + 2] = a3 + hn * m3
                stk[o + 3] = a4 + hn * mub
                stk[o + 4] = -nl * mub
                stk[o + 5] = nl * m2
                stk[o + 6] = nl * m3
                stk[o + 7] = nl * mub
                stk[o + 8] = nl * kb / (1.0 + hn * kb)
                stk[o + 9] = a_el
                for j in range(4):
                    stk[10 * N_LEGS + 4 * l + j] = w[l] - stk[o + j]
            b_lo = -np.inf
            r_lo = 0.0
            b_hi = np.inf
            r_hi = 0.0
            for jb in range(4 * N_LEGS):
                b = stk[10 * N_LEGS + jb]
                sf = 0.0
                for l in range(N_LEGS):
                    sf += _stick_f(stk, 10 * l, w[l] - b)
                rho = b - v_half - gg * (sf - load_i)
                if rho < 0.0:
                    if b > b_lo:
                        b_lo = b
                        r_lo = rho
                elif b < b_hi:
                    b_hi = b
                    r_hi = rho
            if b_lo == -np.inf:  # beyond the outermost breakpoints: slope 1
                v_new = b_hi - r_hi
            elif b_hi == np.inf:
                v_new = b_lo - r_lo
            else:
                v_new = b_lo - r_lo * ((b_hi - b_lo) / (r_hi - r_lo))
            for l in range(N_LEGS):
                sl_ = w[l] - v_new
                fric[l] = _stick_f(stk, 10 * l, sl_)
                if stateful:  # implicit Euler, clipped to the yield; released off contact
                    zt = z[l] + dt * (sl_ - h * fric[l])
                    z[l] = min(max(zt, -zc), zc) if normal[l] > 0.0 else 0.0
                vs_lin[l] = w[l] - h * fric[l] - v_new
        elif piecewise:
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
            vs[l] = vs_lin[l]
        _add_forces(y_addr, f_addr, w_e, ny)
        for j in range(N_LEGS * r2):
            Xf[j] = Yf[j]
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
                    base = off + (i * n_records + t_rec) * n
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
        if not piecewise or stateful:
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
    if volts.ndim != 3 or (volts.shape[1] != m and volts.shape[1] != 1) \
            or volts.shape[2] != N_ELECTRODES:
        raise ValueError("volts must have shape (S + 1, M, 8) for the state's M motors, or "
                         "(S + 1, 1, 8) shared by all")
    if rate.shape[0] != m or load.shape[0] != m or preload.shape[0] != m \
            or mass.shape[0] != m or slope.shape[0] != m or mu_max.shape[0] != m \
            or scale.shape[0] != m or act.shape[0] != m:
        raise ValueError("rate and every condition must have one entry per motor")
    for i in range(m):
        if rate[i] < 0 or rate[i] >= n_rates:
            raise IndexError("rate indexes beyond the tables' physics steps")


@nb.njit(cache=True)
def _buf_size(MT, tf, ti):
    # the kernel's scratch, with room for the law's constants (at most all of tf)
    r2 = 2 * ti[4]
    MI = MT.view(np.int64)
    # (+ the stick solve's 14 per leg at the end)
    return _scratch_size(r2, MI[0], tf.shape[0], N_OUT) + N_LEGS * (MI[1] - r2 + 14)


@nb.njit(cache=True, inline="always")
def _unpack(TB):
    """The modal table, tf and ti out of the tables' one packed array (_Prepared.tb)."""
    TI = TB.view(np.int64)
    return TB[TI[0]:TI[0] + TI[1]], TB[TI[2]:TI[2] + TI[3]], TI[TI[4]:TI[4] + TI[5]]


# The outputs come in four arrays (fewer arguments to pass; the Python side hands out
# views): sc (8, M) = rod x, rod v, damping power at the end, energy, then the electrical,
# mechanical, friction and damping powers; pl (4, M, 4) = tip velocity, normal, friction,
# slip; qc (2, M, 8) = charge, current; ft (2, M, 4, 2) = forces, tip.
@nb.njit(cache=True, _nrt=False)
def _run_serial(TB, volts, rate, load, preload, mass, slope, mu_max, scale, act,
                legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                o_legs, o_fz, sc, pl, qc, ft, rec, rec_off, rec_every, bufs):
    MT, tf, ti = _unpack(TB)
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs)
    buf = bufs[0]
    o_x, o_v, o_pdamp, energy, o_pow = sc[0], sc[1], sc[2], sc[3], sc[4:]
    o_slip, o_charge, o_cur, o_forces, o_tip = pl[3], qc[0], qc[1], ft[0], ft[1]
    for i in range(rod_x.shape[0]):
        _motor(i, MT, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
               legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
               o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
               o_tip, o_cur, pl, o_pow, energy, rec, rec_off, rec_every, buf)


@nb.njit(cache=True, parallel=True, _nrt=False)
def _run_parallel(TB, volts, rate, load, preload, mass, slope, mu_max, scale, act,
                  legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                  o_legs, o_fz, sc, pl, qc, ft, rec, rec_off, rec_every, bufs, chunk,
                  n_workers, nxt):
    MT, tf, ti = _unpack(TB)
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs)
    m = rod_x.shape[0]
    o_x, o_v, o_pdamp, energy, o_pow = sc[0], sc[1], sc[2], sc[3], sc[4:]
    o_slip, o_charge, o_cur, o_forces, o_tip = pl[3], qc[0], qc[1], ft[0], ft[1]
    # each worker takes chunks of motors from the shared counter nxt (the caller's, zero)
    # until none are left: a thread slowed by other work on its core takes fewer (motors
    # are independent, so which thread runs a motor does not change its result)
    nxt_addr = nxt.ctypes.data
    for t in nb.prange(n_workers):
        buf = bufs[t]
        i0 = _fetch_add(nxt_addr, chunk)
        while i0 < m:
            for i in range(i0, min(i0 + chunk, m)):
                _motor(i, MT, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale,
                       act, legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                       o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
                       o_tip, o_cur, pl, o_pow, energy, rec, rec_off, rec_every, buf)
            i0 = _fetch_add(nxt_addr, chunk)


# --- the Python side --------------------------------------------------------------------
class _Prepared:
    """The tables' arrays as the kernel takes them (one per tables, made once)."""

    __slots__ = ("MT", "tf", "ti", "tb", "n_buf", "piecewise", "r2", "zero_rates", "buf")

    def __init__(self, tables: MotorTables):
        self.MT = _modal_table(np.asarray(tables.W, float), np.asarray(tables.E, float))
        law = tables.law
        law_eval, law_band = _law_callbacks(law)
        # the friction state passes through untouched (stateless exact solve)
        self.piecewise = bool(law.piecewise_linear) and not law.n_states
        self.tf = np.concatenate([
            np.asarray(tables.cap, float).reshape(4), [NEWTON_MARGIN],
            np.asarray(tables.damping, float).reshape(tables.r), tables.dts,
            tables.contact_step_stiffness, tables.transverse_step_mobility,
            np.asarray(law.constants(), dtype=float).reshape(-1)])
        self.ti = np.array([law_eval, law_band, law.piecewise_linear, NEWTON_ITERATIONS, tables.r,
                            tables.dts.size], np.int64)
        self.r2 = 2 * tables.r
        self.zero_rates: dict[int, np.ndarray] = {}
        self.tb = _pack(self.MT, self.tf, self.ti)  # what the kernel takes: one argument
        self.n_buf = _buf_size(self.MT, self.tf, self.ti)  # the kernel's scratch per thread
        self.buf = np.empty((1, self.n_buf))  # the serial kernel's, reused by every call


def _modal_table(W, E) -> np.ndarray:
    """The leg maps W (G, n_in, ny) and E (G, 2, ny) packed for :func:`_map_legs`: one
    float64 array, its int64 entries stored bit for bit. Layout: [ny, n_in, G, block
    offset of each rate]; then per rate: ny + 1 column pointers (pair indices), the
    offset of its E, the (row, value) pairs of W's non-zero entries column by column
    (rows ascending), E (2, ny)."""
    n_g, n_in, ny = W.shape
    ints: list[int] = [ny, n_in, n_g] + [0] * n_g
    vals: dict[int, float] = {}
    for g in range(n_g):
        ints[3 + g] = len(ints)
        at_ptr = len(ints)
        ints += [0] * (ny + 2)
        if len(ints) % 2:
            ints.append(0)
        for c in range(ny):
            ints[at_ptr + c] = len(ints) // 2
            for j in np.flatnonzero(W[g, :, c]):
                ints.append(int(j))
                vals[len(ints)] = float(W[g, j, c])
                ints.append(0)
        ints[at_ptr + ny] = len(ints) // 2
        ints[at_ptr + ny + 1] = len(ints)
        for e in np.asarray(E[g], float).reshape(-1):
            vals[len(ints)] = float(e)
            ints.append(0)
    mt = np.array(ints, np.int64).view(np.float64)
    for k, x in vals.items():
        mt[k] = x
    return mt


def _pack(*arrays) -> np.ndarray:
    """float64 and int64 arrays in one float64 array (ints bit for bit) behind a header of
    (offset, size) per array; :func:`_unpack` takes them apart in the kernel."""
    n = len(arrays)
    out = np.zeros(2 * n + sum(a.size for a in arrays))
    head = out[:2 * n].view(np.int64)
    at = 2 * n
    for k, a in enumerate(arrays):
        head[2 * k] = at
        head[2 * k + 1] = a.size
        out[at:at + a.size] = a.view(np.float64) if a.dtype == np.int64 else a
        at += a.size
    return out


_new = tuple.__new__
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
    """S = len(volts) - 1 steps through electrode voltages (S + 1, M, 8), or (S + 1, 1, 8)
    shared by all motors, [V] at the step boundaries (see :mod:`piezo_env.physics.backends`),
    in one compiled call."""
    prep = tables.__dict__.get("_numba_prepared")
    pr = prep[1] if prep is not None and prep[0] is _TOKEN else _prepared(tables)
    legs0, rod_x, rod_v, fz0, slip0, charge0, forces0, pdamp0 = state
    m = rod_x.shape[0]
    if type(volts) is not np.ndarray or volts.dtype is not _F64 \
            or not volts.flags.c_contiguous:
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
    load, preload, mass, f, act = cond
    legs = e((m, N_LEGS, pr.r2))
    fz = fz0 if pr.piecewise else e((m, N_LEGS))
    sc = e((8, m))
    pl = e((4, m, N_LEGS))
    qc = e((2, m, N_ELECTRODES))
    ft = e((2, m, N_LEGS, 2))
    work = m * n_steps
    if m < PARALLEL_MIN_MOTORS or not _PARALLEL["ok"] or work < PARALLEL_MIN_WORK_IDLE or (
            work < PARALLEL_MIN_WORK and not cpu_idle.cores_idle()):
        # the scratch is the tables' own, reused call after call: the kernel holds the GIL
        # (no nogil), so no two calls share it at once, and nothing handed out views it
        _run_serial(pr.tb, volts, rates, load, preload, mass, f.slope, f.mu_max, f.scale,
                    act, legs0, rod_x, rod_v, fz0, slip0, charge0, forces0, pdamp0,
                    legs, fz, sc, pl, qc, ft, rec, rec_off, int(record_every), pr.buf)
    else:
        with _PARALLEL_LOCK:
            _PARALLEL["used"] = True
            n_workers = nb.get_num_threads()
            _run_parallel(pr.tb, volts, rates, load, preload, mass, f.slope, f.mu_max,
                          f.scale, act, legs0, rod_x, rod_v, fz0, slip0, charge0, forces0,
                          pdamp0, legs, fz, sc, pl, qc, ft, rec, rec_off, int(record_every),
                          e((n_workers, pr.n_buf)),
                          max(1, min(PARALLEL_CHUNK, m // (4 * n_workers))), n_workers,
                          np.zeros(1, np.int64))
    # (rows by index, not unpacked; tuple.__new__, not the named tuples' constructors: a
    # few hundred ns each on the single env's path)
    x = sc[0]
    v = sc[1]
    slip = pl[3]
    charge = qc[0]
    new_state = _new(MotorState, (legs, x, v, fz, slip, charge, ft[0], sc[2]))
    last = _new(StepOutputs, (x, v, ft[1], pl[0], pl[1], pl[2], slip, charge, qc[1], sc[4],
                              sc[5], sc[6], sc[7]))
    if n_rec:
        records = {}
        for name in names:  # in the order asked for, as the numpy backend
            off = rec_off[_FIELD_INDEX[name], 0]
            n = _FIELD_SIZE[name]
            records[name] = rec[off:off + n_rec * m * n].reshape(
                (m, n_rec) + _FIELD_SHAPE[name]).swapaxes(0, 1)
    else:
        records = {}
    return _new(RunResult, (new_state, last, sc[3], records))


_F64 = np.dtype(np.float64)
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
