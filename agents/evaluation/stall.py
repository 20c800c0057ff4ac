"""Stall loads measured at the stall.

The stall load of a lifting drive is the lightest load at which its lifting speed falls to
zero. Where a drive's speeds over the evaluation sweep do not reach zero, a straight line
through its two heaviest loads is a poor estimate: the speed-load curve bends down towards
the stall (on the calibrated motor, the tuned trapezoid's line through 6 and 7 N crosses
zero at about 15 N, its speed does at about 11.5 N). :func:`search` measures instead:

1. a coarse sweep: every drive at loads ``step`` N apart above the evaluation sweep, in
   chunks of :data:`CHUNK` loads, until each drive's speed is at or below zero (at most up
   to ``max_load``);
2. a fine sweep per bracket: each drive's last load with positive speed and its first
   without, ``fine`` N apart; the stall load is the zero crossing of the fine sweep,
   linearly interpolated between its bracketing loads (a fine sweep that misses the zero,
   as a baseline tuned anew at its loads may, is widened and run again).

Baselines run as ordinary cached baseline sweeps at those loads (the tuned trapezoid and
the optimised waveforms tuned at each load), policies one deterministic episode per
evaluation seed at each load, as in the evaluation sweep. A drive's fine sweep is one
baseline sweep, so its bracketing speeds come from one set of tuned drives.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agents.openloop import baselines as bl

__all__ = ["CHUNK", "STALL_STEP", "STALL_FINE", "Group", "baseline_group", "crossing",
           "policy_group", "search"]

CHUNK = 4
"""Loads per coarse baseline sweep (one batched run each)."""
STALL_STEP = 1.0
"""Coarse load step above the evaluation sweep [N]."""
STALL_FINE = 0.1
"""Fine load step inside a drive's bracket [N]."""
WIDEN = 3
"""Most times a fine sweep that misses the zero is widened and run again."""


def crossing(loads: Sequence[float], speeds: Sequence[float]) -> float | None:
    """First zero crossing of speed(load) [N] by linear interpolation between the loads
    that bracket it; the lightest load when its speed is already <= 0; None when every
    speed is positive."""
    x = np.asarray(loads, float)
    y = np.asarray(speeds, float)
    o = np.argsort(x)
    x, y = x[o], y[o]
    below = np.flatnonzero(y <= 0.0)
    if below.size == 0:
        return None
    j = int(below[0])
    if j == 0:
        return float(x[0])
    return float(x[j - 1] + y[j - 1] * (x[j] - x[j - 1]) / (y[j - 1] - y[j]))


def _grid(lo: float, hi: float, step: float) -> list[float]:
    n = int(round((hi - lo) / step))
    return [round(lo + k * step, 9) for k in range(n + 1)]


@dataclasses.dataclass(frozen=True)
class Group:
    """Drives evaluated together: ``evaluate(loads)`` returns ``{name: [lifting speed at
    each load, mm/s]}`` for every name of ``names``."""

    names: tuple[str, ...]
    evaluate: Callable[[list[float]], dict[str, list[float]]]


def search(groups: Sequence[Group], start: float, *, step: float = STALL_STEP,
           fine: float = STALL_FINE, max_load: float = 50.0,
           log: Callable[..., Any] = print) -> dict:
    """Stall loads of the drives of ``groups``, each of which still lifts at the load
    ``start`` [N] (lifting speed positive up). Returns ``{drive: {"stall_load_n",
    "loads_n", "speeds_mm_s"}}`` with the fine sweep's loads and speeds; ``stall_load_n``
    is None for a drive that still lifts at ``max_load``.
    """
    if not (math.isfinite(start) and step > 0 and 0 < fine <= step):
        raise ValueError(f"stall search: start {start!r}, step {step!r}, fine {fine!r}: "
                         "start must be finite, step > 0 and 0 < fine <= step")
    coarse: dict[str, dict[float, float]] = {d: {} for g in groups for d in g.names}
    open_groups = list(groups)
    load = start
    while open_groups and load < max_load - 1e-9:
        chunk = [x for x in (round(load + step * (k + 1), 9) for k in range(CHUNK))
                 if x <= max_load + 1e-9]
        load = chunk[-1]
        for g in list(open_groups):
            res = g.evaluate(chunk)
            for d in g.names:
                coarse[d].update(zip(chunk, res[d], strict=True))
            if all(min(coarse[d].values()) <= 0.0 for d in g.names):
                open_groups.remove(g)
        log(f"stall search: coarse loads up to {load:g} N")
    out: dict = {}
    for g in groups:
        brackets: dict[tuple[float, float], list[str]] = {}
        for d in g.names:
            pts = sorted(coarse[d].items())
            j = next((i for i, (_, v) in enumerate(pts) if v <= 0.0), None)
            if j is None:
                out[d] = {"stall_load_n": None, "loads_n": [x for x, _ in pts],
                          "speeds_mm_s": [v for _, v in pts]}
                continue
            lo = pts[j - 1][0] if j > 0 else start
            brackets.setdefault((lo, pts[j][0]), []).append(d)
        for (lo, hi), names in brackets.items():
            out.update(_fine(g, names, lo, hi, start, step, fine, max_load))
    return out


def _fine(g: Group, names: list[str], lo: float, hi: float, start: float, step: float,
          fine: float, max_load: float) -> dict:
    """The fine sweep of the drives ``names`` of ``g`` over [lo, hi]. Tuned baselines are
    tuned anew at every sweep's loads, so a fine sweep may not bracket the zero the coarse
    one did: then it is widened by ``step`` on that side and run again as one sweep (at
    most :data:`WIDEN` times)."""
    out: dict = {}
    for _ in range(WIDEN + 1):
        loads = _grid(lo, hi, fine)
        res = g.evaluate(loads)
        widen_lo = widen_hi = False
        for d in names:
            v = res[d]
            s = crossing(loads, v)
            if s is None and hi < max_load - 1e-9:
                widen_hi = True
            elif v[0] <= 0.0 and lo > start + 1e-9:
                widen_lo = True
            out[d] = {"stall_load_n": s, "loads_n": loads, "speeds_mm_s": list(v)}
        if not (widen_lo or widen_hi):
            break
        lo = max(start, lo - step) if widen_lo else lo
        hi = min(max_load, hi + step) if widen_hi else hi
    return out


def baseline_group(params, settings: bl.SweepSettings, names: Sequence[str],
                   log: Callable[..., Any] = print):
    """The baselines ``names`` (lifting) as a :class:`Group`: each tuned at every load
    of a cached baseline sweep with ``settings`` otherwise."""
    def evaluate(loads: list[float]) -> dict[str, list[float]]:
        s = dataclasses.replace(settings, loads=tuple(float(x) for x in loads))
        sw = bl.baseline_sweep(params, s, log=log)
        return {n: [r["speed_mm_s"] for r in sw["baselines"][n]] for n in names}

    return Group(tuple(names), evaluate)


def policy_group(name: str, speed_at: Callable[[float], float]) -> Group:
    """One policy as a :class:`Group`, ``speed_at(load)`` its mean lifting speed over the
    evaluation seeds [mm/s]."""
    return Group((name,), lambda loads: {name: [float(speed_at(x)) for x in loads]})
