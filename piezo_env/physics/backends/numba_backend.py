"""The numba backend: the numpy backend's arithmetic, compiled.

``run`` is one compiled call over all S steps: motors run in parallel (``prange``, no
reduction across motors, so results do not depend on the thread count or the batch size),
each motor's steps in a loop whose state stays in registers and small local arrays. The
step is the reference's (:mod:`.numpy_backend`, physics in :mod:`piezo_env.physics.kernel`):
the fused leg maps W and E (the four legs at once as 4-wide vectors; W's modal structure,
each mode's rows reaching only its own two columns and the outputs, lets the map read each
weight and each input once, and a map without it runs W's non-zero entries eight sums at
a time), the sorted-prefix normal-load sharing,
the exact saturated solve of piecewise-linear friction laws, the safeguarded Newton of
smooth ones, the rod, charges, currents and powers; results agree with it to rounding
(~1e-13 relative after 10^4 steps).
``run`` also takes a :class:`~piezo_env.physics.kernel.Ramp` (the ramp driver's control
period) and plays its voltages inside the kernel, exactly as ``Ramp.voltages`` spells them.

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
    Ramp,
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
# [q, q', V0, V1, F0] row by row, Y (ny, 4) its outputs. The reduced leg's maps have the
# modal structure that _map_modal runs (the inputs and the output sums in registers);
# the general path below takes any other map. In it each column of W is summed over
# its non-zero rows only (the skipped terms are exact zeros), in runs of ascending rows
# that run eight at a time side by side (:func:`_lane_blocks`), each term a fused
# multiply-add (llvm.fma: correctly rounded on every CPU, in hardware where it has one).
# The order of the sums differs from numpy's dense product, so the two agree to rounding,
# not bit for bit; the schedule is fixed per tables, so a motor's result does not depend
# on the batch or the thread. The vector arithmetic is written as LLVM vector IR (numba
# does not vectorise four-wide straight-line code).
_VEC4 = ir.VectorType(ir.DoubleType(), 4)
_I64 = ir.IntType(64)


def _splat4(builder, x):
    v = builder.insert_element(ir.Constant(_VEC4, ir.Undefined), x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(v, ir.Constant(_VEC4, ir.Undefined),
                                  ir.Constant(ir.VectorType(ir.IntType(32), 4), [0] * 4))


MAP_LANES = 8
"""Independent sums the leg map keeps in flight (see :func:`_lane_blocks`)."""


@intrinsic
def _map_legs(typingctx, y, x, sched, n_blocks):
    """Y = the leg map of X, block by block of :func:`_lane_blocks`' schedule.

    y, x: addresses of Y (ny, 4) and X (n_in, 4); sched: address of the rate's first
    block; n_blocks: their number. A block is [T, the lanes' columns (8), their modes (8),
    then T x 8 (byte offset of an X row, weight) pairs, step by step and lane by lane]: lane
    k sums X[row] * weight over its T terms (in order, from zero), then stores the sum in
    Y[column] (mode 0), adds it there (mode 1) or drops it (mode 2, a padding lane). The
    eight sums are independent, so they run side by side instead of one after another."""
    sig = types.void(y, x, sched, n_blocks)

    def codegen(context, builder, signature, args):
        yp = builder.inttoptr(args[0], _VEC4.as_pointer())
        xb = builder.inttoptr(args[1], ir.IntType(8).as_pointer())
        cur = cgutils.alloca_once(builder, _I64.as_pointer())
        builder.store(builder.inttoptr(args[2], _I64.as_pointer()), cur)
        accs = [cgutils.alloca_once(builder, _VEC4) for _ in range(MAP_LANES)]
        zero = ir.Constant(_VEC4, [0.0] * 4)
        dbl_p = ir.DoubleType().as_pointer()
        head = 1 + 2 * MAP_LANES
        fma = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_VEC4, [_VEC4] * 3), "llvm.fma.v4f64")
        with cgutils.for_range(builder, args[3]):
            sp = builder.load(cur)
            n_t = builder.load(sp)
            for acc in accs:
                builder.store(zero, acc)
            pairs = builder.gep(sp, [ir.Constant(_I64, head)])
            with cgutils.for_range(builder, n_t) as step:
                base = builder.mul(step.index, ir.Constant(_I64, 2 * MAP_LANES))
                for k, acc in enumerate(accs):
                    at = builder.add(base, ir.Constant(_I64, 2 * k))
                    off = builder.load(builder.gep(pairs, [at]))
                    wp = builder.bitcast(builder.gep(pairs, [builder.add(at, ir.Constant(
                        _I64, 1))]), dbl_p)
                    w = _splat4(builder, builder.load(wp))
                    xv = builder.load(builder.bitcast(builder.gep(xb, [off]),
                                                      _VEC4.as_pointer()), align=8)
                    builder.store(builder.call(fma, [xv, w, builder.load(acc)]), acc)
            for k, acc in enumerate(accs):
                col = builder.load(builder.gep(sp, [ir.Constant(_I64, 1 + k)]))
                mode = builder.load(builder.gep(sp, [ir.Constant(_I64, 1 + MAP_LANES + k)]))
                yc = builder.gep(yp, [col])
                val = builder.load(acc)
                with builder.if_then(builder.icmp_signed("==", mode, ir.Constant(_I64, 0))):
                    builder.store(val, yc, align=8)
                with builder.if_then(builder.icmp_signed("==", mode, ir.Constant(_I64, 1))):
                    builder.store(builder.fadd(builder.load(yc, align=8), val), yc, align=8)
            step_words = builder.add(ir.Constant(_I64, head),
                                     builder.mul(n_t, ir.Constant(_I64, 2 * MAP_LANES)))
            builder.store(builder.gep(sp, [step_words]), cur)
        return context.get_dummy_value()

    return sig, codegen


MODAL_WEIGHTS = 26
"""Weights per mode in the modal map's table (see :func:`_map_modal`)."""


@intrinsic
def _map_modal(typingctx, y, x, wts, r):
    """Y = the leg map of X for a map of modal structure (:func:`_is_modal`): mode i's
    rows (q_i, q'_i) reach only its own columns (q_i, q'_i) and the five outputs; the six
    input rows (V0, V1, F0) reach every column.

    y, x: addresses of Y (ny, 4) and X (n_in, 4); wts: address of the rate's weights (30
    for inputs -> outputs, [output o][input k], then per mode :data:`MODAL_WEIGHTS`:
    q_i's column from (q_i, q'_i, inputs), q'_i's column the same, the outputs from q_i,
    then from q'_i); r: the number of modes. The inputs and the output sums stay in
    registers: each weight is read once and each X row once."""
    sig = types.void(y, x, wts, r)

    def codegen(context, builder, signature, args):
        yp = builder.inttoptr(args[0], _VEC4.as_pointer())
        xp = builder.inttoptr(args[1], _VEC4.as_pointer())
        wp = builder.inttoptr(args[2], ir.DoubleType().as_pointer())
        n_r = args[3]
        fma = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_VEC4, [_VEC4] * 3), "llvm.fma.v4f64")

        def c64(k):
            return ir.Constant(_I64, k)

        def wt(idx):
            return _splat4(builder, builder.load(builder.gep(wp, [idx])))

        def row(idx):
            return builder.load(builder.gep(xp, [idx]), align=8)

        two_r = builder.mul(n_r, c64(2))
        xin = [row(builder.add(two_r, c64(k))) for k in range(6)]
        accs = []
        for o in range(5):
            a = builder.fmul(xin[0], wt(c64(6 * o)))
            for k in range(1, 6):
                a = builder.call(fma, [xin[k], wt(c64(6 * o + k)), a])
            acc = cgutils.alloca_once(builder, _VEC4)
            builder.store(a, acc)
            accs.append(acc)
        with cgutils.for_range(builder, n_r) as loop:
            i = loop.index
            base = builder.add(c64(30), builder.mul(i, c64(MODAL_WEIGHTS)))

            def w_at(k):
                return wt(builder.add(base, c64(k)))

            ri = builder.add(n_r, i)
            xq = row(i)
            xd = row(ri)
            for col, at in ((i, 0), (ri, 8)):
                a = builder.fmul(xq, w_at(at))
                a = builder.call(fma, [xd, w_at(at + 1), a])
                for k in range(6):
                    a = builder.call(fma, [xin[k], w_at(at + 2 + k), a])
                builder.store(a, builder.gep(yp, [col]), align=8)
            for o, acc in enumerate(accs):
                a = builder.call(fma, [xq, w_at(16 + o), builder.load(acc)])
                builder.store(builder.call(fma, [xd, w_at(21 + o), a]), acc)
        for o, acc in enumerate(accs):
            builder.store(builder.load(acc), builder.gep(yp, [builder.add(two_r, c64(o))]),
                          align=8)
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
def _scratch_size(n_in, ny, n_p):
    """The kernel's scratch (float64s): X, Y, the per-leg and per-breakpoint arrays, the
    charges, the law's parameters and outputs, the stick solve's nodes, the outputs."""
    return N_LEGS * (n_in + ny) + 12 * N_LEGS + 6 * 2 * N_LEGS + N_ELECTRODES \
        + (3 + n_p) + 4 + 14 * N_LEGS + N_OUT


# _motors and the two kernels are compiled without numba's reference counting (_nrt=False):
# with it, every array argument costs an atomic increment and decrement per call. So
# nothing in them allocates: the scratch comes from ``buf`` (one per thread). The scratch
# views are made once per call of _motors, not per motor, and the legs' (n, 4) arrays X
# and Y are indexed flat: views made per motor (and 2-D views' strided indexing) cost more
# than two steps' arithmetic.
@nb.njit(cache=True, _nrt=False)
def _motors(i0, i1, MT, tf, ti, volts, rate, load, preload, mass, slope, mu_max, scale, act,
            legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
            o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
            o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every, buf,
            ramp_u0, ramp_dv, n_ramp, vbuf):
    """Motors i0 <= i < i1 through all steps; writes their final state, last outputs and
    energy. n_ramp > 0: the voltages are the ramp (ramp_u0, ramp_dv) over n_ramp steps
    (kernel.Ramp; played into vbuf, (n_ramp + 1) x 8, motor by motor) instead of volts.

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
    c00 = tf[0]
    c01 = tf[1]
    c10 = tf[2]
    c11 = tf[3]
    margin = tf[4]
    damping = tf[5:5 + r]
    at_steps = 5 + r
    law_p = tf[at_steps + 3 * n_g:]
    n_p = law_p.shape[0]
    MI = MT.view(np.int64)
    ny = MI[0]  # 2r + 5: [q, q', a, y, y', motional charge (2)]
    n_in = MI[1]  # 2r + 6: [q, q', V0 (2), V1 (2), F0 (2)]
    mt_addr = MT.ctypes.data
    ramp = n_ramp > 0
    n_steps = n_ramp if ramp else volts.shape[0] - 1
    n_ch = ramp_u0.shape[1]
    n_rec = rec_off.shape[0]
    # records are motor-major, (M, records, ...) per field: each motor writes its own
    # consecutive rows (time-major writes would land a page apart, one TLB miss each);
    # run() hands them out as (records, M, ...) views
    n_records = n_steps // rec_every if rec_every > 0 else 0
    shared = ramp or volts.shape[1] == 1  # (S + 1, 1, 8): one drive for every motor
    vf = vbuf if ramp else volts.reshape(-1)
    n_v = N_ELECTRODES if ramp else volts.shape[1] * N_ELECTRODES
    legs_f = legs.reshape(-1)
    o_legs_f = o_legs.reshape(-1)
    nl2 = N_LEGS * r2
    # scratch: X (n_in, 4), the map's inputs [q, q', V0, V1, F0] leg by leg (X[j, l] at
    # oX + 4 j + l), then Y (ny, 4), its outputs; the rest as 1-D views
    oX = 0
    oY = N_LEGS * n_in
    oQ = oX  # q[l, j] = X[j, l], j < 2r
    oF = oX + N_LEGS * (r2 + 4)  # F0: f[l, 0] = X[2r + 4, l], f[l, 1] = X[2r + 5, l]
    at = oY + N_LEGS * ny
    z = _take(buf, at, N_LEGS)
    vs = _take(buf, at + 4, N_LEGS)
    a_free = _take(buf, at + 8, N_LEGS)
    w = _take(buf, at + 12, N_LEGS)
    srt = _take(buf, at + 16, N_LEGS)
    normal = _take(buf, at + 20, N_LEGS)
    fric = _take(buf, at + 24, N_LEGS)
    alpha = _take(buf, at + 28, N_LEGS)
    gamma = _take(buf, at + 32, N_LEGS)
    vs_lin = _take(buf, at + 36, N_LEGS)
    fmax = _take(buf, at + 40, N_LEGS)
    half = _take(buf, at + 44, N_LEGS)
    at += 12 * N_LEGS
    bp = _take(buf, at, 2 * N_LEGS)
    dsl = _take(buf, at + 8, 2 * N_LEGS)
    bs = _take(buf, at + 16, 2 * N_LEGS)
    ds = _take(buf, at + 24, 2 * N_LEGS)
    sl = _take(buf, at + 32, 2 * N_LEGS)
    rr = _take(buf, at + 40, 2 * N_LEGS)
    at += 12 * N_LEGS
    chg = _take(buf, at, N_ELECTRODES)
    at += N_ELECTRODES
    # the law's per-motor parameters [slope, mu_max, scale, *constants] and its outputs
    p = _take(buf, at, 3 + n_p)
    at += 3 + n_p
    for j in range(n_p):
        p[3 + j] = law_p[j]
    lo = _take(buf, at, 4)
    at += 4
    # stick solve: the four nodes (s, f) of each leg, its two slopes, 16 breakpoints
    stk = _take(buf, at, 14 * N_LEGS)
    at += 14 * N_LEGS
    out = _take(buf, at, N_OUT)
    p_addr = p.ctypes.data
    lo_addr = lo.ctypes.data
    x_addr = buf.ctypes.data + 8 * oX
    y_addr = buf.ctypes.data + 8 * oY
    f_addr = buf.ctypes.data + 8 * oF
    band_key0 = np.nan  # the law's band is recomputed only when its parameters change
    band_key1 = np.nan
    band_key2 = np.nan
    kb = 0.0
    mub = 0.0
    muc = -1.0
    s0b = -1.0
    for i in range(i0, i1):
        g_rate = rate[i]
        dt = tf[at_steps + g_rate]
        kc = tf[at_steps + n_g + g_rate]
        h = tf[at_steps + 2 * n_g + g_rate]
        mt_at = MI[3 + g_rate]  # this rate's blocks, then E, in the modal table
        n_blocks = MI[mt_at]
        w_blocks = mt_addr + 8 * (mt_at + 2)
        w_e = mt_addr + 8 * MI[mt_at + 1]
        a_i = act[i, 0, 0]
        m_i = mass[i]
        load_i = load[i]
        pre_k = preload[i] / kc
        gg = (0.5 * dt) / m_i
        if ramp:  # the ramp's voltages at the step boundaries, as kernel.Ramp.voltages
            for e in range(N_ELECTRODES):
                c = e % n_ch
                u0 = ramp_u0[i, c]
                du = ramp_dv[i, c]
                vbuf[e] = u0
                for j in range(1, n_ramp):
                    vbuf[j * N_ELECTRODES + e] = u0 + du * (j / n_ramp)
                vbuf[n_ramp * N_ELECTRODES + e] = u0 + du
        # the motor's state into the scratch
        lo_i = i * nl2
        for l in range(N_LEGS):
            for j in range(r2):
                buf[oQ + 4 * j + l] = legs_f[lo_i + l * r2 + j]
        x = rod_x[i]
        v = rod_v[i]
        for l in range(N_LEGS):
            z[l] = fz[i, l]
            vs[l] = slip[i, l]
            buf[oF + l] = forces[i, l, 0]
            buf[oF + 4 + l] = forces[i, l, 1]
        for e in range(N_ELECTRODES):
            chg[e] = charge[i, e]
        pd = pdamp[i]
        p[0] = slope[i, 0]
        p[1] = mu_max[i, 0]
        p[2] = scale[i, 0]
        if piecewise and not (p[0] == band_key0 and p[1] == band_key1
                              and p[2] == band_key2):
            # band: (slope, saturation), then the stick level and the elastic-plastic
            # stiffness (each left at -1 by laws without one; rigid contacts have none)
            lo[2] = -1.0
            lo[3] = -1.0
            _call_band(law_band, p_addr, lo_addr)
            kb = lo[0]
            mub = lo[1]
            muc = lo[2]
            s0b = lo[3]
            band_key0 = p[0]
            band_key1 = p[1]
            band_key2 = p[2]
        stick = muc >= 0.0
        stateful = stick and s0b >= 0.0
        zc = muc / s0b if stateful else 0.0
        ke = kb + s0b * dt
        e_acc = 0.0
        t_rec = 0
        iv = 0 if shared else i * N_ELECTRODES
        for k in range(1, n_steps + 1):
            v0 = (k - 1) * n_v + iv  # volts[k - 1, motor] at vf[v0:v0 + 8]
            v1 = k * n_v + iv
            # legs: y = [q, q', V0, V1, F0] @ W (q and F0 are in X already)
            for l in range(N_LEGS):
                buf[oX + 4 * r2 + l] = vf[v0 + 2 * l] * a_i
                buf[oX + 4 * (r2 + 1) + l] = vf[v0 + 2 * l + 1] * a_i
                buf[oX + 4 * (r2 + 2) + l] = vf[v1 + 2 * l] * a_i
                buf[oX + 4 * (r2 + 3) + l] = vf[v1 + 2 * l + 1] * a_i
            if n_blocks < 0:  # a map of modal structure
                _map_modal(y_addr, x_addr, w_blocks, r)
            else:
                _map_legs(y_addr, x_addr, w_blocks, n_blocks)
            for l in range(N_LEGS):
                a_free[l] = buf[oY + 4 * r2 + l]
                w[l] = buf[oY + 4 * (r2 + 2) + l]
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
            sf = buf[oF + 4]
            for l in range(1, N_LEGS):
                sf += buf[oF + 4 + l]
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
                # the two breakpoints around the rod's speed at the start of the step go
                # first: the new speed is mostly between them, and then the rest is skipped
                g_lo = -np.inf
                g_hi = np.inf
                for jb in range(4 * N_LEGS):
                    b = stk[10 * N_LEGS + jb]
                    if b <= v:
                        if b > g_lo:
                            g_lo = b
                    elif b < g_hi:
                        g_hi = b
                for jb in range(4 * N_LEGS + 2):
                    if jb == 0:
                        b = g_lo
                    elif jb == 1:
                        b = g_hi
                    else:
                        b = stk[10 * N_LEGS + jb - 2]
                    if b <= b_lo or b >= b_hi:
                        # rho increases with v: a breakpoint outside the bracket so far
                        # cannot narrow it (rho < 0 below b_lo, >= 0 above b_hi), so the
                        # bracket is the one that evaluating all 16 finds
                        continue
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
                buf[oF + l] = -normal[l]
                buf[oF + 4 + l] = -fric[l]
                vs[l] = vs_lin[l]
            _add_forces(y_addr, f_addr, w_e, ny)
            for j in range(N_LEGS * r2):
                buf[oQ + j] = buf[oY + j]
            x = x + 0.5 * dt * (v + v_new)
            v = v_new
            # outputs of the step
            out[0] = x
            out[1] = v
            fp = 0.0
            pe = 0.0
            pde = 0.0
            for l in range(N_LEGS):
                out[2 + 2 * l] = buf[oY + 4 * r2 + l]
                out[3 + 2 * l] = buf[oY + 4 * (r2 + 1) + l]
                out[10 + l] = buf[oY + 4 * (r2 + 2) + l]
                out[14 + l] = normal[l]
                out[18 + l] = fric[l]
                out[22 + l] = vs_lin[l]
                fp += fric[l] * vs_lin[l]
                u0 = vf[v1 + 2 * l]
                u1 = vf[v1 + 2 * l + 1]
                for e in range(2):
                    ee = 2 * l + e
                    qn = ((u0 * (c00 if e == 0 else c01) + u1 * (c10 if e == 0 else c11))
                          + a_i * buf[oY + 4 * (r2 + 3 + e) + l])
                    cur = (qn - chg[ee]) / dt
                    chg[ee] = qn
                    out[26 + ee] = qn
                    out[34 + ee] = cur
                    pe += (vf[v0 + ee] + vf[v1 + ee]) * cur
                for j in range(r):
                    qd = buf[oY + 4 * (r + j) + l]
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
                o_legs_f[lo_i + l * r2 + j] = buf[oQ + 4 * j + l]
            o_slip[i, l] = vs[l]
            o_forces[i, l, 0] = buf[oF + l]
            o_forces[i, l, 1] = buf[oF + 4 + l]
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
def _check(volts, rate, n_rates, load, preload, mass, slope, mu_max, scale, act, legs,
           n_ramp):
    m = legs.shape[0]
    if n_ramp == 0 and (volts.ndim != 3 or (volts.shape[1] != m and volts.shape[1] != 1)
                        or volts.shape[2] != N_ELECTRODES):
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
    MI = MT.view(np.int64)
    return _scratch_size(MI[1], MI[0], tf.shape[0])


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
                o_legs, o_fz, sc, pl, qc, ft, rec, rec_off, rec_every, bufs,
                ramp_u0, ramp_dv, n_ramp, vbufs):
    MT, tf, ti = _unpack(TB)
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs, n_ramp)
    buf = bufs[0]
    o_x, o_v, o_pdamp, energy, o_pow = sc[0], sc[1], sc[2], sc[3], sc[4:]
    o_slip, o_charge, o_cur, o_forces, o_tip = pl[3], qc[0], qc[1], ft[0], ft[1]
    _motors(0, rod_x.shape[0], MT, tf, ti, volts, rate, load, preload, mass, slope, mu_max,
            scale, act, legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
            o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
            o_tip, o_cur, pl, o_pow, energy, rec, rec_off, rec_every, buf,
            ramp_u0, ramp_dv, n_ramp, vbufs[0])


@nb.njit(cache=True, parallel=True, _nrt=False)
def _run_parallel(TB, volts, rate, load, preload, mass, slope, mu_max, scale, act,
                  legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                  o_legs, o_fz, sc, pl, qc, ft, rec, rec_off, rec_every, bufs,
                  ramp_u0, ramp_dv, n_ramp, vbufs, chunk, n_workers, nxt):
    MT, tf, ti = _unpack(TB)
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs, n_ramp)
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
            _motors(i0, min(i0 + chunk, m), MT, tf, ti, volts, rate, load, preload, mass,
                    slope, mu_max, scale, act, legs, rod_x, rod_v, fz, slip, charge, forces,
                    pdamp, o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
                    o_tip, o_cur, pl, o_pow, energy, rec, rec_off, rec_every, buf,
                    ramp_u0, ramp_dv, n_ramp, vbufs[t])
            i0 = _fetch_add(nxt_addr, chunk)


# --- the Python side --------------------------------------------------------------------
class _Prepared:
    """The tables' arrays as the kernel takes them (one per tables, made once)."""

    __slots__ = ("MT", "tf", "ti", "tb", "n_buf", "piecewise", "r2", "zero_rates", "buf",
                 "vbufs")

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
        self.vbufs: dict[int, np.ndarray] = {}

    def vbuf(self, threads: int, n_ramp: int) -> np.ndarray:
        """The serial kernel's buffer for a ramp's voltages, reused call after call."""
        v = self.vbufs.get(n_ramp)
        if v is None:
            v = self.vbufs[n_ramp] = np.empty((threads, (n_ramp + 1) * N_ELECTRODES))
        return v


def _lane_blocks(Wg: np.ndarray) -> list[list[tuple[int, np.ndarray]]]:
    """One rate's map W (n_in, ny) as blocks of :data:`MAP_LANES` lanes (column, rows).

    Each column's non-zero rows (ascending) are cut into runs of at most d; the runs,
    longest first, fill the blocks in order; d is the one that needs the fewest steps of
    the blocks (a block runs as long as its longest lane). A column cut into several runs
    is summed run by run (first run stored, later ones added)."""
    ny = Wg.shape[1]
    cols = [np.flatnonzero(Wg[:, c]) for c in range(ny)]
    longest = max(1, max(len(r) for r in cols))
    best = None
    for d in range(longest, 0, -1):
        lanes = [(c, rows[k:k + d]) for c, rows in enumerate(cols)
                 for k in range(0, max(len(rows), 1), d)]
        lanes.sort(key=lambda ln: -len(ln[1]))  # stable: runs of a column keep their order
        blocks = [lanes[k:k + MAP_LANES] for k in range(0, len(lanes), MAP_LANES)]
        cost = sum(len(blk[0][1]) for blk in blocks) + len(blocks)
        if best is None or cost < best[0]:
            best = (cost, blocks)
    return best[1]


def _modal_mask(n_in: int, ny: int) -> np.ndarray:
    """Where a map of modal structure may be non-zero: W (2r + 6, 2r + 5), rows [q, q',
    inputs], columns [q, q', outputs]; mode i's rows reach columns i, r + i and the five
    outputs, the six input rows every column."""
    r = (n_in - 6) // 2
    mask = np.zeros((n_in, ny), bool)
    for i in range(r):
        for j in (i, r + i):
            mask[j, [i, r + i]] = True
            mask[j, 2 * r:] = True
    mask[2 * r:] = True
    return mask


def _is_modal(Wg) -> bool:
    """Whether the map W (n_in, ny) has the modal structure :func:`_map_modal` runs."""
    n_in, ny = Wg.shape
    if n_in < 6 or (n_in - 6) % 2 or ny != n_in - 1:
        return False
    return not np.any((np.asarray(Wg) != 0.0) & ~_modal_mask(n_in, ny))


def _modal_weights(Wg: np.ndarray) -> list[float]:
    """W in :func:`_map_modal`'s order: inputs -> outputs [o][k], then per mode i: column
    i from (q_i, q'_i, the inputs), column r + i the same, the outputs from q_i, from q'_i."""
    r = (Wg.shape[0] - 6) // 2
    ins = range(2 * r, 2 * r + 6)
    outs = range(2 * r, 2 * r + 5)
    words = [float(Wg[k, o]) for o in outs for k in ins]
    for i in range(r):
        for c in (i, r + i):
            words += [float(Wg[i, c]), float(Wg[r + i, c])] + [float(Wg[k, c]) for k in ins]
        words += [float(Wg[i, o]) for o in outs] + [float(Wg[r + i, o]) for o in outs]
    assert len(words) == 30 + MODAL_WEIGHTS * r
    return words


def _modal_table(W, E) -> np.ndarray:
    """The leg maps W (G, n_in, ny) and E (G, 2, ny) packed for :func:`_map_modal` or
    :func:`_map_legs`: one float64 array, its int64 entries stored bit for bit. Layout:
    [ny, n_in, G, offset of each rate]; then per rate of modal structure: -1, the offset
    of its E, the weights of :func:`_modal_weights`, E (2, ny); per other rate: the number
    of blocks, the offset of its E, the blocks of
    :func:`_lane_blocks` (each [T, columns, modes, T x lanes (byte offset of the X row,
    weight)]; a lane shorter than T is padded with zero terms in front, so its sum is the
    same), E (2, ny)."""
    n_g, n_in, ny = W.shape
    words: list = [ny, n_in, n_g] + [0] * n_g
    for g in range(n_g):
        words[3 + g] = len(words)
        if _is_modal(W[g]):
            at_e = len(words) + 1
            words += [-1, 0] + _modal_weights(np.asarray(W[g], float))
            words[at_e] = len(words)
            words += [float(e) for e in np.asarray(E[g], float).reshape(-1)]
            continue
        blocks = _lane_blocks(np.asarray(W[g], float))
        at_e = len(words) + 1
        words += [len(blocks), 0]
        stored: set[int] = set()
        for blk in blocks:
            n_t = len(blk[0][1])
            cols, modes = [0] * MAP_LANES, [2] * MAP_LANES
            for k, (c, _) in enumerate(blk):
                cols[k], modes[k] = c, (1 if c in stored else 0)
                stored.add(c)
            words += [n_t] + cols + modes
            for t in range(n_t):
                for k in range(MAP_LANES):
                    if k < len(blk):
                        c, rows = blk[k]
                        tt = t - (n_t - len(rows))
                    if k >= len(blk) or tt < 0:
                        words += [0, 0.0]
                    else:
                        j = int(rows[tt])
                        words += [32 * j, float(W[g, j, c])]  # X rows are 4 doubles apart
        words[at_e] = len(words)
        words += [float(e) for e in np.asarray(E[g], float).reshape(-1)]
    mt = np.zeros(len(words))
    mi = mt.view(np.int64)
    for k, x in enumerate(words):
        if isinstance(x, float):
            mt[k] = x
        else:
            mi[k] = x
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
    volts: np.ndarray | Ramp,
    cond: Conditions,
    rate: np.ndarray | None = None,
    record_every: int = 0,
    fields: tuple[str, ...] = (),
):
    """S = len(volts) - 1 steps through electrode voltages (S + 1, M, 8), or (S + 1, 1, 8)
    shared by all motors, [V] at the step boundaries, or a :class:`~.kernel.Ramp` of S
    steps (see :mod:`piezo_env.physics.backends`), in one compiled call."""
    prep = tables.__dict__.get("_numba_prepared")
    pr = prep[1] if prep is not None and prep[0] is _TOKEN else _prepared(tables)
    legs0, rod_x, rod_v, fz0, slip0, charge0, forces0, pdamp0 = state
    m = rod_x.shape[0]
    if type(volts) is Ramp:  # played in the kernel, never spelled out
        u0, dv, n_ramp = _ramp_arrays(volts, m)
        volts = _NO_VOLTS
        n_steps = n_ramp
    else:
        if type(volts) is not np.ndarray or volts.dtype is not _F64 \
                or not volts.flags.c_contiguous:
            volts = np.ascontiguousarray(volts, dtype=np.float64)
        u0 = dv = _NO_RAMP
        n_ramp = 0
        n_steps = volts.shape[0] - 1
    if rate is None:
        rates = pr.zero_rates.get(m)
        if rates is None:
            rates = pr.zero_rates[m] = np.zeros(m, np.int64)
    else:
        rates = np.asarray(rate, dtype=np.int64)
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
                    legs, fz, sc, pl, qc, ft, rec, rec_off, int(record_every), pr.buf,
                    u0, dv, n_ramp, pr.vbuf(1, n_ramp))
    else:
        with _PARALLEL_LOCK:
            _PARALLEL["used"] = True
            n_workers = nb.get_num_threads()
            _run_parallel(pr.tb, volts, rates, load, preload, mass, f.slope, f.mu_max,
                          f.scale, act, legs0, rod_x, rod_v, fz0, slip0, charge0, forces0,
                          pdamp0, legs, fz, sc, pl, qc, ft, rec, rec_off, int(record_every),
                          e((n_workers, pr.n_buf)), u0, dv, n_ramp,
                          e((n_workers, (n_ramp + 1) * N_ELECTRODES)),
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
_NO_VOLTS = np.zeros((1, 1, N_ELECTRODES))  # (the kernel's volts while it plays a ramp)
_NO_RAMP = np.zeros((1, N_ELECTRODES))


def _ramp_arrays(ramp: Ramp, m: int):
    """A ramp's (u0, dv, substeps) as the kernel takes them, checked."""
    u0, dv, n, copies = ramp
    if type(u0) is not np.ndarray or u0.dtype is not _F64 or not u0.flags.c_contiguous:
        u0 = np.ascontiguousarray(u0, dtype=np.float64)
    if type(dv) is not np.ndarray or dv.dtype is not _F64 or not dv.flags.c_contiguous:
        dv = np.ascontiguousarray(dv, dtype=np.float64)
    if u0.ndim != 2 or u0.shape[0] != m or u0.shape != dv.shape \
            or u0.shape[1] * copies != N_ELECTRODES:
        raise ValueError(f"a ramp's u0 and dv must have shape ({m}, C) with C x copies = "
                         f"{N_ELECTRODES}, got {u0.shape}, {dv.shape} and copies={copies}")
    return u0, dv, int(n)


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
