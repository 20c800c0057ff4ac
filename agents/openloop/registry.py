"""The registry of baseline drives: name -> (label, builder), in table order.

Every baseline is limited exactly like the env: voltages clipped to [voltage_min,
voltage_max], slew |dV/dt| <= current_limit / channel_capacitance applied as a rate limiter
on the sampled channel voltages, cycle frequency <= max_frequency.

* ``paper``: the paper's trapezoid, 24 V, 925 Hz, 90 deg between the stacks, quarter ramps.
* ``sinusoid``: the same drive with a raised-cosine shape (0-24 V, 925 Hz, 90 deg).
* ``tuned``: the trapezoid with frequency, ramp fraction and stack phase shift optimised per
  load (scipy differential evolution, then Nelder-Mead). The ramp is kept at or above the
  slew limit's minimum (24 V f / slew <= ramp fraction), so the trapezoid is never clipped.
* ``optimised_range``: one open-loop waveform table (``waveform_samples`` samples from a
  clipped Fourier series of three harmonics) plus frequency and phase shift, optimised for
  the mean speed over the whole training load range.
* ``optimised``: the same, optimised per load (started from the range optimum and from the
  tuned trapezoid's Fourier fit; the final choice per load also considers every load's
  optimum, the range optimum and the tuned trapezoids sampled as tables, so it is at
  least as good as each of them at that load; a trapezoid with plateaus shorter than a
  table sample is not exactly a 16-sample table, so the tuned trapezoid can stay a few
  hundredths of a mm/s ahead).

A builder takes the sweep's :class:`SweepContext` and returns one drive per load; it may
use other baselines' drives (``ctx.get('tuned')``) and intermediate results shared between
builders (``ctx.memo(fn)``), and it records what its optimisers found in
``ctx.optimisation``. Adding a baseline is one :data:`REGISTRY` entry and its builder.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from piezo_env.physics import MotorParams

from .specs import (
    PAPER,
    SINUSOID,
    DriveSpec,
    fit_table_x,
    sampled_table,
    table_spec,
    trapezoid_spec,
    trapezoid_x,
)
from .tuning import optimise_drives, select_per_load, select_range

__all__ = ["SweepContext", "Baseline", "build_tuned", "build_optimised_range", "build_optimised",
    "REGISTRY", "BASELINES", "LABELS"]

if TYPE_CHECKING:
    from .baselines import SweepSettings


class SweepContext:
    """What the builders of one sweep (one direction) share."""

    def __init__(self, params: MotorParams, s: SweepSettings, log=print):
        self.params = params
        self.s = s
        self.log = log
        self.limits = s.limits
        self.loads = [float(x) for x in s.loads]
        self.range_loads = np.linspace(s.load_range[0], s.load_range[1],
                                       s.budget.range_loads).tolist()
        """Loads across the training range of the whole-range objective."""
        self.optimisation: dict = {}
        """Optimiser results by baseline name, in the order they were found."""
        self._drives: dict[str, list[DriveSpec]] = {}
        self._memo: dict = {}
        self._building: set[str] = set()

    def get(self, name: str) -> list[DriveSpec]:
        """The drives (one per load) of the baseline ``name``, built on first use."""
        if name not in self._drives:
            if name in self._building:
                raise ValueError(f"baseline {name!r} depends on itself")
            self._building.add(name)
            try:
                drives = list(REGISTRY[name].build(self))
            finally:
                self._building.discard(name)
            if len(drives) != len(self.loads):
                raise ValueError(f"baseline {name!r} built {len(drives)} drives for "
                                 f"{len(self.loads)} loads")
            self._drives[name] = drives
        return self._drives[name]

    def memo(self, fn: Callable[[SweepContext], object]):
        """fn(self), computed once per sweep (an intermediate result shared by builders)."""
        if fn not in self._memo:
            self._memo[fn] = fn(self)
        return self._memo[fn]


@dataclass(frozen=True)
class Baseline:
    label: str
    """The name in tables and figures."""
    build: Callable[[SweepContext], list[DriveSpec]]
    """The drives, one per load of the sweep."""


# --------------------------------------------------------------------------- shared steps


def _tuned_optimum(ctx: SweepContext) -> list[DriveSpec]:
    """The trapezoid optimised per load, started from the paper's."""
    x_paper = trapezoid_x(PAPER, ctx.limits, ctx.params)
    found = optimise_drives(ctx.params, ctx.s, "trapezoid",
                            [{"loads": [L], "x0": [x_paper]} for L in ctx.loads], ctx.log)
    ctx.optimisation["tuned"] = found
    return [trapezoid_spec(r["x"], ctx.limits, ctx.params) for r in found]


def _table_starts(ctx: SweepContext) -> list[np.ndarray]:
    """Table parameters fitted to the optimised trapezoids (starts of the table searches)."""
    return [fit_table_x(sp, ctx.s.direction, ctx.limits, ctx.s.waveform_samples)
            for sp in ctx.memo(_tuned_optimum)]


def _range_optimum(ctx: SweepContext) -> dict:
    """The table optimised for the mean speed over the range's loads."""
    starts = ctx.memo(_table_starts)
    mid = int(np.argmin(np.abs(np.array(ctx.loads) - np.mean(ctx.s.load_range))))
    found = optimise_drives(ctx.params, ctx.s, "table",
                            [{"loads": ctx.range_loads, "x0": [starts[mid]] + starts[:3]}],
                            ctx.log)[0]
    ctx.optimisation["optimised_range"] = found
    return found


def _tuned_tables(ctx: SweepContext) -> list[DriveSpec]:
    """The tuned trapezoids sampled as tables."""
    return [sampled_table(sp, ctx.limits, ctx.s.waveform_samples) for sp in ctx.get("tuned")]


# --------------------------------------------------------------------------- builders
# The optimisers' runs are short: each builder picks per load the best of every load's
# optimum (and the starts) at the full evaluation settings, so a load never gets a worse
# drive than one found for its neighbour or than its own start.


def _fixed(spec: DriveSpec) -> Callable[[SweepContext], list[DriveSpec]]:
    def build(ctx: SweepContext) -> list[DriveSpec]:
        return [spec] * len(ctx.loads)
    return build


def build_tuned(ctx: SweepContext) -> list[DriveSpec]:
    return select_per_load(ctx.params, ctx.s, ctx.loads, ctx.memo(_tuned_optimum) + [PAPER])


def build_optimised_range(ctx: SweepContext) -> list[DriveSpec]:
    spec = table_spec(ctx.memo(_range_optimum)["x"], ctx.limits, ctx.s.waveform_samples)
    best = select_range(ctx.params, ctx.s, ctx.range_loads, [spec] + ctx.memo(_tuned_tables))
    return [best] * len(ctx.loads)


def build_optimised(ctx: SweepContext) -> list[DriveSpec]:
    k = ctx.s.waveform_samples
    starts = ctx.memo(_table_starts)
    x_range = ctx.memo(_range_optimum)["x"]
    found = optimise_drives(ctx.params, ctx.s, "table",
                            [{"loads": [L], "x0": [x_range, starts[i]]}
                             for i, L in enumerate(ctx.loads)], ctx.log)
    ctx.optimisation["optimised"] = found
    candidates = ([table_spec(r["x"], ctx.limits, k) for r in found]
                  + ctx.get("optimised_range")[:1]
                  + [table_spec(x, ctx.limits, k) for x in starts] + ctx.memo(_tuned_tables))
    return select_per_load(ctx.params, ctx.s, ctx.loads, candidates)


REGISTRY: dict[str, Baseline] = {
    "paper": Baseline("paper trapezoid", _fixed(PAPER)),
    "sinusoid": Baseline("sinusoid", _fixed(SINUSOID)),
    "tuned": Baseline("tuned trapezoid", build_tuned),
    "optimised_range": Baseline("optimised waveform (whole range)", build_optimised_range),
    "optimised": Baseline("optimised waveform (per load)", build_optimised),
}
"""Baselines by name, in table order."""
BASELINES = tuple(REGISTRY)
"""Baseline names, in table order."""
LABELS = {name: b.label for name, b in REGISTRY.items()}
"""Baseline name -> label."""
