"""Serialisable open-loop drives and the parametrisations the baselines' optimisers search.

:class:`DriveSpec` is a unit shape on the four channels with phase shifts (a trapezoid, a
raised-cosine sinusoid or a waveform table); :data:`PAPER` and :data:`SINUSOID` are the
fixed baselines. The tuned trapezoid is searched as x = (frequency, ramp position, phase)
(:func:`trapezoid_spec`), the optimised waveforms as x = (frequency, phase, Fourier
coefficients of three harmonics) sampled into a table (:func:`table_spec`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from piezo_env.physics import DEFAULT_DT, MotorParams, Sinusoid, Trapezoid, WaveformTable
from piezo_env.physics.driver import DriverLimits, sample_drives

__all__ = ["DriveSpec", "PAPER", "SINUSOID", "drive_voltages", "HARMONICS", "trapezoid_spec",
    "trapezoid_x", "trapezoid_bounds", "fourier_table", "table_spec", "table_bounds",
    "fit_table_x", "sampled_table"]

# --------------------------------------------------------------------------- drive specs


@dataclass(frozen=True)
class DriveSpec:
    """A serialisable open-loop drive: a unit shape on the four channels with phase shifts."""

    kind: str
    """'trapezoid', 'sinusoid' or 'table'."""
    frequency: float
    """Cycle frequency [Hz]."""
    phase_shift_deg: float = 90.0
    """Lag of the lower stack behind the upper [deg] (reversed when lowering)."""
    pair_shift_deg: float = 180.0
    """Lag of pair B behind pair A [deg]."""
    ramp_fraction: float = 0.25
    """Trapezoid ramps, fraction of a cycle."""
    samples: tuple = ()
    """Table voltages [V] of one cycle (kind 'table')."""

    def to_drive(self, direction: str, limits: DriverLimits):
        """The physics-core drive object."""
        common = dict(frequency=self.frequency, phase_shift_deg=self.phase_shift_deg,
                      pair_shift_deg=self.pair_shift_deg, direction=direction)
        if self.kind == "trapezoid":
            return Trapezoid(**common, amplitude=limits.span, offset=limits.voltage_min,
                             ramp_fraction=self.ramp_fraction)
        if self.kind == "sinusoid":
            return Sinusoid(**common, amplitude=limits.span, offset=limits.voltage_min)
        if self.kind == "table":
            return WaveformTable(**common, samples=np.asarray(self.samples, float))
        raise ValueError(f"unknown drive kind {self.kind!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["samples"] = [float(x) for x in self.samples]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DriveSpec:
        d = dict(d)
        d["samples"] = tuple(d.get("samples", ()))
        return cls(**d)


PAPER = DriveSpec("trapezoid", 925.0, 90.0, 180.0, 0.25)
SINUSOID = DriveSpec("sinusoid", 925.0, 90.0, 180.0)


def drive_voltages(specs, direction: str, limits: DriverLimits, params: MotorParams,
                   n_steps: int, dt: float = DEFAULT_DT) -> np.ndarray:
    """Channel voltages (n_steps + 1, M, 4) [V] at t = k dt of M drives through the driver
    (clipped, slew-limited, from 0 V as the env starts)."""
    return sample_drives([s.to_drive(direction, limits) for s in specs], limits, params,
                         n_steps, dt)


# --------------------------------------------------------------------------- parametrisations


HARMONICS = 3


def trapezoid_spec(x, limits: DriverLimits, params: MotorParams) -> DriveSpec:
    """x = (frequency [Hz], u in [0, 1], phase [deg]); the ramp fraction runs from the slew
    limit's minimum (u = 0) to 0.5 (u = 1)."""
    f, u, ph = float(x[0]), float(np.clip(x[1], 0, 1)), float(x[2])
    r_min = min(0.5, limits.span * f / limits.slew_rate(params) * (1 + 1e-6))
    r_min = max(r_min, 0.02)
    return DriveSpec("trapezoid", f, ph, 180.0, min(0.5, r_min + u * (0.5 - r_min)))


def trapezoid_x(spec: DriveSpec, limits: DriverLimits, params: MotorParams) -> np.ndarray:
    r_min = min(0.5, limits.span * spec.frequency / limits.slew_rate(params) * (1 + 1e-6))
    r_min = max(r_min, 0.02)
    u = 0.0 if r_min >= 0.5 else (spec.ramp_fraction - r_min) / (0.5 - r_min)
    return np.array([spec.frequency, float(np.clip(u, 0, 1)), spec.phase_shift_deg])


def trapezoid_bounds(limits: DriverLimits, f_min: float):
    return [(f_min, limits.max_frequency), (0.0, 1.0), (0.0, 180.0)]


def fourier_table(coef, k: int, limits: DriverLimits) -> np.ndarray:
    """Table of k samples: clip(c0 + a1 cos + sum_{n>=2} (a_n cos + b_n sin), range)."""
    c0, a1 = coef[0], coef[1]
    cos, sin = _harmonics(int(k))
    v = c0 + a1 * cos[1]
    rest = coef[2:]
    for n in range(2, HARMONICS + 1):
        a, b = rest[2 * (n - 2)], rest[2 * (n - 2) + 1]
        v = v + a * cos[n] + b * sin[n]
    return np.clip(v, limits.voltage_min, limits.voltage_max)


@lru_cache(maxsize=8)
def _harmonics(k: int) -> tuple[np.ndarray, np.ndarray]:
    """cos(n phi), sin(n phi) at the k table phases phi = 2 pi j / k, rows n = 0 ..
    HARMONICS (k,) each, read-only."""
    ph = 2 * np.pi * np.arange(k) / k
    n_ph = np.arange(HARMONICS + 1)[:, None] * ph
    cos, sin = np.cos(n_ph), np.sin(n_ph)
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


def table_spec(x, limits: DriverLimits, k: int) -> DriveSpec:
    """x = (frequency, phase, c0, a1, a2, b2, a3, b3) -> a table drive."""
    return DriveSpec("table", float(x[0]), float(x[1]), 180.0, 0.25,
                     tuple(float(v) for v in fourier_table(x[2:], k, limits)))


def table_bounds(limits: DriverLimits, f_min: float):
    s = limits.span
    c = [(limits.voltage_min - 0.5 * s, limits.voltage_max + 0.5 * s), (0.0, 1.5 * s)]
    for n in range(2, HARMONICS + 1):
        c += [(-s / n, s / n)] * 2
    return [(f_min, limits.max_frequency), (0.0, 180.0)] + c


def fit_table_x(spec: DriveSpec, direction: str, limits: DriverLimits, k: int) -> np.ndarray:
    """Least-squares Fourier parameters approximating a drive's unit shape (for a start)."""
    drv = spec.to_drive(direction, limits)
    # a table's phase is arbitrary: shift the shape so its fundamental is a cosine
    phi = np.arange(256) / 256
    v = np.clip(drv.voltage(phi), limits.voltage_min, limits.voltage_max)
    c1 = np.exp(-2j * np.pi * phi) @ v
    shift = np.angle(c1) / (2 * np.pi)
    v = np.clip(drv.voltage(np.mod(phi + shift, 1.0)), limits.voltage_min, limits.voltage_max)
    cols = [np.ones_like(phi), np.cos(2 * np.pi * phi)]
    for n in range(2, HARMONICS + 1):
        cols += [np.cos(2 * np.pi * n * phi), np.sin(2 * np.pi * n * phi)]
    coef, *_ = np.linalg.lstsq(np.stack(cols, 1), v, rcond=None)
    x = np.concatenate([[spec.frequency, spec.phase_shift_deg], coef])
    b = np.array(table_bounds(limits, 1.0))
    return np.clip(x, b[:, 0], b[:, 1])


def sampled_table(spec: DriveSpec, limits: DriverLimits, k: int) -> DriveSpec:
    """A drive's unit shape sampled at the table's k phases, as a table drive."""
    drv = spec.to_drive("lift", limits)
    v = np.clip(drv.voltage(np.arange(k) / k), limits.voltage_min, limits.voltage_max)
    return DriveSpec("table", spec.frequency, spec.phase_shift_deg, spec.pair_shift_deg,
                     0.25, tuple(float(x) for x in v))
