"""Compiled forms (numba) of the driver's loops, bit for bit the numpy code's.

The physics backends compile the motor step; what remains outside it is the slew-rate
limiter over a sampled drive (one sample after the other, vectorised only over the
outputs) and the sampling of the drives themselves (trapezoids and tables, many
elementwise passes in numpy), which the open-loop baselines and their optimisers run on
thousands of candidate drives, and the ramp driver's control period (targets, slew limit,
volts cut off: a handful of array passes on every env step). Each function here returns
None where numba is not installed, and the caller keeps its numpy code (the reference).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rate_limit_rows", "trapezoid_channels", "table_channels", "delta_channels",
           "ramp_step"]

try:
    import numba as _nb
except ImportError:  # pragma: no cover - numba is a dependency; numpy stays the fallback
    _nb = None

if _nb is not None:
    @_nb.njit(cache=True)
    def _rate_limit_rows(target, prev, max_step, out):  # pragma: no cover - compiled
        n_t, n_out = target.shape
        for k in range(n_t):
            for j in range(n_out):
                d = target[k, j] - prev[j]
                m = max_step[j]
                # np.clip(d, -m, m) = minimum(maximum(d, -m), m), in that order; a NaN
                # d fails both comparisons and passes through, as in numpy
                if d < -m:
                    d = -m
                if d > m:
                    d = m
                prev[j] = prev[j] + d
                out[k, j] = prev[j]

    @_nb.njit(cache=True)
    def _mod1(x):  # pragma: no cover - compiled
        # np.mod(x, 1.0), bit for bit: numpy takes fmod (exact) and adds 1 to a negative
        # remainder -g, one rounding of 1 - g; x - floor(x) is exact for x >= 0 and one
        # rounding of the same 1 - g below 0 (+0 where x is whole, as numpy)
        return x - math.floor(x)

    @_nb.njit(cache=True)
    def _clip01(x):  # pragma: no cover - compiled
        # np.clip(x, 0.0, 1.0): max(x, 0) then min(., 1), in numpy's comparisons; NaN stays
        if x != x:
            return x
        x = x if x > 0.0 else 0.0
        return x if x < 1.0 else 1.0

    @_nb.njit(cache=True)
    def _trapezoid_channels(t, freq, lag, ramp, offset, amplitude, out):  # pragma: no cover
        for i in range(t.shape[0]):
            for j in range(freq.shape[0]):
                ft = freq[j] * t[i]
                r = ramp[j]
                for c in range(4):
                    ph = _mod1(ft - lag[j, c])
                    # clip(q / r, 0, 1) is 1 where q >= r and 0 where q <= 0 (the division
                    # rounds monotonically): divide only on the ramps
                    rise = 1.0 if ph >= r else _clip01(ph / r)
                    d = ph - 0.5
                    fall = 0.0 if d <= 0.0 else (1.0 if d >= r else _clip01(d / r))
                    out[i, j, c] = offset[j] + amplitude[j] * (rise - fall)

    @_nb.njit(cache=True)
    def _table_channels(t, freq, lag, samples, out):  # pragma: no cover - compiled
        k = samples.shape[1]
        kf = float(k)
        for i in range(t.shape[0]):
            for j in range(freq.shape[0]):
                ft = freq[j] * t[i]
                for c in range(4):
                    x = _mod1(ft - lag[j, c]) * kf
                    fl = math.floor(x)
                    i0 = int(fl)  # in [0, k]: (int(fl) % k) without a division
                    if i0 >= k or i0 < 0:
                        i0 %= k
                    i1 = i0 + 1 if i0 + 1 < k else 0
                    frac = x - fl
                    out[i, j, c] = samples[j, i0] * (1.0 - frac) + samples[j, i1] * frac
    @_nb.njit(cache=True)
    def _delta_channels(phase, lags, reverse, c, offset, amplitude,
                        out):  # pragma: no cover - compiled
        r = 0.5 * (1.0 - c)
        for i in range(phase.shape[0]):
            p = -phase[i] if reverse else phase[i]
            for ch in range(4):
                ph = _mod1(p - lags[ch])
                # the lower stacks (odd channels) play the upper's shape mirrored in time
                ph = _mod1(-ph) if ch % 2 == 1 else _mod1(ph)
                a = ph / r
                b = 1.0 - (ph - r) / c
                b = b if b > 0.0 else 0.0  # np.maximum(0.0, b)
                unit = a if a < b else b  # np.minimum(a, b)
                out[i, ch] = offset + amplitude * _clip01(unit)

    @_nb.njit(cache=True)
    def _ramp_step(a, u0, vmin, half, max_dv, dv, u1, err, clipped):  # pragma: no cover
        # one flat pass over every motor and channel (C order: the loop vectorises), then
        # each row's sum of the volts cut off
        af, uf, dvf, u1f, ef = a.reshape(-1), u0.reshape(-1), dv.reshape(-1), \
            u1.reshape(-1), err.reshape(-1)
        lo = -max_dv
        for k in range(af.shape[0]):
            d = (vmin + (af[k] + 1.0) * half) - uf[k]
            x = d  # np.minimum(np.maximum(d, -max_dv), max_dv); a NaN passes through
            if x < lo:
                x = lo
            if x > max_dv:
                x = max_dv
            dvf[k] = x
            u1f[k] = uf[k] + x
            ef[k] = abs(d - x)
        # np.add.reduce over the row, in numpy's order: four terms one after the other,
        # eight as pairs of pairs
        if a.shape[1] == 8:
            for i in range(a.shape[0]):
                e = err[i]
                clipped[i] = ((e[0] + e[1]) + (e[2] + e[3])) + ((e[4] + e[5]) + (e[6] + e[7]))
        else:
            for i in range(a.shape[0]):
                e = err[i]
                clipped[i] = ((e[0] + e[1]) + e[2]) + e[3]
else:  # pragma: no cover
    _rate_limit_rows = _trapezoid_channels = _table_channels = _delta_channels = None
    _ramp_step = None


def rate_limit_rows(target: np.ndarray, prev: np.ndarray, max_step: np.ndarray):
    """out[k] = prev_k = prev_{k-1} + clip(target[k] - prev_{k-1}, -max_step, max_step) for
    target (T, K) [V] from prev (K,) [V] with max_step (K,) [V] (all float64, C order);
    None without numba."""
    if _rate_limit_rows is None:
        return None
    out = np.empty_like(target)
    _rate_limit_rows(target, prev.copy(), max_step, out)
    return out


def trapezoid_channels(t, freq, lag, ramp, offset, amplitude):
    """Channel voltages (T, n, 4) [V] of n trapezoids (frequency [Hz], lags (n, 4)
    [cycles], ramp fraction, offset [V], amplitude [V], each (n,)) at t (T,) [s], as
    :class:`~piezo_env.physics.drives.Trapezoid` computes them; None without numba."""
    if _trapezoid_channels is None:
        return None
    out = np.empty((t.shape[0], freq.shape[0], 4))
    _trapezoid_channels(*_f64(t, freq, lag, ramp, offset, amplitude), out)
    return out


def table_channels(t, freq, lag, samples):
    """Channel voltages (T, n, 4) [V] of n tables (frequency [Hz], lags (n, 4) [cycles],
    samples (n, K) [V]) at t (T,) [s], as :class:`~piezo_env.physics.drives.WaveformTable`
    computes them; None without numba."""
    if _table_channels is None:
        return None
    out = np.empty((t.shape[0], freq.shape[0], 4))
    _table_channels(*_f64(t, freq, lag, samples), out)
    return out


def delta_channels(phase, lags, reverse: bool, contact_fraction: float, offset: float,
                   amplitude: float):
    """Channel voltages (P, 4) [V] of a Delta table at table phases ``phase`` (P,)
    [cycles] with channel ``lags`` (4,) [cycles], played backwards where ``reverse``, as
    ``Delta.channels_at_phase`` computes them; None without numba."""
    if _delta_channels is None:
        return None
    ph, lg = _f64(phase, lags)
    out = np.empty((ph.shape[0], 4))
    _delta_channels(ph, lg, bool(reverse), float(contact_fraction), float(offset),
                    float(amplitude), out)
    return out


def ramp_step(a: np.ndarray, u0: np.ndarray, vmin: float, half: float, max_dv: float):
    """The ramp driver's control period for actions a (M, C) in [-1, 1] from outputs u0
    (M, C) [V], both float64 in C order, C = 4 or 8: (dv, u0 + dv, volts cut off (M,)) with
    target = vmin + (a + 1) half [V] and dv = clip(target - u0, -max_dv, max_dv), as
    :meth:`~piezo_env.physics.driver.RampPlayer.ramp` computes them; None without numba."""
    if _ramp_step is None:
        return None
    e = np.empty
    dv, u1, clipped = e(a.shape), e(a.shape), e(a.shape[0])
    _ramp_step(a, u0, vmin, half, max_dv, dv, u1, e(a.shape), clipped)
    return dv, u1, clipped


def _f64(*arrays):
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)
