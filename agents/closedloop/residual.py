"""Residual control: a learned correction on top of a closed-loop baseline.

The env gets ``clip(baseline(obs) + scale x correction(obs), -limit, limit)`` in the
microstep action mode, where ``baseline`` is one of the task's loops
(:data:`agents.closedloop.baselines.BASELINES`: the tuned PMD loop, or on the position task
the jog heuristic or :class:`~agents.closedloop.approach.FromAbove`) and ``correction`` a
policy's action in [-1, 1] (residual policy learning: Johannink et al. 2019, Silver et al.
2018). With ``gate`` the correction is zeroed wherever the baseline's ``correctable()`` is
False (FromAbove: in the period that lands its stop, while it holds, and in the last
micrometre of its hover). The same
:class:`Residual` object combines the actions during training (inside
:class:`agents.rl.residual_env.ResidualVecEnv`) and in the evaluation, so the learned
controller evaluated is the one trained.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .pmd import _Batched

__all__ = ["Residual"]


class Residual(_Batched):
    """``baseline`` plus ``scale`` x ``correction``, clipped to +/- ``limit``, for N envs
    at once.

    ``correction``: obs (N, D) -> actions (N, 1) in [-1, 1] (a policy), or None when the
    corrections are handed to :meth:`combine` directly (training). ``bind(env)``,
    ``reset(...)`` and ``predict`` are the baseline's (its state is the only state)."""

    def __init__(self, baseline: _Batched, scale: float,
                 correction: Callable[[np.ndarray], np.ndarray] | None = None,
                 limit: float = 1.0, gate: bool = False):
        if not isinstance(baseline, _Batched):
            raise TypeError(f"baseline must be a controller of agents.closedloop, got "
                            f"{type(baseline).__name__}")
        scale = float(scale)
        if not (np.isfinite(scale) and 0.0 < scale <= 2.0):
            raise ValueError(f"scale = {scale!r} is invalid: it must be in (0, 2]")
        limit = float(limit)
        if not (np.isfinite(limit) and 0.0 < limit <= 1.0):
            raise ValueError(f"limit = {limit!r} is invalid: it must be in (0, 1]")
        self.baseline = baseline
        self.scale = scale
        self.correction = correction
        self.limit = limit
        if not isinstance(gate, bool):
            raise ValueError(f"gate = {gate!r} is invalid: it must be true or false")
        self.gate = gate

    @property
    def num_envs(self) -> int:
        return self.baseline.num_envs

    def bind(self, env):
        self.baseline.bind(env)
        return self

    def reset(self, n: int | None = None, idx=None) -> None:
        self.baseline.reset(n, idx)

    def combine(self, obs, correction) -> np.ndarray:
        """Env actions (N, 1) for observations (N, D) and corrections (N, 1) in [-1, 1]
        (clipped first, as the env clips actions), the sum clipped to +/- ``limit``; steps
        the baseline's state once."""
        base = self.baseline.act(obs)
        c = np.clip(np.asarray(correction, float).reshape(base.shape), -1.0, 1.0)
        if self.gate:  # the baseline says where it takes no correction
            c = np.where(self.baseline.correctable()[:, None], c, 0.0)
        return np.clip(base + self.scale * c, -self.limit, self.limit)

    def act(self, obs) -> np.ndarray:
        if self.correction is None:
            raise ValueError("this Residual has no correction policy: give corrections to "
                             "combine(obs, correction)")
        obs = np.atleast_2d(np.asarray(obs, float))
        return self.combine(obs, self.correction(obs))
