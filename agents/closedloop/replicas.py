"""Dithered replicas of a held-out evaluation: how much one deterministic episode per case
says.

Under load, stick-slip makes a closed loop sensitive to the smallest change of its actions:
the same controller can turn a difference in the last digits of an action into another
episode. One deterministic run per case is then one draw of what the controller does on
that case. :func:`run_replicas` runs every case ``replicas`` times in one batch: replica 0
with the controller's own actions (the undithered run, identical to :func:`run_cases`) and
replicas 1 .. K-1 with every action dithered uniformly by +/- ``dither`` (action units;
the default 1e-6 is far below anything a controller means, a rate change of one part in a
million). Metrics pooled over the replicas (means, fractions, medians) rank controllers
on what they do near each case, not on one episode's luck.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .evaluate import EvalResult, run_cases

__all__ = ["DEFAULT_DITHER", "MAX_REPLICAS", "check_replicas", "run_replicas"]

DEFAULT_DITHER = 1e-6
"""Half-width of the uniform action dither of replicas 1 .. K-1 [action units]."""
MAX_REPLICAS = 64
"""Largest number of replicas per case."""


def check_replicas(replicas, dither) -> tuple[int, float]:
    """(replicas, dither) validated: an integer in [1, MAX_REPLICAS] and a number in
    (0, 0.1] action units; ValueError naming the bad one and its range."""
    ok = isinstance(replicas, (int, np.integer)) and not isinstance(replicas, bool)
    if not ok or not 1 <= int(replicas) <= MAX_REPLICAS:
        raise ValueError(f"replicas = {replicas!r} is invalid: it must be an integer in "
                         f"[1, {MAX_REPLICAS}]")
    ok = isinstance(dither, (int, float, np.integer, np.floating)) and \
        not isinstance(dither, bool)
    if not ok or not np.isfinite(float(dither)) or not 0.0 < float(dither) <= 0.1:
        raise ValueError(f"dither = {dither!r} is invalid: it must be a number in (0, 0.1] "
                         "action units")
    return int(replicas), float(dither)


def run_replicas(controller, env_id: str, cases: Sequence, replicas: int = 1,
                 dither: float = DEFAULT_DITHER, *, seed: int = 0, dither_seed: int = 0,
                 **kwargs) -> EvalResult:
    """Every case run ``replicas`` times as one batch (replica-major: the first len(cases)
    sub-envs are replica 0, undithered; the others dithered by +/- ``dither``), one row per
    case and replica with its ``replica`` index. ``replicas = 1`` is :func:`run_cases`.
    Keywords as :func:`run_cases` (``env_kwargs``, ``record``)."""
    replicas, dither = check_replicas(replicas, dither)
    cases = list(cases)
    if not cases:
        raise ValueError("no cases to run")
    batch = cases * replicas
    amp = np.repeat(np.r_[0.0, np.full(replicas - 1, dither)], len(cases))
    res = run_cases(controller, env_id, batch, seed=seed, dither=amp,
                    dither_seed=dither_seed, **kwargs)
    for i, row in enumerate(res.rows):
        row["replica"] = i // len(cases)
    return res
