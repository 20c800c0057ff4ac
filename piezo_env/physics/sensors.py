"""Sensors: counter-based noise (the same numbers whatever the batch or the step order).

``counter_normal(key, counter)`` draws one standard normal per (key, counter) pair with
splitmix64 and Box-Muller, so motor i's noise at step k does not depend on how many motors
are stepped together or on the order of resets.
"""

from __future__ import annotations

import numpy as np

__all__ = ["counter_normal"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def counter_normal(key: np.ndarray, counter: np.ndarray) -> np.ndarray:
    """Standard normal draws, one per (key, counter) pair (splitmix64 + Box-Muller)."""
    with np.errstate(over="ignore"):
        base = _splitmix64(key ^ _splitmix64(counter.astype(np.uint64) * np.uint64(2)))
        h2 = _splitmix64(base)
    u1 = ((base >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
    u2 = (h2 >> np.uint64(11)).astype(np.float64) * 2.0**-53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
