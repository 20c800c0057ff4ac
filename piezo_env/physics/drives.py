"""Drive waveforms: the paper's trapezoid, a sinusoid, and sampled tables.

A drive gives the four channel voltages [V] at times t [s]: channels are
(A upper, A lower, B upper, B lower). Pair A is legs 1 and 3, pair B legs 2 and 4
(paper: two bimorphs in phase, the other two out of phase). Within a pair the lower
stack lags the upper by ``phase_shift_deg``; pair B lags pair A by ``pair_shift_deg``.
``direction='lower'`` reverses the stack phase shift, so the rod walks the other way.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from . import compiled

CHANNELS = ("A_upper", "A_lower", "B_upper", "B_lower")
ELECTRODES = tuple(f"leg{k}_{s}" for k in (1, 2, 3, 4) for s in ("upper", "lower"))
CHANNEL_OF_ELECTRODE = np.array([0, 1, 2, 3, 0, 1, 2, 3])
"""Channel feeding each electrode (leg 1 U/L, leg 2 U/L, leg 3 U/L, leg 4 U/L)."""


def channels_to_electrodes(channels: np.ndarray) -> np.ndarray:
    """Map channel voltages (..., 4) to electrode voltages (..., 8) by the motor's wiring."""
    return np.asarray(channels)[..., CHANNEL_OF_ELECTRODE]


def electrodes_to_channels(values: np.ndarray) -> np.ndarray:
    """Sum per-electrode quantities (..., 8) (charge, current) into channels (..., 4)."""
    v = np.asarray(values)
    return v[..., 0:4] + v[..., 4:8]


def _check(name: str, value, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """A real number (int or float, not bool or str) in [lo, hi] ((lo, hi] if lo_open):
    TypeError for another kind, ValueError outside the range, naming the field."""
    rng = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"{name} = {value!r} is invalid: it must be a real number in {rng}, got "
            f"{type(value).__name__}"
        )
    value = float(value)
    inside = lo < value <= hi if lo_open else lo <= value <= hi
    if not np.isfinite(value) or not inside:
        raise ValueError(f"{name} = {value!r} is outside the allowed range {rng}")
    return value


@dataclass(frozen=True)
class PeriodicDrive:
    """Base: a periodic unit shape played on the four channels with phase shifts."""

    frequency: float = 925.0
    """Cycle frequency [Hz], (0, 1e6]."""
    phase_shift_deg: float = 90.0
    """Lag of the lower stack behind the upper within a leg [deg], [-360, 360]."""
    pair_shift_deg: float = 180.0
    """Lag of pair B behind pair A [deg] (antiphase in the paper), [-360, 360]."""
    direction: str = "lift"
    """'lift' (rod moves up, +x) or 'lower' (stack shift reversed)."""

    def __post_init__(self):
        _check("frequency", self.frequency, 0.0, 1e6, lo_open=True)
        _check("phase_shift_deg", self.phase_shift_deg, -360.0, 360.0)
        _check("pair_shift_deg", self.pair_shift_deg, -360.0, 360.0)
        if not isinstance(self.direction, str):
            raise TypeError(f"direction must be 'lift' or 'lower', got "
                            f"{type(self.direction).__name__} {self.direction!r}")
        if self.direction not in ("lift", "lower"):
            raise ValueError(f"direction must be 'lift' or 'lower', got {self.direction!r}")

    def voltage(self, phase: np.ndarray) -> np.ndarray:
        """Voltage [V] of the unit channel at cycle phase in [0, 1)."""
        raise NotImplementedError

    def channel_phases(self, t) -> np.ndarray:
        """Cycle phase of each channel at t [s], (..., 4)."""
        t = np.asarray(t, float)
        s = self.phase_shift_deg / 360.0
        if self.direction == "lower":
            s = -s
        p = self.pair_shift_deg / 360.0
        lag = np.array([0.0, s, p, p + s])
        return np.mod(self.frequency * t[..., None] - lag, 1.0)

    def channels(self, t) -> np.ndarray:
        """Channel voltages [V] at times t [s], (..., 4)."""
        return self.voltage(self.channel_phases(t))

    def electrodes(self, t) -> np.ndarray:
        """Electrode voltages [V] at times t [s], (..., 8)."""
        return channels_to_electrodes(self.channels(t))


@dataclass(frozen=True)
class Trapezoid(PeriodicDrive):
    """Paper's trapezoid (Fig. 4): rise, high, fall, low; ramps of ``ramp_fraction`` of a
    cycle each, the high and low plateaus sharing the rest equally. 0.25: four quarters."""

    amplitude: float = 24.0
    """Peak-to-low voltage [V], [0, 1000]."""
    offset: float = 0.0
    """Low level [V], [-1000, 1000]."""
    ramp_fraction: float = 0.25
    """Duration of each ramp as a fraction of the cycle, in (0, 0.5]."""

    def __post_init__(self):
        super().__post_init__()
        _check("amplitude", self.amplitude, 0.0, 1e3)
        _check("offset", self.offset, -1e3, 1e3)
        _check("ramp_fraction", self.ramp_fraction, 1e-6, 0.5)

    def voltage(self, phase):
        r = self.ramp_fraction
        rise = np.clip(phase / r, 0.0, 1.0)
        fall = np.clip((phase - 0.5) / r, 0.0, 1.0)
        return self.offset + self.amplitude * (rise - fall)

    @staticmethod
    def _channels(drives, t):
        """:meth:`channels` of n trapezoids at t (T,) [s]: (T, n, 4) [V], the same
        arithmetic (compiled where numba is installed)."""
        f, lag = _timing(drives)
        r, off, amp = (_field(drives, k) for k in ("ramp_fraction", "offset", "amplitude"))
        out = compiled.trapezoid_channels(t, f, lag, r, off, amp)
        if out is not None:
            return out
        phase = _phases(f, lag, t)
        r = r[:, None]
        rise = np.clip(phase / r, 0.0, 1.0)
        fall = np.clip((phase - 0.5) / r, 0.0, 1.0)
        return off[:, None] + amp[:, None] * (rise - fall)


@dataclass(frozen=True)
class Sinusoid(PeriodicDrive):
    """offset + amplitude (1 - cos 2 pi phase) / 2: 0 to amplitude, like the trapezoid."""

    amplitude: float = 24.0
    """Peak-to-low voltage [V], [0, 1000]."""
    offset: float = 0.0
    """Low level [V], [-1000, 1000]."""

    def __post_init__(self):
        super().__post_init__()
        _check("amplitude", self.amplitude, 0.0, 1e3)
        _check("offset", self.offset, -1e3, 1e3)

    def voltage(self, phase):
        return self.offset + self.amplitude * 0.5 * (1.0 - np.cos(2.0 * np.pi * phase))

    @staticmethod
    def _channels(drives, t):
        """:meth:`channels` of n sinusoids at t (T,) [s]: (T, n, 4) [V], the same
        arithmetic."""
        phase = _phases(*_timing(drives), t)
        off, amp = _field(drives, "offset")[:, None], _field(drives, "amplitude")[:, None]
        return off + amp * 0.5 * (1.0 - np.cos(2.0 * np.pi * phase))


@dataclass(frozen=True, eq=False)
class WaveformTable(PeriodicDrive):
    """A sampled cycle (K samples at phases k/K, volts), played with linear interpolation,
    periodic, on every channel with the phase shifts: as a PiezoLEGS driver plays tables."""

    samples: np.ndarray = None  # type: ignore[assignment]
    """Voltages [V] of one cycle, (K,), K >= 2."""

    def __post_init__(self):
        super().__post_init__()
        raw = self.samples
        if raw is None or isinstance(raw, (str, bytes)):
            raise TypeError(f"samples must be a 1-D array of at least 2 voltages, got {raw!r}")
        try:
            s = np.asarray(raw)
        except (TypeError, ValueError) as e:
            raise ValueError(f"samples must be a 1-D array of at least 2 voltages: {e}") \
                from None
        if s.dtype.kind == "O":
            if not all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))
                       for x in s.ravel().tolist()):
                raise TypeError("samples must be real numbers (int or float voltages)")
        elif s.dtype.kind not in "iuf":
            raise TypeError(f"samples must be real numbers (int or float voltages), got "
                            f"dtype {s.dtype}")
        s = s.astype(float)
        if s.ndim != 1 or s.size < 2:
            raise ValueError(f"samples must be a 1-D array of at least 2 voltages, got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError("samples must be finite voltages")
        object.__setattr__(self, "samples", s)

    def voltage(self, phase):
        k = self.samples.size
        x = np.asarray(phase) * k
        i0 = np.floor(x).astype(int) % k
        frac = x - np.floor(x)
        return self.samples[i0] * (1.0 - frac) + self.samples[(i0 + 1) % k] * frac

    @staticmethod
    def _channels(drives, t):
        """:meth:`channels` of n tables of one length at t (T,) [s]: (T, n, 4) [V], the
        same arithmetic (compiled where numba is installed)."""
        f, lag = _timing(drives)
        flat = np.concatenate([d.samples for d in drives])
        k = drives[0].samples.size
        out = compiled.table_channels(t, f, lag, flat.reshape(len(drives), k))
        if out is not None:
            return out
        x = _phases(f, lag, t) * k
        fl = np.floor(x)
        i0 = fl.astype(int) % k
        frac = x - fl
        row = np.arange(len(drives))[:, None] * k  # each drive's table in ``flat``
        return flat[i0 + row] * (1.0 - frac) + flat[(i0 + 1) % k + row] * frac


def _field(drives, name: str) -> np.ndarray:
    """One field of n drives, (n,)."""
    return np.array([getattr(d, name) for d in drives], float)


def _timing(drives) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (n,) [Hz] and channel lags (n, 4) [cycles] of n drives, as
    :meth:`PeriodicDrive.channel_phases` has them."""
    s = _field(drives, "phase_shift_deg") / 360.0
    lower = np.array([d.direction == "lower" for d in drives])
    s = np.where(lower, -s, s)  # the stack shift, reversed when lowering
    p = _field(drives, "pair_shift_deg") / 360.0
    return _field(drives, "frequency"), np.stack([np.zeros_like(s), s, p, p + s], axis=1)


def _phases(f: np.ndarray, lag: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cycle phase (T, n, 4) of each channel of n drives at t (T,) [s]."""
    return np.mod(f[:, None] * t[:, None, None] - lag, 1.0)


_BATCHED = (Trapezoid, Sinusoid, WaveformTable)
"""Drive kinds whose voltages :func:`batch_channels` evaluates for many drives at once."""


def batch_channels(drives, t) -> np.ndarray:
    """Channel voltages (T, M, 4) [V] of M drives at times t (T,) [s], each as its
    :meth:`~PeriodicDrive.channels`: one vectorised evaluation per kind of drive
    (trapezoids, sinusoids, tables of one length), per drive for other kinds."""
    t = np.asarray(t, float)
    out = np.empty((t.shape[0], len(drives), 4))
    groups: dict = {}
    for i, d in enumerate(drives):
        kind = type(d)
        key = ((kind, d.samples.size) if kind is WaveformTable else kind) \
            if kind in _BATCHED else i
        groups.setdefault(key, []).append(i)
    for key, idx in groups.items():
        if isinstance(key, int):  # another kind: its own channels
            out[:, key] = drives[key].channels(t)
            continue
        group = [drives[i] for i in idx]
        if len(group) == len(drives):  # one kind: no copy
            return type(group[0])._channels(group, t)
        out[:, idx] = type(group[0])._channels(group, t)
    return out


PAPER_TRAPEZOID = Trapezoid()
"""24 V, 925 Hz, 90 deg between the stacks, pairs in antiphase, quarter ramps (paper)."""


# --- Waveform tables for microstep playback (PMD401-style) --------------------------------
#
# A driver of the PMD401 class plays a waveform table once per full step (one drive cycle of
# the legs) and subdivides the step into microsteps (piezo_env.physics.microstep). The two
# tables below are our reconstructions of its "Rhomb" and "Delta" waveforms: the real table
# contents are proprietary, so each is built from the leg kinematics (transverse tip
# displacement proportional to V_upper - V_lower, axial to V_upper + V_lower; docs/model.md)
# and the published description of what it is for. docs/drive_modes.md gives the
# derivation and the assumptions.


def _lags(drive: PeriodicDrive, stack_sign: float) -> np.ndarray:
    """Phase lag of each channel [cycles], (4,): the lower stack ``stack_sign`` x the stack
    shift behind the upper, pair B the pair shift behind pair A."""
    s = stack_sign * drive.phase_shift_deg / 360.0
    p = drive.pair_shift_deg / 360.0
    return np.array([0.0, s, p, p + s])


@dataclass(frozen=True)
class Rhomb(PeriodicDrive):
    """The "Rhomb" table: the paper's trapezoid (rise, high, fall, low, a quarter cycle
    each, from ``offset`` to ``offset + amplitude``), the lower stack of a leg 90 deg behind
    the upper, pair B in antiphase. The voltage pair (upper, lower) of a leg goes round the
    square [0, A]^2, so the tip (axial ~ V_u + V_l, transverse ~ V_u - V_l) goes round a
    rhombus: the largest tip path the voltage range allows, hence the top-speed table.

    ``channels(t)`` equals :data:`PAPER_TRAPEZOID`'s for the same phases and amplitude;
    :meth:`channels_at_phase` evaluates it at a table phase, as the microstep player does.
    """

    amplitude: float = 24.0
    """Peak-to-low voltage [V], [0, 1000]: the driver's voltage range (:meth:`from_limits`)."""
    offset: float = 0.0
    """Low level [V], [-1000, 1000]: the driver's lowest voltage."""

    def __post_init__(self):
        super().__post_init__()
        _check("amplitude", self.amplitude, 0.0, 1e3)
        _check("offset", self.offset, -1e3, 1e3)

    @classmethod
    def from_limits(cls, limits, **kwargs) -> Rhomb:
        """The table spanning a driver's range: offset = voltage_min, amplitude =
        voltage_max - voltage_min (``limits``: a DriverLimits)."""
        return cls(amplitude=limits.voltage_max - limits.voltage_min,
                   offset=limits.voltage_min, **kwargs)

    def voltage(self, phase):
        """Trapezoid with quarter ramps [V] at cycle phase in [0, 1)."""
        phase = np.asarray(phase, float)
        rise = np.clip(phase / 0.25, 0.0, 1.0)
        fall = np.clip((phase - 0.5) / 0.25, 0.0, 1.0)
        return self.offset + self.amplitude * (rise - fall)

    def channels_at_phase(self, phase) -> np.ndarray:
        """Channel voltages [V] (..., 4) at table phase ``phase`` (the phase of A upper, in
        cycles; any real, taken mod 1)."""
        sign = -1.0 if self.direction == "lower" else 1.0
        ph = np.mod(np.asarray(phase, float)[..., None] - _lags(self, sign), 1.0)
        return self.voltage(ph)

    def channels(self, t) -> np.ndarray:
        return self.channels_at_phase(self.frequency * np.asarray(t, float))

    def table(self, k: int) -> np.ndarray:
        """The table sampled at phases j/k, j = 0..k-1: (k, 4) [V]."""
        return self.channels_at_phase(np.arange(int(k)) / int(k))


@dataclass(frozen=True)
class Delta(PeriodicDrive):
    """The "Delta" table: the tip of each leg goes round a triangle whose top side is
    walked at constant height and constant transverse speed (our reconstruction).

    In the voltage plane (V_u, V_l) of a leg, relative to ``offset`` and with A =
    ``amplitude``, the path is the lower-left half of the square [0, A]^2:

    * contact, a fraction ``contact_fraction`` c of the cycle: along the anti-diagonal
      from (A, 0) to (0, A): V_u + V_l = A (constant tip height) and V_u - V_l falls
      linearly from +A to -A (constant transverse tip velocity, the same way as the Rhomb's
      contact half walks);
    * return, (1 - c) / 2 of the cycle each: down the edge V_u = 0 to (0, 0), then along
      V_l = 0 back up to (A, 0).

    Starting the cycle at (0, 0), the upper stack rises over (1 - c) / 2, falls over c and
    rests at 0; the lower stack plays the mirror image in time, V_l(phase) = V_u(-phase).
    The stacks therefore carry different shapes: ``voltage`` is the upper stack's shape,
    :meth:`lower_voltage` the lower's, and ``phase_shift_deg`` (0 by default) is an extra
    lag of the lower stack. Pair B lags pair A by ``pair_shift_deg`` (180). With c >= 1/2
    one pair is always on its contact side; with c > 1/2 (2/3 by default) both pairs walk
    the contact line together, at the same height and speed, for c - 1/2 of a cycle at each
    hand-over, so the load passes from one pair to the other without a pair dragging
    backwards. The contact fraction sets only the timing along the triangle, not its shape:
    without slip a full step moves the rod 2 X / c, X the tip's transverse amplitude (4 X at
    c = 1/2, as the Rhomb; 3 X at c = 2/3). ``direction='lower'`` plays the cycle backwards
    in time (the tip goes round the triangle the other way), as a negative microstep rate
    does.
    """

    phase_shift_deg: float = 0.0
    """Extra lag of the lower stack's (mirrored) shape behind the upper [deg], [-360, 360];
    0 gives the triangle above."""
    amplitude: float = 24.0
    """Peak-to-low voltage [V], [0, 1000]: the driver's voltage range (:meth:`from_limits`)."""
    offset: float = 0.0
    """Low level [V], [-1000, 1000]: the driver's lowest voltage."""
    contact_fraction: float = 2.0 / 3.0
    """Fraction c of the cycle on the contact side of the triangle, [0.5, 0.9]."""

    def __post_init__(self):
        super().__post_init__()
        _check("amplitude", self.amplitude, 0.0, 1e3)
        _check("offset", self.offset, -1e3, 1e3)
        _check("contact_fraction", self.contact_fraction, 0.5, 0.9)

    @classmethod
    def from_limits(cls, limits, **kwargs) -> Delta:
        """The table spanning a driver's range: offset = voltage_min, amplitude =
        voltage_max - voltage_min (``limits``: a DriverLimits)."""
        return cls(amplitude=limits.voltage_max - limits.voltage_min,
                   offset=limits.voltage_min, **kwargs)

    @property
    def contact_window(self) -> tuple[float, float]:
        """Phases (start, end) of the contact side for the upper stack's own phase."""
        r = 0.5 * (1.0 - self.contact_fraction)
        return r, r + self.contact_fraction

    def voltage(self, phase):
        """Upper stack [V] at its cycle phase in [0, 1) (any real, taken mod 1): rise over
        (1 - c) / 2, fall over c, rest at the low level."""
        ph = np.mod(np.asarray(phase, float), 1.0)
        c = self.contact_fraction
        r = 0.5 * (1.0 - c)
        unit = np.minimum(ph / r, np.maximum(0.0, 1.0 - (ph - r) / c))
        return self.offset + self.amplitude * np.clip(unit, 0.0, 1.0)

    def lower_voltage(self, phase):
        """Lower stack [V] at its cycle phase: the upper's shape mirrored in time."""
        return self.voltage(-np.asarray(phase, float))

    def channels_at_phase(self, phase) -> np.ndarray:
        """Channel voltages [V] (..., 4) at table phase ``phase`` (cycles, any real):
        upper channels play :meth:`voltage`, lower channels :meth:`lower_voltage`, with the
        lags; ``direction='lower'`` evaluates the cycle at -phase."""
        phase = np.asarray(phase, float)
        fast = compiled.delta_channels(phase.reshape(-1), _lags(self, 1.0),
                                       self.direction == "lower", self.contact_fraction,
                                       self.offset, self.amplitude)
        if fast is not None:  # the same arithmetic, compiled
            return fast.reshape(*phase.shape, 4)
        if self.direction == "lower":
            phase = -phase
        ph = np.mod(phase[..., None] - _lags(self, 1.0), 1.0)
        out = self.voltage(ph)
        out[..., 1::2] = self.lower_voltage(ph[..., 1::2])
        return out

    def channels(self, t) -> np.ndarray:
        return self.channels_at_phase(self.frequency * np.asarray(t, float))

    def table(self, k: int) -> np.ndarray:
        """The table sampled at phases j/k, j = 0..k-1: (k, 4) [V]."""
        return self.channels_at_phase(np.arange(int(k)) / int(k))
