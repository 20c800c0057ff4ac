"""Sensors: counter-based noise (the same numbers whatever the batch or the step order), and
the linear encoder a closed-loop driver reads.

``counter_normal(key, counter)`` draws one standard normal per (key, counter) pair with
splitmix64 and Box-Muller, so motor i's noise at step k does not depend on how many motors
are stepped together or on the order of resets.

:class:`Encoder` models a quantising linear encoder on the rod (by default 1.22 nm per
count, the resolution of the Mercury II encoders used with PiezoMotor's PMD401 driver),
with optional Gaussian position noise before quantisation and a latency of whole control
periods. Its state is explicit (:class:`EncoderState`, batched over N motors) so an env core
holding N motors can reset and read it like the rest of its arrays.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["counter_normal", "Encoder", "EncoderState", "count_velocity"]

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


def _real(name: str, value, lo: float, hi: float) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} = {value!r} is invalid: it must be a real number in "
                        f"[{lo:g}, {hi:g}]")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo:g}, {hi:g}]")
    return v


@dataclass(frozen=True)
class EncoderState:
    """The readings an encoder has taken and not yet reported, for N motors.

    ``buffer`` (N, latency + 1) int64 is a ring of the last latency + 1 counts, shared head:
    ``head`` is the column of the newest. Treat it as a value: :meth:`Encoder.reset` and
    :meth:`Encoder.read` return a new state and never change the one passed in.
    """

    buffer: np.ndarray
    head: int = 0

    @property
    def n(self) -> int:
        """Number of motors."""
        return self.buffer.shape[0]


@dataclass(frozen=True)
class Encoder:
    """A quantising linear encoder on the rod, batched over motors.

    A reading of true position x [m] is

        count = floor((x + noise * z) / resolution + 0.5)   (int64)

    with z a standard normal from :func:`counter_normal` (key, counter) (z = 0 when noise is
    0): rounding to the nearest count, halves rounded up (towards +inf), so count k covers
    [(k - 1/2) res, (k + 1/2) res). The count reported by :meth:`read` is the one taken
    ``latency`` calls earlier (one call per control period); right after :meth:`reset` the
    pending readings are all the noise-free count of the reset position, as of an encoder
    that sat still there.
    """

    resolution: float = 1.22e-9
    """Length of one count [m], [1e-12, 1e-3] (1.22 nm: Mercury II with the PMD401)."""
    noise: float = 0.0
    """Standard deviation of the position noise before quantisation [m], [0, 1e-3]."""
    latency: int = 0
    """Delay of a reading [whole control periods], integer in [0, 100]."""

    def __post_init__(self):
        object.__setattr__(self, "resolution", _real("resolution", self.resolution,
                                                     1e-12, 1e-3))
        object.__setattr__(self, "noise", _real("noise", self.noise, 0.0, 1e-3))
        lat = self.latency
        if isinstance(lat, (bool, np.bool_)) or not isinstance(lat, numbers.Real):
            raise TypeError(f"latency = {lat!r} is invalid: it must be an integer in [0, 100]")
        if not (math.isfinite(float(lat)) and float(lat) == int(lat) and 0 <= lat <= 100):
            raise ValueError(f"latency = {lat!r} is invalid: it must be an integer in "
                             f"[0, 100] (whole control periods)")
        object.__setattr__(self, "latency", int(lat))

    # -- counts and lengths --------------------------------------------------------------
    def quantise(self, x) -> np.ndarray:
        """Counts (int64) of positions x [m]: floor(x / resolution + 0.5), no noise."""
        x = np.asarray(x, float)
        if not np.all(np.isfinite(x)):
            raise ValueError("encoder positions must be finite")
        c = np.floor(x / self.resolution + 0.5)
        if np.any(np.abs(c) >= 2.0**62):
            raise ValueError("encoder positions are beyond the int64 count range")
        return c.astype(np.int64)

    def to_length(self, counts) -> np.ndarray:
        """Positions [m] of counts: counts x resolution."""
        return np.asarray(counts, np.int64) * self.resolution

    # -- the batched state ---------------------------------------------------------------
    def init(self, n: int, x0=0.0) -> EncoderState:
        """State of n motors, each having sat still at x0 [m] (scalar or (n,))."""
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral) or n < 0:
            raise ValueError(f"n = {n!r} must be a non-negative integer (number of motors)")
        c = np.broadcast_to(self.quantise(x0), (int(n),))
        return EncoderState(np.repeat(c[:, None], self.latency + 1, axis=1), 0)

    def reset(self, state: EncoderState, idx, x0) -> EncoderState:
        """New state with motors ``idx`` (indices or a boolean mask) restarted at x0 [m]
        (scalar or one per motor in idx): their pending readings are all count(x0)."""
        buf = state.buffer.copy()
        sel = np.atleast_1d(np.arange(state.n)[idx])
        c = np.broadcast_to(self.quantise(x0), sel.shape)
        buf[sel] = c[:, None]
        return EncoderState(buf, state.head)

    def read(self, state: EncoderState, x_true, keys=None, counters=None):
        """Take one reading of every motor and report the one taken ``latency`` calls ago.

        x_true (N,) [m]; keys (N,) uint64 and counters (N,) integers select the noise draws
        (needed when noise > 0; give the encoder a key stream of its own, not one another
        sensor draws from) -> (counts (N,) int64, new state).
        """
        x = np.asarray(x_true, float)
        if x.shape != (state.n,):
            raise ValueError(f"x_true must have shape ({state.n},), got {x.shape}")
        if self.noise > 0.0:
            if keys is None or counters is None:
                raise ValueError("keys and counters are needed when noise > 0")
            z = counter_normal(np.broadcast_to(np.asarray(keys).astype(np.uint64), x.shape),
                               np.broadcast_to(np.asarray(counters), x.shape))
            x = x + self.noise * z
        c = self.quantise(x)
        size = self.latency + 1
        head = (state.head + 1) % size
        buf = state.buffer.copy()
        buf[:, head] = c
        return buf[:, (head + 1) % size].copy(), EncoderState(buf, head)

    def velocity(self, counts_now, counts_before, elapsed: float) -> np.ndarray:
        """Velocity estimate [m/s] from two readings ``elapsed`` [s] apart
        (:func:`count_velocity` with this resolution)."""
        return count_velocity(counts_now, counts_before, self.resolution, elapsed)


def count_velocity(counts_now, counts_before, resolution: float, elapsed: float) -> np.ndarray:
    """Velocity [m/s] = (counts_now - counts_before) x resolution / elapsed.

    A backward difference over a window of ``elapsed`` seconds (e.g. w control periods):
    its quantisation step is resolution / elapsed, so a longer window resolves slower
    motion (1.22 nm over 1 ms: 1.22 um/s) at the cost of lag (about elapsed / 2).
    """
    if isinstance(elapsed, (bool, np.bool_)) or not isinstance(elapsed, numbers.Real) \
            or not (math.isfinite(float(elapsed)) and float(elapsed) > 0.0):
        raise ValueError(f"elapsed = {elapsed!r} must be a positive time [s]")
    d = np.asarray(counts_now, np.int64) - np.asarray(counts_before, np.int64)
    return d * (float(resolution) / float(elapsed))
