"""How soon can ANY controller settle a move of the position task? Evidence on its target.

``python -m agents.studies.settle_floor [--json PATH] [--cases held-out|validation]``

The position task's settle time (:class:`piezo_env.tasks.position.MoveMetrics`) is the
time of the first control-period sample from which the error stays within the tolerance.
No controller can have a sample inside the band before the rod has physically reached it.
The *reach floor* of a case is the first sample at which the rod, walked from the
episode's start at a constant action toward the target, is no longer short of the band
(sign(d) e <= tolerance; at up to 12 mm/s the rod covers ~1.2 um per 100 us period, so
it can pass the +/- 10 nm band between two samples, and the floor is then the sample
after), taken as the earliest over :data:`ACTIONS`.

The fastest constant action is not the largest: above about 0.98 the slew-limited gait
collapses (docs/drive_modes.md), so the set spans the top of the range finely. The floor
is a bound under one assumption: no time-varying drive gets the rod to the band sooner
than the best constant one. It is an optimistic bound: it spends no time on braking or on
the final approach, which is where the tuned loop and the learned policies spend most of
theirs (the study prints the tuned loop beside the floor).

The target of the position task is a median settle time of at most 1/1.5 of the tuned
loop's; the median of the floors over the held-out moves shows how much of that is
physics (travel at the top speed under each load) and how much is control.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Mapping, Sequence

import numpy as np

from agents.closedloop.evaluate import run_cases
from agents.studies import write_json

__all__ = ["ENV_ID", "ACTIONS", "reach_floors", "settle_times", "main"]

ENV_ID = "PiezoLegsPosition-v0"

ACTIONS = (0.5, 0.8, 0.9, 0.95, 0.97, 0.975, 0.98, 0.985, 0.99, 1.0)
"""Constant actions (|a|, toward the target) the floor is taken over."""


def _run_constant(cases, level: float, env_kwargs):
    """Traces of every case walked at constant action ``level`` x sign(move)."""
    signs = np.array([[np.sign(c.move)] for c in cases], float)
    res = run_cases(lambda obs: level * signs, ENV_ID, cases, env_kwargs=env_kwargs,
                    record=True)
    return res.trace


def _first_reach(trace, cases, tolerance: float) -> np.ndarray:
    """(C,) time [s] of the first sample with sign(d) e <= tolerance (inf: never)."""
    e = np.asarray(trace["error_m"], float)  # (steps, C), NaN after an episode's end
    s = np.array([np.sign(c.move) for c in cases], float)
    reached = np.nan_to_num(s * e, nan=np.inf) <= tolerance
    t = np.asarray(trace["t"], float)
    first = np.where(reached.any(axis=0), reached.argmax(axis=0), -1)
    return np.where(first >= 0, t[np.maximum(first, 0)], np.inf)


def reach_floors(cases: Sequence, env_kwargs: Mapping | None = None,
                 actions: Sequence[float] = ACTIONS, tolerance: float | None = None) -> dict:
    """Reach floors [s] of ``cases`` (:class:`~agents.closedloop.evaluate.MoveCase`) on
    the position env (``env_kwargs`` for ``gym.make_vec``; default the registered env),
    over the constant ``actions`` (each in (0, 1]).

    Returns ``floor_s`` (C,), the earliest reach over the actions; ``action`` (C,), the
    action that gave it; ``reach_s`` (A, C), every action's reach; and ``tolerance_m``.
    """
    from piezo_env.tasks.position import PositionOptions

    cases = list(cases)
    if not cases:
        raise ValueError("no cases")
    acts = [float(a) for a in actions]
    if not acts or not all(0.0 < a <= 1.0 for a in acts):
        raise ValueError(f"actions = {actions!r} is invalid: each must be in (0, 1]")
    kw = dict(env_kwargs or {})
    if tolerance is None:
        tolerance = PositionOptions(**(kw.get("task_options") or {})).tolerance
    reach = np.stack([_first_reach(_run_constant(cases, a, kw), cases, tolerance)
                      for a in acts])
    best = reach.argmin(axis=0)
    return {"floor_s": reach.min(axis=0), "action": np.asarray(acts)[best],
            "reach_s": reach, "tolerance_m": float(tolerance)}


def settle_times(controller, cases, env_kwargs: Mapping | None = None) -> np.ndarray:
    """(C,) settle times [s] of ``controller`` on ``cases`` (one replica, no dither)."""
    res = run_cases(controller, ENV_ID, list(cases), env_kwargs=dict(env_kwargs or {}))
    return np.array([r["settle_time_s"] for r in res.rows], float)


def main(argv=None) -> int:
    from agents.closedloop.case_sets import cases_for
    from agents.closedloop.tuning import baseline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the floors here")
    ap.add_argument("--cases", choices=("held-out", "validation"), default="held-out")
    args = ap.parse_args(argv)
    cases = cases_for("position", case_set=args.cases)
    fl = reach_floors(cases)
    pmd = settle_times(baseline("position"), cases)
    floor = fl["floor_s"]
    med_floor, med_pmd = statistics.median(floor), statistics.median(pmd)
    print(f"{'case':<24} {'floor [ms]':>10} {'at action':>9} {'tuned PMD [ms]':>14}")
    for c, f, a, p in zip(cases, floor, fl["action"], pmd, strict=True):
        print(f"{c.label:<24} {f * 1e3:>10.1f} {a:>9.3f} {p * 1e3:>14.1f}")
    print(f"median: floor {med_floor * 1e3:.1f} ms, tuned PMD {med_pmd * 1e3:.1f} ms, "
          f"target (1/1.5 x PMD) {med_pmd / 1.5 * 1e3:.1f} ms; floor / PMD "
          f"{med_floor / med_pmd:.3f}")
    out = {"cases": [c.label for c in cases], "case_set": args.cases,
           "tolerance_m": fl["tolerance_m"], "actions": list(ACTIONS),
           "floor_s": floor.tolist(), "floor_action": fl["action"].tolist(),
           "pmd_settle_s": pmd.tolist(), "median_floor_s": med_floor,
           "median_pmd_s": med_pmd, "target_median_s": med_pmd / 1.5}
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
