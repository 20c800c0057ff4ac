"""Physics backends behind one seam, picked by name.

A backend is a module with two pure functions over the same data
(:mod:`piezo_env.physics.kernel`):

* ``step(tables, state, v0, v1, cond, rate=None) -> (state, outputs)``: one physics step of
  M motors, electrode voltages v0 -> v1 (M, 8) [V] linear over the step;
* ``run(tables, state, volts, cond, rate=None, record_every=0, fields=()) -> RunResult``:
  S steps through the electrode voltages at the step boundaries, volts (S + 1, M, 8) [V],
  or (S + 1, 1, 8) when every motor gets the same voltages, or a
  :class:`~piezo_env.physics.kernel.Ramp` of S steps (a backend may play it without
  building the array; the result is that of ``Ramp.voltages()``);
  it returns the final state, the last step's outputs, the electrical energy over the run
  per motor [J] and, when ``record_every`` > 0, the outputs named in ``fields`` (all when
  empty) every ``record_every`` steps.

``numpy`` is the reference implementation; ``numba`` compiles the same arithmetic. Adding a
backend is one module plus one line in :data:`BACKENDS`.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Literal, NamedTuple

import numpy as np

from ..kernel import MotorState, StepOutputs

__all__ = ["BACKENDS", "DEFAULT_BACKEND", "BackendName", "RunResult", "get_backend",
           "available_backends"]

BackendName = Literal["numpy", "numba"]

BACKENDS: dict[str, str] = {
    "numpy": "piezo_env.physics.backends.numpy_backend",
    "numba": "piezo_env.physics.backends.numba_backend",
}
"""Backend name -> module implementing ``step`` and ``run``."""

DEFAULT_BACKEND: str = "numba"
"""The backend used where none is named."""


class RunResult(NamedTuple):
    """What a backend's ``run`` returns."""

    state: MotorState
    """State after the last step."""
    last: StepOutputs
    """Outputs of the last step."""
    energy: np.ndarray
    """Electrical energy drawn over the run [J], (M,)."""
    records: dict
    """Recorded outputs, name -> (T, M, ...), every ``record_every`` steps (empty if 0).
    A backend may hand out strided views (numba: motor-major storage)."""


def get_backend(name: str | None = None) -> ModuleType:
    """The backend module called ``name`` (default :data:`DEFAULT_BACKEND`)."""
    name = DEFAULT_BACKEND if name is None else name
    if not isinstance(name, str) or name not in BACKENDS:
        raise ValueError(f"backend = {name!r} is invalid: it must be one of {sorted(BACKENDS)}")
    try:
        return importlib.import_module(BACKENDS[name])
    except ImportError as e:
        raise ImportError(f"backend {name!r} is not available here: {e}") from e


def available_backends() -> list[str]:
    """Names of the backends that import on this machine."""
    out = []
    for name in BACKENDS:
        try:
            get_backend(name)
        except ImportError:
            continue
        out.append(name)
    return out
