"""Compiled forms (numba) of the driver's sequential loops, bit for bit the numpy code's.

The physics backends compile the motor step; what remains sequential outside it is the
slew-rate limiter over a sampled drive (one sample after the other, vectorised only over
the outputs), which the open-loop baselines and their optimisers run on thousands of
candidate drives. Each function here returns None where numba is not installed, and the
caller keeps its numpy loop (the reference).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rate_limit_rows"]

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
else:  # pragma: no cover
    _rate_limit_rows = None


def rate_limit_rows(target: np.ndarray, prev: np.ndarray, max_step: np.ndarray):
    """out[k] = prev_k = prev_{k-1} + clip(target[k] - prev_{k-1}, -max_step, max_step) for
    target (T, K) [V] from prev (K,) [V] with max_step (K,) [V] (all float64, C order);
    None without numba."""
    if _rate_limit_rows is None:
        return None
    out = np.empty_like(target)
    _rate_limit_rows(target, prev.copy(), max_step, out)
    return out
