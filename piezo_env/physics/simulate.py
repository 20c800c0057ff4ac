"""Public entry point: simulate N motors for a duration under a drive and a load.

>>> from piezo_env.physics import simulate, Trapezoid
>>> res = simulate(drive=Trapezoid(), load=[0.0, 2.0, 4.0], duration=0.02)
>>> res.mean_speed(cycles=10)          # m/s, one value per motor
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .drives import PeriodicDrive, Trapezoid, electrodes_to_channels
from .friction import DEFAULT_FRICTION
from .kernel import MotorState, StepOutputs, motor_tables
from .params import MotorParams, resolve_params
from .rollout import CHUNK_STEPS, rollout, voltage_chunks

__all__ = ["DEFAULT_DT", "SimResult", "simulate"]

DEFAULT_DT = 12.5e-6
"""Default physics step [s]: halving it changes the mean rod speed by < 1 % (tests)."""


@dataclass(frozen=True)
class SimResult:
    """Recorded outputs, each (T, M, ...) at times ``t`` (T,) [s]; see StepOutputs."""

    t: np.ndarray
    outputs: StepOutputs
    drive: PeriodicDrive
    load: np.ndarray
    final_state: MotorState

    def __getattr__(self, name):
        try:
            return getattr(self.__dict__["outputs"], name)
        except (KeyError, AttributeError):
            raise AttributeError(name) from None

    def _last_cycles(self, cycles: int) -> np.ndarray:
        if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
            raise ValueError(f"cycles = {cycles!r} is invalid: it must be an integer >= 1")
        period = 1.0 / self.drive.frequency
        t_end = self.t[-1]
        sel = self.t > t_end - cycles * period + 1e-12
        if self.t[-1] - self.t[0] < cycles * period * 0.999:
            raise ValueError(f"the run is shorter than {cycles} cycles")
        return sel

    def mean_speed(self, cycles: int = 5) -> np.ndarray:
        """Mean rod velocity over the last ``cycles`` drive cycles [m/s], (M,)."""
        sel = self._last_cycles(cycles)
        t = self.t[sel]
        if t.size < 2:
            raise ValueError("the run records fewer than two samples in those cycles; "
                             "use a smaller record_every")
        x = self.outputs.rod_x[sel]
        return (x[-1] - x[0]) / (t[-1] - t[0])

    @property
    def channel_charge(self) -> np.ndarray:
        """Charge per driver channel [C], (T, M, 4)."""
        return electrodes_to_channels(self.outputs.charge)

    @property
    def channel_current(self) -> np.ndarray:
        """Current per driver channel, mean over each step [A], (T, M, 4)."""
        return electrodes_to_channels(self.outputs.current)

    def mean(self, field: str, cycles: int = 5) -> np.ndarray:
        """Time mean of an output over the last ``cycles`` cycles, (M, ...)."""
        return getattr(self.outputs, field)[self._last_cycles(cycles)].mean(axis=0)


RECORD_LIMIT_BYTES = 2 * 2**30
"""Largest recording :func:`simulate` keeps in memory [bytes]; more raises up front."""

_FIELD_SIZES = {"tip": 8, "normal": 4, "friction": 4, "slip": 4, "charge": 8, "current": 8}


def simulate(
    params: MotorParams | str | None = None,
    drive: PeriodicDrive | None = None,
    load=0.0,
    duration: float = 0.02,
    *,
    n_motors: int | None = None,
    direction: Literal["lift", "lower"] | None = None,
    friction: str = DEFAULT_FRICTION,
    dt: float = DEFAULT_DT,
    record_every: int = 1,
    electrodes: Callable[[float], np.ndarray] | None = None,
    backend: str | None = None,
) -> SimResult:
    """Simulate motors under one drive.

    params: motor parameters, 'calibrated' (the default) or 'table1'. drive: a periodic
    drive (default: the paper's trapezoid). load: hanging weight L0 [N], scalar or (M,).
    duration [s], at least one step. n_motors: M when the load is a scalar. direction:
    friction slope set, default the drive's direction. friction: the law's name. dt:
    physics step [s]. record_every: keep every k-th step (1 <= k <= steps). electrodes:
    optional callable t [s] -> electrode voltages [V], (M, 8) per motor or (8,) for all,
    which overrides the drive (the drive's frequency still sets the cycle length of
    results). backend: physics backend name (see :mod:`piezo_env.physics.backends`).
    Bad input raises ValueError or TypeError naming the argument, before any work.
    """
    params = resolve_params(params)
    drive = Trapezoid() if drive is None else drive
    if not isinstance(drive, PeriodicDrive):
        raise TypeError(f"drive = {drive!r} is invalid: it must be a PeriodicDrive (e.g. "
                        "Trapezoid(), Sinusoid(), WaveformTable(...)) or None")
    if electrodes is not None and not callable(electrodes):
        raise TypeError("electrodes must be None or a callable t [s] -> electrode voltages "
                        f"(M, 8) or (8,) [V], got {type(electrodes).__name__}")
    dt = _real("dt", dt, 1e-8, 1e-2)
    duration = _real("duration", duration, 0.0, 100.0)
    n_steps = int(round(duration / dt))
    if n_steps < 1:
        raise ValueError(f"duration = {duration!r} s is shorter than one physics step "
                         f"dt = {dt!r} s")
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) \
            or not 1 <= record_every <= n_steps:
        raise ValueError(f"record_every = {record_every!r} is invalid: it must be an integer "
                         f"in [1, {n_steps}] (the number of steps)")
    try:
        load_arr = np.atleast_1d(np.asarray(load, float))
    except (TypeError, ValueError):
        raise TypeError(f"load = {load!r} is invalid: it must be a number or a 1-D array "
                        "of numbers [N]") from None
    if load_arr.ndim != 1 or load_arr.size == 0:
        raise ValueError(f"load must be a scalar or a non-empty 1-D array [N], got shape "
                         f"{load_arr.shape}")
    if n_motors is None:
        m = load_arr.size
    elif isinstance(n_motors, bool) or not isinstance(n_motors, (int, np.integer)) \
            or n_motors < 1:
        raise ValueError(f"n_motors = {n_motors!r} is invalid: it must be None or an "
                         "integer >= 1")
    else:
        m = int(n_motors)
    if load_arr.size not in (1, m):
        raise ValueError(f"load must be a scalar or have shape ({m},), got {load_arr.shape}")
    n_rec = n_steps // record_every
    need = n_rec * m * 8 * (9 + sum(_FIELD_SIZES.values()))
    if need > RECORD_LIMIT_BYTES:
        raise ValueError(f"the recording needs {need / 2**30:.1f} GiB ({n_rec} records of "
                         f"{m} motors), more than {RECORD_LIMIT_BYTES / 2**30:.0f} GiB: raise "
                         "record_every, shorten the run or simulate fewer motors")
    tables = motor_tables(params, float(dt), friction)
    cond = tables.conditions(m, load_arr if load_arr.size == m else load_arr[0],
                             direction or drive.direction)
    state = tables.initial_state(m)
    chunk = record_every * max(1, CHUNK_STEPS // record_every)  # records stay aligned
    if electrodes is None:
        chunks = voltage_chunks(drive.electrodes, m, n_steps, dt, chunk, vectorized=True)
    else:
        chunks = voltage_chunks(electrodes, m, n_steps, dt, chunk)
    rec: list[dict] = []
    for volts in chunks:  # bounded memory; the time loop is the backend's
        res = rollout(tables, state, volts, cond, backend=backend, record_every=record_every)
        state = res.state
        if res.records:
            rec.append(res.records)
    outputs = StepOutputs(*(rec[0][f] if len(rec) == 1 else np.concatenate([r[f] for r in rec])
                            for f in StepOutputs._fields))
    t = np.arange(1, n_rec + 1) * record_every * dt
    return SimResult(t, outputs, drive, cond.load, state)


def _real(name: str, value, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} = {value!r} is invalid: it must be a number in [{lo:g}, {hi:g}]")
    if not (np.isfinite(value) and lo <= value <= hi) or (lo == 0.0 and value == 0.0):
        raise ValueError(f"{name} = {value!r} is outside the allowed range "
                         f"{'(' if lo == 0.0 else '['}{lo:g}, {hi:g}]")
    return float(value)
