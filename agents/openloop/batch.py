"""Batched runs: many open-loop drives as many motors of one physics run, measured.

The channel voltages are precomputed per motor (through the driver limits) and stepped by
:func:`piezo_env.physics.rollout` on the same :class:`MotorTables` that
:func:`piezo_env.physics.simulate` uses. Speed is measured as the env's evaluation measures
it: the mean rod speed along the task direction over the last whole cycles within the
second half of the episode (:func:`periodic_window`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from piezo_env.physics import (
    DEFAULT_DT,
    MotorParams,
    electrodes_to_channels,
    motor_tables,
    rollout,
)
from piezo_env.physics.driver import DriverLimits
from piezo_env.physics.drives import CHANNEL_OF_ELECTRODE
from piezo_env.physics.friction import DEFAULT_FRICTION

from .specs import drive_voltages

__all__ = ["CHUNK", "BatchResult", "run_batch", "periodic_window", "metrics_rows", "evaluate_specs"]

if TYPE_CHECKING:
    from .baselines import SweepSettings

CHUNK = 512
"""Motors per batched physics run (the step is fastest per motor around this size)."""


@dataclass
class BatchResult:
    """Per-motor measurements of a batched run (all (M,) unless noted)."""

    speed: np.ndarray
    """Mean rod speed along the task direction over the window [m/s]."""
    electrical_power: np.ndarray
    """Mean electrical input power over the window [W]."""
    mechanical_power: np.ndarray
    """Mean L0 * (upward rod velocity) over the window [W]."""
    peak_current: np.ndarray
    """Peak |channel current| over the window [A] (two electrodes per channel)."""
    peak_slew: np.ndarray
    """Peak |dV/dt| of the applied channel voltages over the window [V/s]."""
    t: np.ndarray | None = None
    """Record times (T,) [s] when recorded."""
    rod_x: np.ndarray | None = None
    """Rod position (T, M) [m] when recorded."""
    tip: np.ndarray | None = None
    """Tip (axial, transverse) of every leg (T, M, 4, 2) [m] when recorded."""


def run_batch(params: MotorParams, voltages: np.ndarray, loads, direction: str,
              window_start, *, dt: float = DEFAULT_DT, friction: str = DEFAULT_FRICTION,
              record: bool = False, drive=None) -> BatchResult:
    """Run M motors under precomputed channel voltages (T+1, M, 4) with the physics core's
    model and step (the same as :func:`simulate`). Measurement per motor over
    [window_start_i, T dt]. ``drive``: the column of ``voltages`` (T+1, D, 4) each motor
    plays, (M,), where motors share drives (default: motor i plays column i)."""
    n1, n_drives, _ = voltages.shape
    drive = np.arange(n_drives) if drive is None else np.asarray(drive, np.intp)
    m = drive.shape[0]
    n_steps = n1 - 1
    loads = np.broadcast_to(np.asarray(loads, float), (m,))
    t_end = n_steps * dt
    w0 = np.broadcast_to(np.asarray(window_start, float), (m,))
    if np.any(w0 < 0) or np.any(w0 >= t_end):
        raise ValueError("the measurement window must lie inside the run")
    parts = []
    for lo in range(0, m, CHUNK):
        sl = slice(lo, min(m, lo + CHUNK))
        parts.append(_run_chunk(params, voltages, drive[sl], loads[sl], direction, w0[sl], dt,
                                friction, record))
    cat = {k: (np.concatenate([getattr(p, k) for p in parts], axis=-1 if k == "rod_x" else 0)
               if getattr(parts[0], k) is not None else None)
           for k in ("speed", "electrical_power", "mechanical_power", "peak_current",
                     "peak_slew")}
    res = BatchResult(**cat)
    if record:
        res.t = parts[0].t
        res.rod_x = np.concatenate([p.rod_x for p in parts], axis=1)
        res.tip = np.concatenate([p.tip for p in parts], axis=1)
    return res


def _chunk_electrodes(voltages, drive):
    """Channel voltages (T+1, U, 4) of the U drives the motors of ``drive`` (m,) play, and
    their electrode voltages: (T+1, m, 8), or (T+1, 1, 8) shared by all where U = 1."""
    used, inv = np.unique(drive, return_inverse=True)
    if len(used) == voltages.shape[1]:
        volts = voltages  # every drive: inv is then drive itself
    else:
        volts = voltages.take(used, axis=1)
    v = volts
    if len(used) > 1 and not np.array_equal(inv, np.arange(len(inv))):
        v = volts.take(inv, axis=1)
    # channels_to_electrodes, in C order (the wiring: channels 0-3 to electrodes 0-3, again
    # to 4-7, a copy side by side)
    elec = np.concatenate([v, v], axis=2) if _TWICE else np.take(v, CHANNEL_OF_ELECTRODE, 2)
    return volts, inv, elec


_TWICE = np.array_equal(CHANNEL_OF_ELECTRODE, np.tile(np.arange(4), 2))
"""Electrode j is fed by channel j mod 4."""


def _channel_peak(v: np.ndarray) -> np.ndarray:
    """Largest of the four channels (..., 4) -> (...): v.max(axis=-1), with less overhead."""
    return np.maximum(np.maximum(v[..., 0], v[..., 1]), np.maximum(v[..., 2], v[..., 3]))


def _run_chunk(params, voltages, drive, loads, direction, w0, dt, friction, record,
               backend=None):
    tables = motor_tables(params, float(dt), friction)
    n1 = voltages.shape[0]
    m = drive.shape[0]
    volts, inv, elec = _chunk_electrodes(voltages, drive)
    cond = tables.conditions(m, loads, direction)
    state = tables.initial_state(m)
    k0 = np.floor(w0 / dt + 1e-9).astype(int)  # window starts inside step k0 -> k0+1
    frac = w0 / dt - k0
    # steps before the earliest window run unrecorded; records from step k1 -> k1 + 1 on
    k1 = 0 if record else int(k0.min())
    if k1 > 0:
        state = rollout(tables, state, elec[:k1 + 1], cond, backend=backend).state
    x1 = state.rod_x.copy()  # x(k1); x(0) = 0
    fields = ("rod_x", "electrical_power", "mechanical_power", "current")
    res = rollout(tables, state, elec[k1:], cond, backend=backend, record_every=1,
                  fields=fields + (("tip",) if record else ()))
    r = res.records
    t = np.arange(n1) * dt
    sign = 1.0 if direction == "lift" else -1.0
    # weight of each step (k-1 -> k, row k-1-k1 of the records) inside the window, partial
    # for the first
    steps = np.arange(k1, n1 - 1)[:, None]
    wgt = np.where(steps > k0, 1.0, np.where(steps == k0, 1.0 - frac, 0.0))  # (T - k1, M)
    x = np.concatenate([x1[None], r["rod_x"]])  # (T + 1 - k1, M): x(k1) .. x(T)
    cols = np.arange(m)
    j0 = k0 - k1
    x_start = x[j0, cols] + frac * (x[j0 + 1, cols] - x[j0, cols])
    ich = _channel_peak(np.abs(electrodes_to_channels(r["current"])))  # (T - k1, M)
    peak_i = np.where(wgt > 0, ich, 0.0).max(axis=0)
    span = t[-1] - w0
    steps_in = span / dt
    # peak |dV/dt| over the window: the largest step, then / dt (monotonic: the same bits)
    dv = _channel_peak(np.abs(np.diff(volts[k1:], axis=0)))  # (T - k1, U)
    peak_slew = (dv.take(inv, axis=1) * (steps >= k0[None, :])).max(axis=0) / dt
    res = BatchResult(
        speed=sign * (res.state.rod_x - x_start) / span,
        electrical_power=(wgt * r["electrical_power"]).sum(axis=0) / steps_in,
        mechanical_power=(wgt * r["mechanical_power"]).sum(axis=0) / steps_in,
        peak_current=peak_i,
        peak_slew=peak_slew,
    )
    if record:
        tips = np.concatenate([np.zeros((1, m, 4, 2)), r["tip"]])
        res.t, res.rod_x, res.tip = t, x, tips
    return res


def periodic_window(frequency, duration: float, measure_from: float = 0.5) -> np.ndarray:
    """Start of the last whole cycles inside [measure_from * duration, duration]."""
    f = np.asarray(frequency, float)
    n = np.floor((1.0 - measure_from) * duration * f + 1e-9)
    start = duration - np.maximum(n, 1.0) / f
    # a cycle longer than the window: measure over the window itself
    return np.where(n >= 1, start, measure_from * duration)


def metrics_rows(res: BatchResult, loads, limits: DriverLimits, slew_rate: float) -> list[dict]:
    """Per-motor result rows. current_limit_use: peak C |dV/dt| / current_limit of the
    applied voltages (the quantity the driver limits, <= 1); peak_current_a: the peak
    channel current the physics reports (it includes the motional current)."""
    rows = []
    for i, load in enumerate(np.broadcast_to(np.asarray(loads, float), res.speed.shape)):
        p_el = float(res.electrical_power[i])
        p_m = float(res.mechanical_power[i])
        rows.append({
            "load_n": float(load),
            "speed_mm_s": float(res.speed[i] * 1e3),
            "electrical_power_w": p_el,
            "mechanical_power_w": p_m,
            "efficiency": p_m / p_el if p_el > 0 else float("nan"),
            "current_limit_use": float(res.peak_slew[i] / slew_rate),
            "peak_current_a": float(res.peak_current[i]),
        })
    return rows


def evaluate_specs(params, specs, loads, s: SweepSettings, *, duration, measure_from,
                   record=False) -> BatchResult:
    """Run drive specs at loads (M,) under the sweep settings ``s`` (direction, limits, dt,
    friction) for ``duration``, measured over the last whole cycles in its
    second part (from ``measure_from`` of it on)."""
    n_steps = int(round(duration / s.dt))
    index: dict = {}  # each distinct spec's voltages once (a drive at several loads)
    drive = np.array([index.setdefault(sp, len(index)) for sp in specs], np.intp)
    volts = drive_voltages(list(index), s.direction, s.limits, params, n_steps, s.dt)
    w0 = periodic_window([sp.frequency for sp in specs], n_steps * s.dt, measure_from)
    return run_batch(params, volts, loads, s.direction, w0, dt=s.dt, friction=s.friction,
                     record=record, drive=drive)
