"""Microstep playback of a waveform table, and park: how a PMD401-class driver moves the legs.

A closed-loop PiezoLEGS driver of the PMD401 class does not pick a cycle frequency and play
whole cycles (:class:`~piezo_env.physics.driver.CyclePlayer`): it keeps a position in a
waveform table, counted in microsteps, 8192 of them per full step (one full step = one drive
cycle of the legs), and moves that position at a commanded microstep rate. The rate is
signed: a negative rate plays the table backwards and the motor walks the other way. The
electrode voltages are the table's channels at the current phase, (position mod 8192) /
8192, through the same output stage as every other drive (voltage range, slew limit
current_limit / channel capacitance). The tables are :class:`~piezo_env.physics.drives.Rhomb`
(top speed) and :class:`~piezo_env.physics.drives.Delta` (smooth, linear motion); any
:class:`~piezo_env.physics.drives.PeriodicDrive` can be played.

"Park" takes every electrode to 0 V under the slew limit: the legs, preloaded against the
rod, then hold it by friction with no power.

Everything is vectorised over a leading motor axis (N,); the slew limit, sequential in
time, runs through the driver's (compiled) rate limiter.
docs/drive_modes.md describes the modes and how a closed-loop controller uses them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .driver import DriverLimits, rate_limit
from .drives import PeriodicDrive

__all__ = ["MICROSTEPS_PER_STEP", "OUTPUT_SUBSTEPS", "MicrostepPlayer", "table_channels"]

MICROSTEPS_PER_STEP = 8192
"""Microsteps per full step (one table cycle) of a PMD401-class driver."""

OUTPUT_SUBSTEPS = 8
"""Samples of the slew-limited outputs per physics step (:class:`MicrostepPlayer`)."""


def table_channels(drive: PeriodicDrive, phase) -> np.ndarray:
    """Channel voltages [V] (..., 4) of ``drive`` at table phase ``phase`` [cycles] (the
    phase of channel A upper; the other channels with the drive's lags). Drives with a
    ``channels_at_phase`` method (Rhomb, Delta) are evaluated at the phase directly; any
    other periodic drive at t = phase / frequency."""
    at = getattr(drive, "channels_at_phase", None)
    if at is not None:
        return at(phase)
    return drive.channels(np.asarray(phase, float) / drive.frequency)


def _positive(name: str, value, hi: float) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} = {value!r} is invalid: it must be a real number in "
                        f"(0, {hi:g}]")
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v <= hi):
        raise ValueError(f"{name} = {value!r} is outside the allowed range (0, {hi:g}]")
    return v


def _count(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} = {value!r} is invalid: it must be an integer in "
                        f"[{lo}, {hi}]")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo}, {hi}]")
    return int(value)


def _per_motor(name: str, value, n: int | None = None) -> np.ndarray:
    a = np.asarray(value, float)
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = "(N,)" if n is None else f"({n},)"
        raise ValueError(f"{name} must be an array of shape {want} (one per motor), got "
                         f"shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


@dataclass(frozen=True)
class MicrostepPlayer:
    """Plays a waveform table at a commanded microstep rate, slew-limited.

    Per control period T of n physics substeps, motor i's table position advances by
    r_i T / n microsteps each substep. The outputs follow the table on a grid K =
    ``output_substeps`` times finer than the physics step: at each of the n K sample
    points the channel targets are the table at phase (p mod M) / M (M =
    ``microsteps_per_step``), clipped to the voltage range, and each output moves towards
    its target by at most ``slew_rate`` T / (n K). The physics gets the outputs at the
    substep boundaries (every K-th sample), with linear ramps between them.

    Why the finer grid: near the cap the Delta table asks for 360 V/ms on its rising
    edges, three times the 100 mA slew limit, so the outputs slew most of the time and
    where they catch up with the table decides the gait. Sampled only at the 12.5 us
    physics step, the catch-up times are off by up to a step, and the rod's speed at the
    largest rates does not converge as the step is halved (8.6 mm/s at 12.5 us, 1.2 mm/s
    at 3.1 us, for the largest rate at 0 N). On a grid of 12.5 us / 8 the speeds at 12.5 us
    agree with those at 3.125 us to within 1 % of the top speed at actions 0.9, 0.97, 0.98
    and 1.0 (0 and 4 N); on the cliff between 0.985 and 0.995, where the gait collapses,
    its position moves by about 0.005 with the step (docs/drive_modes.md, "Near the cap")."""

    limits: DriverLimits
    slew_rate: float
    """Largest |dV/dt| of an output [V/s] (``limits.slew_rate(params)``)."""
    drive: PeriodicDrive
    """The waveform table (Rhomb, Delta, or any periodic drive; its frequency is unused)."""
    microsteps_per_step: int = MICROSTEPS_PER_STEP
    """Microsteps per full step (one table cycle), [1, 2**24]."""
    output_substeps: int = OUTPUT_SUBSTEPS
    """K, samples of the slew-limited outputs per physics substep, [1, 1024]."""

    def __post_init__(self):
        if not isinstance(self.limits, DriverLimits):
            raise TypeError(f"limits must be a DriverLimits, got {type(self.limits).__name__}")
        object.__setattr__(self, "slew_rate", _positive("slew_rate", self.slew_rate, 1e12))
        if not isinstance(self.drive, PeriodicDrive):
            raise TypeError(f"drive must be a PeriodicDrive (e.g. Rhomb or Delta), got "
                            f"{type(self.drive).__name__}")
        object.__setattr__(self, "microsteps_per_step",
                           _count("microsteps_per_step", self.microsteps_per_step, 1, 2**24))
        object.__setattr__(self, "output_substeps",
                           _count("output_substeps", self.output_substeps, 1, 1024))

    @property
    def max_rate(self) -> float:
        """Largest |microstep rate| [microsteps/s]: max_frequency x microsteps_per_step."""
        return self.limits.max_frequency * self.microsteps_per_step

    def clip_rate(self, rate) -> tuple[np.ndarray, np.ndarray]:
        """Rates (N,) [microsteps/s] -> (rates clipped to +-max_rate, |rate cut off|)."""
        r = _per_motor("rate", rate)
        rc = np.clip(r, -self.max_rate, self.max_rate)
        return rc, np.abs(r - rc)

    def phase(self, position) -> np.ndarray:
        """Table phase in [0, 1) of table positions [microsteps]."""
        m = self.microsteps_per_step
        return np.mod(np.asarray(position, float), m) / m

    def targets(self, position) -> np.ndarray:
        """Channel targets [V] (..., 4) at table positions (...) [microsteps], clipped to the
        driver's voltage range (before the slew limit)."""
        v = table_channels(self.drive, self.phase(position))
        return np.clip(v, self.limits.voltage_min, self.limits.voltage_max)

    def play(self, rate, position, u0, period: float, substeps: int):
        """One control period.

        rate (N,) [microsteps/s, signed], position (N,) [microsteps, unwrapped], outputs
        u0 (N, 4) [V] -> (volts at the substep boundaries (substeps + 1, N, 4) [V], volts[0]
        = u0; new position (N,) = position + r T with r the clipped rate; volts cut off by
        the slew limit, summed over the channels and averaged over the substeps (N,);
        rate cut off by the cap |r| <= max_rate (N,) [microsteps/s]).

        Map channels to the eight electrodes with
        :func:`~piezo_env.physics.drives.channels_to_electrodes`.
        """
        period = _positive("period", period, 1e3)
        n = _count("substeps", substeps, 1, 100000)
        r, cut = self.clip_rate(rate)
        p = _per_motor("position", position, r.shape[0])
        u = np.asarray(u0, float)
        if u.shape != (r.shape[0], 4):
            raise ValueError(f"u0 must have shape ({r.shape[0]}, 4), got {u.shape}")
        k = self.output_substeps
        m = n * k
        step = r * (period / m)  # microsteps per output sample
        lim = self.slew_rate * period / m
        tgt = self.targets(p[None, :] + step[None, :] * np.arange(1, m + 1)[:, None])
        path = rate_limit(tgt, lim, v0=u)  # sequential in time; compiled for large runs
        volts = np.empty((n + 1, *u.shape))
        volts[0] = u
        volts[1:] = path[k - 1::k]
        clipped = np.abs(tgt[k - 1::k] - volts[1:]).sum(axis=2).sum(axis=0)
        return volts, p + r * period, clipped / n, cut

    def park(self, u0, period: float, substeps: int):
        """Park: every output ramps to 0 V (clipped into the voltage range if 0 V lies
        outside it) under the slew limit, over one control period.

        u0 (N, 4) [V] -> (volts at the substep boundaries (substeps + 1, N, 4), outputs at
        the end (N, 4), parked (N,): every output at the park voltage). A motor needs
        ceil(max |u0| / (slew_rate dt)) substeps of dt to park; call again until parked.
        """
        period = _positive("period", period, 1e3)
        n = _count("substeps", substeps, 1, 100000)
        u = np.asarray(u0, float)
        if u.ndim != 2 or u.shape[1] != 4:
            raise ValueError(f"u0 must have shape (N, 4), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("u0 must be finite")
        zero = min(max(0.0, self.limits.voltage_min), self.limits.voltage_max)
        lim = self.slew_rate * period / n
        volts = np.empty((n + 1, *u.shape))
        volts[0] = u
        for j in range(n):  # lands exactly on the park voltage
            d = zero - u
            u = np.where(np.abs(d) <= lim, zero, u + np.sign(d) * lim)
            volts[j + 1] = u
        return volts, u, np.all(u == zero, axis=1)
