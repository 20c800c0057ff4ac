"""Jog-then-microstep: the simplest closed loop a PMD401-class driver can be run in.

:class:`JogMicrostep` jogs at the full rate towards the target until the error is within
``jog_window``, then microsteps at ``fine_rate`` until it is within ``tolerance``, then
stops (rate 0, a powered hold). A stopped env stays stopped unless ``rearm`` is set: then
it goes back to microstepping once the error grows past ``rearm`` (as a driver that
re-enters its final approach when the encoder leaves the target window).

Batched over N envs like the PMD controllers: phase arrays (N,), ``reset``, ``act(obs)``
-> actions (N, 1), ``predict``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .pmd import ERROR_NAMES, MAX_RATE, _Batched, _check

__all__ = ["JOG", "FINE", "STOP", "JogMicrostep"]

JOG, FINE, STOP = 0, 1, 2
"""Phases of :class:`JogMicrostep`."""


class JogMicrostep(_Batched):
    """Jog at ``jog_rate`` (None: the driver's max rate) while |e| > ``jog_window``,
    microstep at ``fine_rate`` while |e| > ``tolerance``, then stop. Rates in
    microsteps/s, distances in m."""

    _state_names = ("phase",)
    _roles = {"error": (ERROR_NAMES, 1e-6)}

    def __init__(self, jog_window: float = 2e-6, tolerance: float = 5e-9,
                 fine_rate: float = 2e5, jog_rate: float | None = None,
                 rearm: float | None = None, observation_names: Sequence[str] = (),
                 num_envs: int = 1, dt: float = 1e-4, max_rate: float = MAX_RATE,
                 rate_curve: float = 3.0, names: dict[str, str] | None = None):
        self.jog_window = _check("jog_window", jog_window)
        self.tolerance = _check("tolerance", tolerance)
        self.fine_rate = _check("fine_rate", fine_rate, lo_open=True)
        self.jog_rate = None if jog_rate is None else _check("jog_rate", jog_rate,
                                                             lo_open=True)
        self.rearm = None if rearm is None else _check("rearm", rearm)
        super().__init__(observation_names, num_envs, dt, max_rate, rate_curve, names)

    def rate_from(self, error) -> np.ndarray:
        """Position errors (N,) [m] -> rates (N,) [microsteps/s]; updates the phases."""
        e = np.asarray(error, float)
        a = np.abs(e)
        ph = self.phase
        ph = np.where((ph == JOG) & (a <= self.jog_window), FINE, ph)
        ph = np.where((ph == FINE) & (a <= self.tolerance), STOP, ph)
        if self.rearm is not None:
            ph = np.where((ph == STOP) & (a > self.rearm), FINE, ph)
        self.phase = ph.astype(float)
        jog = self.max_rate if self.jog_rate is None else self.jog_rate
        speed = np.select([ph == JOG, ph == FINE], [jog, self.fine_rate], 0.0)
        self.rate = np.sign(e) * speed
        return self.rate

    def act(self, obs) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, float))
        return self.to_action(self.rate_from(self._read(obs, "error")))
