"""The numba kernel's contact solves, one motor at a time (inlined into
:func:`.numba_kernel._motors`): the normal-load sharing among the four legs and the three
implicit friction solves of one step, each the numpy reference's arithmetic
(:mod:`.numpy_backend`) on the kernel's scratch arrays (4 legs, or 8 and 16 breakpoints).

Each solve takes the legs' normal forces ``normal`` [N] and free tip velocities ``w``
[m/s], the rod's velocity at the start of the step ``v`` and its known half ``v_half``
[m/s], ``gg`` = dt / (2 m) [s/kg], the load [N] and the step's transverse mobility ``h``
[s/kg]; it writes each leg's friction ``fric`` [N] and end-of-step slip ``vs_lin``
[m/s] and returns the rod's new velocity [m/s].
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..kernel import N_LEGS
from .numba_ir import _call_eval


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
def _share_load(a_free, srt, normal, pre_k, kc):
    """normal[l] [N]: the preload shared by the sorted-prefix rule among the legs' free
    axial tips a_free [m] (srt: scratch of 4); pre_k = preload / contact stiffness [m],
    kc the contact's step stiffness [N/m]."""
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


@nb.njit(cache=True, inline="always")
def _solve_stick(stk, normal, w, z, fric, vs_lin, v, v_half, gg, load_i, h, dt, stateful,
                 zc, kb, muc, mub, s0b, ke):
    """The exact solve of a law with a stick level (numpy_backend._solve_stick); stk: the
    legs' nodes and breakpoints (14 x 4); z: the elastic-plastic contact states [m]
    (stateful: updated), zc their yield [m]; (kb, mub, muc, s0b) the law's band, ke its
    step stiffness."""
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
        elif b_lo == g_lo and b_hi == g_hi:
            break  # no breakpoint lies between the two: the bracket is final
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
    return v_new


@nb.njit(cache=True, inline="always")
def _solve_saturated(normal, w, fric, vs_lin, fmax, half, bp, dsl, bs, ds, sl, rr, v_half,
                     gg, load_i, h, mub, kb):
    """The exact saturated solve of a piecewise-linear law without a stick level (band
    slope kb, saturation mub): rho(v) is piecewise linear and increasing; fmax, half and
    the 8-wide bp, dsl, bs, ds, sl, rr are scratch."""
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
    return v_new


@nb.njit(cache=True, inline="always")
def _solve_newton(normal, w, vs, z, fric, vs_lin, alpha, gamma, lo, v, v_half, gg, load_i, h,
                  dt, n_newton, margin, law_eval, p_addr, lo_addr):
    """The safeguarded Newton of a smooth law on its linearisation (Sherman-Morrison over
    the legs), through the law's compiled callback law_eval (parameters at p_addr, its
    outputs in lo at lo_addr); vs: the slips it iterates on, z the law's states (updated
    at the end)."""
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
    return v_new
