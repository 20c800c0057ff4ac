"""The numba kernel's entry points: the arguments checked, the tables unpacked, and the
motors run on the calling thread (``_run_serial``) or on numba's threads
(``_run_parallel``: one worker per thread, each claiming chunks of the motors). The
per-motor function they call is :func:`.numba_kernel._motors`; :mod:`.numba_backend`
calls them.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..kernel import N_ELECTRODES
from .numba_kernel import _motors, _scratch_size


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
                ramp_u0, ramp_dv, n_ramp, rtag):
    MT, tf, ti = _unpack(TB)
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs, n_ramp)
    buf = bufs[0]
    o_x, o_v, o_pdamp, energy, o_pow = sc[0], sc[1], sc[2], sc[3], sc[4:]
    o_slip, o_charge, o_cur, o_forces, o_tip = pl[3], qc[0], qc[1], ft[0], ft[1]
    _motors(0, 1, 0, 0, MT, tf, ti, volts, rate, load, preload, mass, slope, mu_max,
            scale, act, legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
            o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
            o_tip, o_cur, pl, o_pow, energy, rec, rec_off, rec_every, buf,
            ramp_u0, ramp_dv, n_ramp, rtag)


@nb.njit(cache=True, parallel=True, _nrt=False)
def _run_parallel(TB, volts, rate, load, preload, mass, slope, mu_max, scale, act,
                  legs, rod_x, rod_v, fz, slip, charge, forces, pdamp,
                  o_legs, o_fz, sc, pl, qc, ft, rec, rec_off, rec_every, bufs,
                  ramp_u0, ramp_dv, n_ramp, rtag, chunk, n_workers, nxt):
    MT, tf, ti = _unpack(TB)
    _check(volts, rate, ti[5], load, preload, mass, slope, mu_max, scale, act, legs, n_ramp)
    o_x, o_v, o_pdamp, energy, o_pow = sc[0], sc[1], sc[2], sc[3], sc[4:]
    o_slip, o_charge, o_cur, o_forces, o_tip = pl[3], qc[0], qc[1], ft[0], ft[1]
    # the motors in n_workers segments, one per worker; each worker takes chunks of its
    # own segment (counter nxt[8 s], in chunks, the caller's zeros), then of the others'
    # until none are left (_claim): a thread slowed by other work on its core takes fewer,
    # and in a balanced run every motor stays on the same thread call after call (its
    # state in that core's cache); motors are independent, so which thread runs a motor
    # does not change its result
    nxt_addr = nxt.ctypes.data
    for t in nb.prange(n_workers):
        _motors(t, n_workers, chunk, nxt_addr, MT, tf, ti, volts, rate, load, preload,
                mass, slope, mu_max, scale, act, legs, rod_x, rod_v, fz, slip, charge,
                forces, pdamp, o_legs, o_x, o_v, o_fz, o_slip, o_charge, o_forces, o_pdamp,
                o_tip, o_cur, pl, o_pow, energy, rec, rec_off, rec_every, bufs[t],
                ramp_u0, ramp_dv, n_ramp, rtag)
