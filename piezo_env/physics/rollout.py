"""The time loop: M motors through a sequence of electrode voltages, on a named backend.

Every simulation goes through :func:`rollout`: :func:`~piezo_env.physics.simulate.simulate`,
the env core (one control period or one drive cycle per env step) and the batched runs of
the open-loop drives. The loop itself lives in the backend (a Python loop over steps for
``numpy``, a compiled one for ``numba``); motors are batched inside every step.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from types import ModuleType

import numpy as np

from .backends import RunResult, get_backend
from .kernel import Conditions, MotorState, MotorTables

__all__ = ["rollout", "voltage_chunks", "CHUNK_STEPS"]

CHUNK_STEPS = 1024
"""Physics steps whose voltages are built at once by :func:`voltage_chunks`."""


def rollout(
    tables: MotorTables,
    state: MotorState,
    volts: np.ndarray,
    cond: Conditions,
    *,
    backend: str | ModuleType | None = None,
    rate: np.ndarray | None = None,
    record_every: int = 0,
    fields: tuple[str, ...] = (),
) -> RunResult:
    """Step M motors through electrode voltages volts (S + 1, M, 8) [V] at the S + 1 step
    boundaries (linear in between). ``rate``: per-motor index into ``tables.dts``
    (multi-rate tables), None for ``tables.dt``. ``record_every`` k > 0 records the
    outputs named in ``fields`` (all when empty) after every k-th step. ``backend``: a
    backend's name or module (:func:`~piezo_env.physics.backends.get_backend`)."""
    mod = backend if isinstance(backend, ModuleType) else get_backend(backend)
    return mod.run(tables, state, volts, cond, rate, record_every, fields)


def voltage_chunks(volt: Callable[[float], np.ndarray], m: int, n_steps: int, dt: float,
                   chunk: int = CHUNK_STEPS, *, vectorized: bool = False
                   ) -> Iterator[np.ndarray]:
    """Electrode voltages (c + 1, M, 8) [V] of consecutive chunks of at most ``chunk``
    steps from ``volt(t)`` at t = k dt (each chunk starts with the last row of the one
    before). ``volt`` returns (M, 8) or (8,) for every motor; it is checked.
    ``vectorized``: ``volt`` takes an array of times (T,) and returns (T, 8), one drive for
    every motor, or (T, M, 8). A (T, 8) drive yields (c + 1, 1, 8) chunks, which the
    backends share among the motors, of up to ``chunk * M`` steps (the same memory as a
    per-motor chunk)."""
    width = m  # motors per row: 1 for a vectorized drive shared by every motor
    if vectorized:
        v0 = np.asarray(volt(np.zeros(1)), float)
        if v0.ndim == 2:
            width, chunk = 1, chunk * m
        prev = check_voltages(v0[0], width)
    else:
        prev = check_voltages(volt(0.0), m)
    for k0 in range(1, n_steps + 1, chunk):
        ks = np.arange(k0, min(n_steps, k0 + chunk - 1) + 1)
        out = np.empty((len(ks) + 1, width, 8))
        out[0] = prev
        if vectorized:
            v = np.asarray(volt(ks * dt), float)
            if not np.all(np.isfinite(v)):
                raise ValueError("electrode voltages must be finite (got NaN or inf)")
            out[1:] = v[:, None] if width == 1 else v
        else:
            for j, k in enumerate(ks.tolist(), start=1):  # the user's function, per step
                out[j] = check_voltages(volt(k * dt), m)
        prev = out[-1]
        yield out


def check_voltages(v, m: int) -> np.ndarray:
    """Electrode voltages as a checked (m, 8) array [V]."""
    v = np.asarray(v, dtype=float)
    if v.shape == (8,):
        v = np.broadcast_to(v, (m, 8))
    if v.shape != (m, 8):
        raise ValueError(f"electrode voltages must have shape ({m}, 8) or (8,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("electrode voltages must be finite (got NaN or inf)")
    return v
