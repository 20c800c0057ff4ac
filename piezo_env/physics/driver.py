"""The driver model: what a PiezoLEGS driver can put on the electrodes, for every drive.

One model serves the learned policies and every engineered drive (the env, the baselines,
waveform export and replay, evaluation, the bound study):

* voltages are clipped to [voltage_min, voltage_max];
* each output is slew-limited, |dV/dt| <= current_limit / channel_capacitance: a channel
  drives two stacks in parallel, and the capacitance is the model's free channel
  capacitance (:attr:`MotorParams.channel_capacitance`); with 100 mA into ~0.79 uF that is
  ~127 V/ms;
* a drive cycle is at most ``max_frequency`` (2500 Hz by default, a PMD301-class driver).

Voltages move by linear ramps between physics-step boundaries. A drive is played in one of
two ways: :class:`RampPlayer` ramps each output towards a target over a control period
(the env's channels and electrodes modes); :class:`CyclePlayer` plays one cycle of a
sampled table at a chosen frequency with the channel lags, slew-limited at every physics
step (the env's waveform mode, as a driver plays its waveform tables); periodic drives are
sampled by :func:`sample_drives`. Channels are (A upper, A lower, B upper, B lower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from . import compiled
from .drives import PeriodicDrive, batch_channels
from .kernel import Ramp
from .params import MotorParams
from .scalars import const

__all__ = [
    "DriverLimits",
    "RampPlayer",
    "CyclePlayer",
    "rate_limit",
    "limit_targets",
    "sample_drives",
    "action_to_voltage",
]


@dataclass(frozen=True)
class DriverLimits:
    """The driver's limits (the env keyword arguments of the same names)."""

    voltage_min: float = 0.0
    """Lowest output voltage [V], [-100, 100], below voltage_max."""
    voltage_max: float = 24.0
    """Highest output voltage [V], [-100, 100]."""
    current_limit: float = 0.1
    """Peak channel current [A], [1e-4, 10]; with the channel capacitance it sets the slew
    limit."""
    max_frequency: float = 2500.0
    """Highest drive-cycle frequency [Hz], [1, 20000]."""

    def __post_init__(self):
        for name, lo, hi in (("voltage_min", -100.0, 100.0), ("voltage_max", -100.0, 100.0),
                             ("current_limit", 1e-4, 10.0), ("max_frequency", 1.0, 20000.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name} = {v!r} is invalid: it must be a number in [{lo:g}, "
                                f"{hi:g}]")
            if not (math.isfinite(float(v)) and lo <= float(v) <= hi):
                raise ValueError(f"{name} = {v!r} is outside the allowed range [{lo:g}, {hi:g}]")
            object.__setattr__(self, name, float(v))
        if not self.voltage_min < self.voltage_max:
            raise ValueError(f"voltage_min = {self.voltage_min!r} V must be below voltage_max "
                             f"= {self.voltage_max!r} V")

    @classmethod
    def from_kwargs(cls, kwargs: dict) -> DriverLimits:
        """The limits named in ``kwargs`` (other keys ignored; defaults where absent)."""
        names = ("voltage_min", "voltage_max", "current_limit", "max_frequency")
        return cls(**{k: kwargs[k] for k in names if kwargs.get(k) is not None})

    def slew_rate(self, params: MotorParams) -> float:
        """Largest |dV/dt| of an output [V/s]: current_limit / channel capacitance."""
        return self.current_limit / params.channel_capacitance

    @property
    def span(self) -> float:
        """voltage_max - voltage_min [V]."""
        return self.voltage_max - self.voltage_min


_new = tuple.__new__  # (a named tuple without its constructor's checks)
_F64 = np.dtype(np.float64)


def action_to_voltage(a, limits: DriverLimits) -> np.ndarray:
    """Map actions in [-1, 1] linearly onto [voltage_min, voltage_max] [V]."""
    return limits.voltage_min + (a + 1.0) * (0.5 * limits.span)


COMPILED_MIN_SIZE = 256
"""Sampled drives of at least this many values go through the compiled limiter
(:mod:`piezo_env.physics.compiled`, the same arithmetic); smaller ones through the numpy
loop."""


def rate_limit(target: np.ndarray, max_step, v0: np.ndarray | None = None) -> np.ndarray:
    """Rate limiter on sampled voltages (T, ...): each sample moves from the previous one
    by at most ``max_step`` [V] towards its target; the first starts from ``v0`` (default:
    the first target)."""
    prev = target[0] if v0 is None else np.broadcast_to(v0, target.shape[1:]).astype(float)
    if target.size >= COMPILED_MIN_SIZE and target.dtype == _F64:
        shape = target.shape
        k = int(np.prod(shape[1:], dtype=np.int64))
        steps = np.broadcast_to(np.asarray(max_step, float), shape[1:])
        out = compiled.rate_limit_rows(
            np.ascontiguousarray(target).reshape(shape[0], k),
            np.ascontiguousarray(prev, dtype=float).reshape(k),
            np.ascontiguousarray(steps).reshape(k))
        if out is not None:
            return out.reshape(shape)
    out = np.empty_like(target)
    prev = prev + np.clip(target[0] - prev, -max_step, max_step)
    out[0] = prev
    for k in range(1, target.shape[0]):  # sequential by nature; vectorised over outputs
        prev = prev + np.clip(target[k] - prev, -max_step, max_step)
        out[k] = prev
    return out


def limit_targets(target: np.ndarray, limits: DriverLimits, params: MotorParams,
                  dt: float, v0=0.0) -> np.ndarray:
    """Target voltages (T, ...) at t = k dt through the driver: clipped to the voltage range
    and slew-limited from ``v0`` (0 V: the env starts there)."""
    target = np.clip(target, limits.voltage_min, limits.voltage_max)
    v0 = np.broadcast_to(np.asarray(v0, float), target.shape[1:])
    return rate_limit(target, limits.slew_rate(params) * dt, v0=v0)


def sample_drives(drives: list[PeriodicDrive], limits: DriverLimits, params: MotorParams,
                  n_steps: int, dt: float) -> np.ndarray:
    """Channel voltages (n_steps + 1, M, 4) [V] at t = k dt of M periodic drives through
    the driver (:func:`limit_targets`, from 0 V)."""
    t = np.arange(n_steps + 1) * dt
    return limit_targets(batch_channels(drives, t), limits, params, dt)


@dataclass(frozen=True)
class RampPlayer:
    """Each output ramps linearly from its present voltage towards a target over one
    control period of ``substeps`` physics steps, slew-limited (channels / electrodes)."""

    limits: DriverLimits
    slew_rate: float
    """Largest |dV/dt| [V/s]."""
    control_period: float
    """Duration of one ramp [s]."""
    substeps: int
    """Physics steps per control period."""

    def __post_init__(self):
        # ramp()'s constants (:mod:`.scalars`): 1, span / 2, voltage_min, -max_dv, max_dv
        object.__setattr__(self, "_consts", tuple(
            const(x) for x in (1.0, 0.5 * self.limits.span, self.limits.voltage_min,
                               -self.max_dv, self.max_dv)))
        # the compiled ramp's: voltage_min, span / 2, max_dv
        object.__setattr__(self, "_scalars", (float(self.limits.voltage_min),
                                              float(0.5 * self.limits.span),
                                              float(self.max_dv)))

    @property
    def max_dv(self) -> float:
        """Largest voltage change over one control period [V]."""
        return self.slew_rate * self.control_period

    def ramp(self, a: np.ndarray, u0: np.ndarray, copies: int = 1):
        """Actions a (M, C) in [-1, 1] and outputs u0 (M, C) [V] -> (the period's
        :class:`~piezo_env.physics.kernel.Ramp`, outputs at the end (M, C), volts cut off
        by the slew limit (M,)). ``copies`` k > 1: the ramp's voltages come out k times side
        by side (the env's wiring feeds each channel to two legs); a backend's ``run``
        takes the ramp itself."""
        if a.dtype is _F64 and u0.dtype is _F64 and a.shape[1] in (4, 8) \
                and a.flags.c_contiguous and u0.flags.c_contiguous:
            out = compiled.ramp_step(a, u0, self._scalars[0], self._scalars[1],
                                     self._scalars[2])
            if out is not None:  # (the same arithmetic, compiled: bit for bit)
                dv, u1, clipped = out
                return _new(Ramp, (u0, dv, self.substeps, copies)), u1, clipped
        one, half, vmin, neg_step, step = self._consts
        if a.dtype is _F64:
            target = vmin + (a + one) * half  # action_to_voltage(a, self.limits)
        else:  # (float32 actions stay float32 there, as Python floats leave them)
            target = action_to_voltage(a, self.limits)
        d = target - u0
        dv = np.minimum(np.maximum(d, neg_step), step)  # np.clip, with less overhead
        clipped = np.add.reduce(np.abs(d - dv), 1)  # (target - u0 - dv).sum(axis=1)
        return _new(Ramp, (u0, dv, self.substeps, copies)), u0 + dv, clipped

    def play(self, a: np.ndarray, u0: np.ndarray, copies: int = 1):
        """Actions a (M, C) in [-1, 1] and outputs u0 (M, C) [V] -> (voltages at the
        substep boundaries (substeps + 1, M, copies C) [V], outputs at the end (M, C),
        volts cut off by the slew limit (M,)): :meth:`ramp`, its voltages spelled out."""
        ramp, u1, clipped = self.ramp(a, u0, copies)
        return ramp.voltages(), u1, clipped


@lru_cache(maxsize=16)
def _cycle_interp(k: int, steps: int, direction: str):
    """Table indices and weights of each channel at the end of each physics step of a
    cycle, (steps, 4) each: linear, periodic, with the channel lags of
    :class:`PeriodicDrive`."""
    phases = PeriodicDrive(frequency=1.0, direction=direction).channel_phases(
        np.arange(1, steps + 1) / steps
    )
    x = phases * k
    fl = np.floor(x)
    i0 = fl.astype(np.intp) % k
    frac = x - fl
    return i0, (i0 + 1) % k, 1.0 - frac, frac


@dataclass(frozen=True)
class CyclePlayer:
    """One drive cycle per action: a[0] picks one of the log-spaced frequencies, a[1:] is
    the K-sample table, played on the four channels with the lower stack lagging the upper
    by 90 deg and pair B lagging pair A by 180 deg (stack lag reversed when lowering), over
    ``steps_per_cycle`` physics steps of 1 / (f steps_per_cycle), slew-limited per step."""

    limits: DriverLimits
    slew_rate: float
    """Largest |dV/dt| [V/s]."""
    frequency_grid: tuple
    """The cycle frequencies [Hz], ascending, each <= limits.max_frequency."""
    samples: int
    """K, samples of the table."""
    steps_per_cycle: int
    direction: Literal["lift", "lower"] = "lift"

    @property
    def grid(self) -> np.ndarray:
        return np.asarray(self.frequency_grid)

    @property
    def step_durations(self) -> np.ndarray:
        """Physics step [s] at each frequency level, (levels,)."""
        return 1.0 / (self.grid * self.steps_per_cycle)

    def level(self, a0: np.ndarray) -> np.ndarray:
        """Frequency level (index into the grid) of a[0] in [-1, 1], (M,)."""
        n = len(self.frequency_grid)
        return np.rint((a0 + 1.0) * 0.5 * (n - 1)).astype(np.intp)

    def targets(self, a: np.ndarray) -> np.ndarray:
        """Channel targets [V] at the end of each physics step of the cycle, before the
        slew limit: (M, steps_per_cycle, 4)."""
        table = action_to_voltage(a[:, 1:], self.limits)  # (M, K)
        i0, i1, w0, w1 = _cycle_interp(self.samples, self.steps_per_cycle, self.direction)
        return table[:, i0] * w0 + table[:, i1] * w1

    def play(self, a: np.ndarray, u0: np.ndarray):
        """Actions a (M, K+1) in [-1, 1], outputs u0 (M, 4) [V] -> (voltages at the step
        boundaries (steps_per_cycle + 1, M, 4) [V], frequency level (M,), volts cut off by
        the slew limit per step, mean over the cycle (M,))."""
        level = self.level(a[:, 0])
        targets = self.targets(a)
        lim = (self.slew_rate * self.step_durations[level])[:, None]
        s = self.steps_per_cycle
        volts = np.empty((s + 1, *u0.shape))
        volts[0] = u = u0
        clipped = np.zeros(u0.shape[0])
        for j in range(s):  # the slew limit is sequential; vectorised over motors
            tgt = targets[:, j]
            u = u + np.clip(tgt - u, -lim, lim)
            clipped += np.abs(tgt - u).sum(axis=1)
            volts[j + 1] = u
        return volts, level, clipped / s
