"""Hand-written LLVM IR for the numba kernel (:mod:`.numba_kernel`): calls through a
friction law's compiled C callback, the leg maps on the four legs as 4-wide vectors, the
legs' response to their contact forces, a 4-wide store of four doubles, and the atomic
counter that hands out chunks of motors. numba does not vectorise four-wide straight-line
code, so these are written as vector IR; each is an ``@intrinsic`` inlined into the
kernel.
"""

from __future__ import annotations

import numba as nb
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["MAP_LANES", "MODAL_WEIGHTS"]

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


@intrinsic
def _store4(typingctx, addr, a, b, c, d):
    """The four doubles (a, b, c, d) at addr as one 4-wide store: a vector load of them
    that follows (a leg map's row) is then forwarded from the store buffer, which four
    scalar stores cannot be."""
    sig = types.void(addr, a, b, c, d)

    def codegen(context, builder, signature, args):
        v = ir.Constant(_VEC4, ir.Undefined)
        for k in range(4):
            v = builder.insert_element(v, args[1 + k], ir.Constant(ir.IntType(32), k))
        builder.store(v, builder.inttoptr(args[0], _VEC4.as_pointer()), align=8)
        return context.get_dummy_value()

    return sig, codegen
