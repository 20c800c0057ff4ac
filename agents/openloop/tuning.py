"""The baselines' drive optimisation: parametrised drives searched in lock-step, and the
final choice among candidate drives at the evaluation settings.

:func:`optimise_drives` maximises the mean speed of a parametrised drive (the trapezoid of
:func:`~agents.openloop.specs.trapezoid_spec` or the table of
:func:`~agents.openloop.specs.table_spec`) over each problem's loads, for several problems
at once (:func:`agents.openloop.optimise.run_searches`: differential evolution, then
Nelder-Mead). The optimisers' runs are short, so :func:`select_per_load` and
:func:`select_range` then pick among candidates at the full evaluation settings.
"""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING

import numpy as np

from piezo_env.physics import MotorParams

from .batch import evaluate_specs
from .optimise import Method, Search, run_searches
from .specs import DriveSpec, table_bounds, table_spec, trapezoid_bounds, trapezoid_spec

__all__ = ["METHOD", "optimise_drives", "select_per_load", "select_range"]

if TYPE_CHECKING:
    from .baselines import SweepSettings

METHOD = Method(recombination=0.7, xatol=1e-3, fatol=1e-3)
"""The baselines' differential evolution + Nelder-Mead settings."""


def optimise_drives(params: MotorParams, s: SweepSettings, kind: str, problems: list[dict],
                    log) -> list[dict]:
    """Optimise one parametrisation ('trapezoid' or 'table') for several problems in
    lock-step.

    Each problem: {'loads': [...], 'x0': [start points]}. Returns per problem
    {'x': best x, 'value': mean speed [mm/s] at the optimisation settings}."""
    b = s.budget
    k = s.waveform_samples
    if kind == "trapezoid":
        bounds = trapezoid_bounds(s.limits, b.min_frequency)

        def to_spec(x):
            return trapezoid_spec(x, s.limits, params)

        popsize, maxiter, nm_iter = b.trap_popsize, b.trap_maxiter, b.trap_nm_iter
    else:
        bounds = table_bounds(s.limits, b.min_frequency)

        def to_spec(x):
            return table_spec(x, s.limits, k)

        popsize, maxiter, nm_iter = b.table_popsize, b.table_maxiter, b.table_nm_iter
    lo = np.array([bb[0] for bb in bounds])
    hi = np.array([bb[1] for bb in bounds])

    def batch_fn(batch):
        specs, loads, owner = [], [], []
        for i, X in batch.items():
            for j, x in enumerate(X):
                spec = to_spec(np.clip(x, lo, hi))  # one drive at each of the problem's loads
                for load in problems[i]["loads"]:
                    specs.append(spec)
                    loads.append(load)
                    owner.append((i, j))
        res = evaluate_specs(params, specs, np.array(loads), s, duration=b.opt_duration,
                             measure_from=b.opt_measure_from)
        out = {i: np.zeros(len(X)) for i, X in batch.items()}
        cnt = {i: np.zeros(len(X)) for i, X in batch.items()}
        for (i, j), v in zip(owner, res.speed * 1e3, strict=True):
            out[i][j] += v
            cnt[i][j] += 1
        return {i: -(out[i] / cnt[i]) for i in out}  # minimise minus the mean speed

    searches = [Search(bounds, p.get("x0", []), popsize * len(bounds), maxiter, nm_iter)
                for p in problems]
    t0 = time.time()
    found, ls = run_searches(batch_fn, searches, METHOD, b.seed)
    log(f"  {kind}: {len(problems)} problem(s), {ls.rounds} rounds, "
        f"{ls.evaluations} candidates, {time.time() - t0:.1f} s")
    return [{"x": r["x"].tolist(), "value": r["value"]} for r in found]


def select_per_load(params: MotorParams, s: SweepSettings, loads,
                    candidates: list[DriveSpec]) -> list[DriveSpec]:
    """Per load, the fastest of ``candidates`` at the evaluation settings."""
    uniq = list({json.dumps(c.to_dict(), sort_keys=True): c for c in candidates}.values())
    flat = [(i, c) for i in range(len(loads)) for c in range(len(uniq))]
    res = evaluate_specs(params, [uniq[c] for _, c in flat],
                         np.array([loads[i] for i, _ in flat]), s,
                         duration=s.duration, measure_from=s.measure_from)
    sp = res.speed.reshape(len(loads), len(uniq))
    return [uniq[int(np.argmax(sp[i]))] for i in range(len(loads))]


def select_range(params: MotorParams, s: SweepSettings, range_loads,
                 candidates: list[DriveSpec]) -> DriveSpec:
    """The candidate with the highest mean speed over the range's loads."""
    flat = [(i, c) for i in range(len(range_loads)) for c in range(len(candidates))]
    res = evaluate_specs(params, [candidates[c] for _, c in flat],
                         np.array([range_loads[i] for i, _ in flat]), s,
                         duration=s.duration, measure_from=s.measure_from)
    sp = res.speed.reshape(len(range_loads), len(candidates)).mean(axis=0)
    return candidates[int(np.argmax(sp))]
