"""The numba backend's compiled kernel: every motor's S steps, for the chunks of motors a
worker claims (see :mod:`.numba_drivers` for its serial and parallel entry points,
:mod:`.numba_backend` for the Python side, :mod:`.numba_ir` for the hand-written vector
IR it inlines and :mod:`.numba_solves` for the contact solves). The step is the numpy
reference's (:mod:`.numpy_backend`) arithmetic, in one function (its parts inlined) whose
state stays in registers and one scratch buffer per thread.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..kernel import N_ELECTRODES, N_LEGS, StepOutputs
from .numba_ir import (
    _add_forces,
    _call_band,
    _fetch_add,
    _map_legs,
    _map_modal,
    _store4,
)
from .numba_solves import _share_load, _solve_newton, _solve_saturated, _solve_stick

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


# --- the per-motor kernel ---------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _take(buf, at, n):
    return buf[at:at + n]


@nb.njit(cache=True, inline="always")
def _scratch_size(n_in, ny, n_p):
    """The kernel's scratch (float64s): X, Y, the per-leg and per-breakpoint arrays, the
    charges, the law's parameters and outputs, the stick solve's nodes, the outputs, the
    ramp's start and change per electrode and the voltages at a step's two ends."""
    return N_LEGS * (n_in + ny) + 12 * N_LEGS + 6 * 2 * N_LEGS + N_ELECTRODES \
        + (3 + n_p) + 4 + 14 * N_LEGS + N_OUT + 4 * N_ELECTRODES


@nb.njit(cache=True, inline="always")
def _claim(t, d, n_workers, m, chunk, nxt_addr):
    """Worker t's next chunk (i0, i1, d) of the motors: from segment (t + d) mod
    n_workers on (its own segment first, d = 0, then the others'); i0 = i1 when none is
    left. Segment s's counter (chunks handed out) is the int64 at nxt_addr + 64 s (one
    cache line each: the workers' counters never share a line). nxt_addr = 0: one worker
    (the serial kernel) takes all m motors at once."""
    if nxt_addr == 0:
        if d == 0:
            return 0, m, 1
        return 0, 0, 1
    while d < n_workers:
        sg = (t + d) % n_workers
        s0 = (m * sg) // n_workers
        s1 = (m * (sg + 1)) // n_workers
        i0 = s0 + chunk * _fetch_add(nxt_addr + 64 * sg, 1)
        if i0 < s1:
            return i0, min(i0 + chunk, s1), d
        d += 1
    return 0, 0, d


# _motors and the two kernels are compiled without numba's reference counting (_nrt=False):
# with it, every array argument costs an atomic increment and decrement per call. So
# nothing in them allocates: the scratch comes from ``buf`` (one per thread). The scratch
# views are made once per worker, not per motor or chunk, and the legs' (n, 4) arrays X
# and Y are indexed flat: views made per motor (and 2-D views' strided indexing) cost more
# than two steps' arithmetic.
@nb.njit(cache=True, _nrt=False)
def _motors(t, n_workers, chunk, nxt_addr, MT, tf, ti, volts, rate, load, preload, mass,
            slope, mu_max, scale, act, legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
            o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
            o_tip, o_cur, o_leg, o_pow, energy, rec, rec_off, rec_every, buf,
            ramp_u0, ramp_dv, n_ramp, rtag):
    """Worker t's motors (the chunks it claims, see _claim) through all steps; writes
    their final state, last outputs and energy. n_ramp > 0: the voltages are the ramp
    (ramp_u0, ramp_dv) over n_ramp steps (kernel.Ramp, each step's voltages computed as
    Ramp.voltages spells them) instead of volts.

    tf: the tables' floats [cap (2x2), Newton margin, damping (r), dts (G), contact step
    stiffness (G), transverse step mobility (G), law constants]; ti: the ints [eval
    callback, band callback, piecewise linear, Newton iterations, r, G]; rtag: r zeros,
    whose type gives the kernel the number of modes r as a constant (compiled once per r).

    The rows of X that a leg map reads as 4-wide vectors (the modes, the voltages, the
    contact forces) are written as 4-wide vectors too (_store4): a vector load of four
    scalar stores still in the store buffer waits for them to reach the cache."""
    law_eval = ti[0]
    law_band = ti[1]
    piecewise = ti[2] != 0
    n_newton = ti[3]
    r = len(rtag)  # a constant of the compiled kernel: the loops over modes unroll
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
    ny = r2 + 5  # Y's rows: [q, q', a, y, y', motional charge (2)]
    n_in = r2 + 6  # X's rows: [q, q', V0 (2), V1 (2), F0 (2)]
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
    vf = volts.reshape(-1)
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
    at += N_OUT
    # the electrodes' ramp (u0, dv) of this motor, then the voltages at the step's two
    # boundaries: vv[8 (k & 1):][:8] at boundary k, so the step's start is the last end
    ru0 = _take(buf, at, N_ELECTRODES)
    rdu = _take(buf, at + N_ELECTRODES, N_ELECTRODES)
    vv = _take(buf, at + 2 * N_ELECTRODES, 2 * N_ELECTRODES)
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
    m = rod_x.shape[0]
    i0, i1, d = _claim(t, 0, n_workers, m, chunk, nxt_addr)
    while i0 < i1:  # the chunks this worker claims, one after another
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
            iv = 0 if shared else i * N_ELECTRODES
            if ramp:  # the channels' ramps on the electrodes (the copies side by side)
                for e0 in range(0, N_ELECTRODES, n_ch):
                    for c in range(n_ch):
                        ru0[e0 + c] = ramp_u0[i, c]
                        rdu[e0 + c] = ramp_dv[i, c]
                for e in range(N_ELECTRODES):
                    vv[e] = ru0[e]
            else:
                for e in range(N_ELECTRODES):
                    vv[e] = vf[iv + e]
            # the motor's state into the scratch
            lo_i = i * nl2
            for j in range(r2):
                _store4(x_addr + 32 * j, legs_f[lo_i + j], legs_f[lo_i + r2 + j],
                        legs_f[lo_i + 2 * r2 + j], legs_f[lo_i + 3 * r2 + j])
            x = rod_x[i]
            v = rod_v[i]
            for l in range(N_LEGS):
                z[l] = fz[i, l]
                vs[l] = slip[i, l]
            _store4(f_addr, forces[i, 0, 0], forces[i, 1, 0], forces[i, 2, 0], forces[i, 3, 0])
            _store4(f_addr + 32, forces[i, 0, 1], forces[i, 1, 1], forces[i, 2, 1],
                    forces[i, 3, 1])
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
            for k in range(1, n_steps + 1):
                v1 = N_ELECTRODES * (k & 1)  # the step's voltages: start vv[v0:], end vv[v1:]
                v0 = N_ELECTRODES - v1
                if ramp:  # as kernel.Ramp.voltages: u0 + dv (j / n) inside, u0 + dv at the end
                    if k < n_ramp:
                        fr = k / n_ramp
                        for e in range(N_ELECTRODES):
                            vv[v1 + e] = ru0[e] + rdu[e] * fr
                    else:
                        for e in range(N_ELECTRODES):
                            vv[v1 + e] = ru0[e] + rdu[e]
                else:
                    for e in range(N_ELECTRODES):
                        vv[v1 + e] = vf[k * n_v + iv + e]
                # legs: y = [q, q', V0, V1, F0] @ W (q and F0 are in X already)
                for e in range(4):  # rows V0 (2), V1 (2): electrode e of each leg
                    ve = (v0 if e < 2 else v1) + (e & 1)
                    _store4(x_addr + 8 * 4 * (r2 + e), vv[ve] * a_i, vv[ve + 2] * a_i,
                            vv[ve + 4] * a_i, vv[ve + 6] * a_i)
                if n_blocks < 0:  # a map of modal structure
                    _map_modal(y_addr, x_addr, w_blocks, r)
                else:
                    _map_legs(y_addr, x_addr, w_blocks, n_blocks)
                for l in range(N_LEGS):
                    a_free[l] = buf[oY + 4 * r2 + l]
                    w[l] = buf[oY + 4 * (r2 + 2) + l]
                _share_load(a_free, srt, normal, pre_k, kc)  # the preload among the legs
                # friction, implicit in the end-of-step slip; the rod's known half in v_half
                sf = buf[oF + 4]
                for l in range(1, N_LEGS):
                    sf += buf[oF + 4 + l]
                v_half = v - gg * (sf + load_i)
                if stick:
                    v_new = _solve_stick(stk, normal, w, z, fric, vs_lin, v, v_half, gg,
                                         load_i, h, dt, stateful, zc, kb, muc, mub, s0b, ke)
                elif piecewise:
                    v_new = _solve_saturated(normal, w, fric, vs_lin, fmax, half, bp, dsl, bs,
                                             ds, sl, rr, v_half, gg, load_i, h, mub, kb)
                else:
                    v_new = _solve_newton(normal, w, vs, z, fric, vs_lin, alpha, gamma, lo,
                                          v, v_half, gg, load_i, h, dt, n_newton, margin,
                                          law_eval, p_addr, lo_addr)
                # legs take the end-of-step contact forces
                _store4(f_addr, -normal[0], -normal[1], -normal[2], -normal[3])
                _store4(f_addr + 32, -fric[0], -fric[1], -fric[2], -fric[3])
                for l in range(N_LEGS):
                    vs[l] = vs_lin[l]
                _add_forces(y_addr, f_addr, w_e, ny)
                for j in range(N_LEGS * r2):
                    buf[oQ + j] = buf[oY + j]
                x = x + 0.5 * dt * (v + v_new)
                v = v_new
                # outputs of the step
                out[0] = x
                out[1] = v
                pe = 0.0
                pde = 0.0
                if k == n_steps or (rec_every > 0 and k % rec_every == 0):
                    # the legs' outputs and the friction power: only of the steps handed out
                    fp = 0.0
                    for l in range(N_LEGS):
                        out[2 + 2 * l] = buf[oY + 4 * r2 + l]
                        out[3 + 2 * l] = buf[oY + 4 * (r2 + 1) + l]
                        out[10 + l] = buf[oY + 4 * (r2 + 2) + l]
                        out[14 + l] = normal[l]
                        out[18 + l] = fric[l]
                        out[22 + l] = vs_lin[l]
                        fp += fric[l] * vs_lin[l]
                    out[44] = fp
                for l in range(N_LEGS):
                    u0 = vv[v1 + 2 * l]
                    u1 = vv[v1 + 2 * l + 1]
                    for e in range(2):
                        ee = 2 * l + e
                        qn = ((u0 * (c00 if e == 0 else c01) + u1 * (c10 if e == 0 else c11))
                              + a_i * buf[oY + 4 * (r2 + 3 + e) + l])
                        cur = (qn - chg[ee]) / dt
                        chg[ee] = qn
                        out[26 + ee] = qn
                        out[34 + ee] = cur
                        pe += (vv[v0 + ee] + vv[v1 + ee]) * cur
                    for j in range(r):
                        qd = buf[oY + 4 * (r + j) + l]
                        pde += qd * qd * damping[j]
                pe *= 0.5
                out[42] = pe
                out[43] = load_i * v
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
            for j in range(r2):
                for l in range(N_LEGS):
                    o_legs_f[lo_i + l * r2 + j] = buf[oQ + 4 * j + l]
            for l in range(N_LEGS):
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
        i0, i1, d = _claim(t, d, n_workers, m, chunk, nxt_addr)
