"""The case sets the closed-loop tasks are evaluated on (``piezo-eval --cases``).

* ``held-out``: the fixed held-out sets the results are reported on
  (:data:`~agents.closedloop.evaluate.HELD_OUT_MOVES` x both signs x
  :data:`~agents.closedloop.evaluate.HELD_OUT_LOADS`, or
  :data:`~agents.closedloop.evaluate.HELD_OUT_PROFILES` x the loads).
* ``validation``: a larger set drawn once, from a fixed seed, in the held-out sets' design.
  Position: :data:`VALIDATION_MOVES` move sizes spread log-uniformly over the held-out
  sizes (1-200 um), each lifting and lowering. Tracking: :data:`VALIDATION_PROFILES`
  profiles of four segments, levels log-uniform in magnitude over the held-out profiles'
  (0.2-4 mm/s), random signs and ramps. Each under every load of :data:`VALIDATION_LOADS`
  (the weight stepping from L to 6 N - L at 60 % of the episode, as in the held-out set).
  It is the set on which to choose between models and settings: none of its cases is a
  held-out one, and 7 loads x 8 profiles (or x 16 moves) resolve differences that the
  held-out set's 8 (or 32) cases cannot.
* ``tuning``: the PMD loops' tuning cases (:func:`agents.closedloop.tuning.tuning_cases`).

A tracking case's weight steps from L to 6 N - L (0 N above it) at 60 % of the episode in
every set (:func:`~agents.closedloop.evaluate.track_cases`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .evaluate import (
    HELD_OUT_LOADS,
    HELD_OUT_MOVES,
    HELD_OUT_PROFILES,
    MoveCase,
    move_cases,
    track_cases,
)

__all__ = [
    "CASE_SETS",
    "VALIDATION_LOADS",
    "VALIDATION_MOVES",
    "VALIDATION_PROFILES",
    "VALIDATION_SEED",
    "validation_moves",
    "validation_profiles",
    "set_loads",
    "cases_for",
]

CASE_SETS = ("held-out", "validation", "tuning")
"""The case sets, in the order ``piezo-eval --cases`` lists them."""

VALIDATION_SEED = 20261217
"""Seed of the validation set's one draw (fixed: the set is the same in every run)."""
VALIDATION_LOADS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
"""Hanging weights of the validation set [N]: the held-out range at 1 N spacing."""
VALIDATION_MOVES = 8
"""Move sizes the validation set draws (each run lifting and lowering)."""
VALIDATION_PROFILES = 8
"""Reference profiles the validation set draws."""
VALIDATION_SPEEDS = (0.2e-3, 4e-3)
"""Range of the validation profiles' level magnitudes [m/s]: that of the held-out
profiles' levels."""


def _rng(stream: int) -> np.random.Generator:
    return np.random.default_rng([VALIDATION_SEED, stream])


def validation_moves(n: int = VALIDATION_MOVES) -> tuple[float, ...]:
    """``n`` move sizes [m] over the held-out sizes' range, ascending: one log-uniform draw
    in each of ``n`` equal parts of the log range (stratified, so that the sizes spread over
    the range)."""
    lo, hi = math.log(min(HELD_OUT_MOVES)), math.log(max(HELD_OUT_MOVES))
    u = (np.arange(n) + _rng(0).random(n)) / n
    moves = np.exp(lo + (hi - lo) * u)
    return tuple(float(m) for m in moves)


def validation_profiles(n: int = VALIDATION_PROFILES, segments: int = 4) -> tuple:
    """``n`` reference profiles (levels [m/s], ramps, name 'V1'..), each of ``segments``
    levels log-uniform in magnitude over :data:`VALIDATION_SPEEDS` with a random sign,
    each segment entered by a ramp with probability 1/2."""
    rng = _rng(1)
    lo, hi = (math.log(v) for v in VALIDATION_SPEEDS)
    out = []
    for k in range(n):
        mags = np.exp(rng.uniform(lo, hi, segments))
        signs = np.where(rng.random(segments) < 0.5, -1.0, 1.0)
        ramps = rng.random(segments) < 0.5
        out.append((tuple(float(x) for x in signs * mags),
                    tuple(bool(r) for r in ramps), f"V{k + 1}"))
    return tuple(out)


def set_loads(case_set: str) -> tuple[float, ...]:
    """The hanging weights [N] of ``case_set`` (:data:`CASE_SETS`)."""
    if case_set == "tuning":
        from .tuning import TUNING_LOADS

        return tuple(TUNING_LOADS)
    if case_set == "validation":
        return VALIDATION_LOADS
    if case_set == "held-out":
        return HELD_OUT_LOADS
    raise ValueError(f"case_set = {case_set!r} is invalid: expected one of "
                     f"{', '.join(CASE_SETS)}")


def cases_for(task: str, loads: Sequence[float] | None = None,
              directions: Sequence[str] = ("lift", "lower"), case_set: str = "held-out"
              ) -> list:
    """The cases of ``task`` ('position' or 'tracking') in ``case_set``
    (:data:`CASE_SETS`); ``loads`` [N] replaces the set's loads, and ``directions`` keeps
    the position moves of those directions."""
    lds = set_loads(case_set)  # (checks case_set)
    if loads is not None:
        lds = tuple(float(x) for x in loads)
    if task not in ("position", "tracking"):
        raise ValueError(f"task must be 'position' or 'tracking', got {task!r}")
    if case_set == "tuning":
        from .tuning import tuning_cases

        cs = tuning_cases(task, lds)
    elif task == "position":
        cs = move_cases(HELD_OUT_MOVES if case_set == "held-out" else validation_moves(), lds)
    else:
        cs = track_cases(
            HELD_OUT_PROFILES if case_set == "held-out" else validation_profiles(), lds)
    return [c for c in cs if not isinstance(c, MoveCase)
            or ("lift" if c.move > 0 else "lower") in directions]
