"""Jog, then a final approach from above under heavy loads: a load-aware positioning loop.

Under a hanging weight above about 2.5 N the Delta table played slowly walks a lifted load
*down*: each hand-over between the leg pairs costs the stroke c L that strains the new
pair's contacts, against an unloaded step s0 of about 3 um (docs/drive_modes.md, "Under
load"; ``python -m agents.studies.step_length``). A stop after a fast lift lets the rod
slide back by about c L within about 2 ms. A PID's final approach from below (a small
positive rate) therefore moves the rod away from the target there, which is where the
tuned PMD loop fails to settle. Slow lowering, on the other hand, is monotone and fine
(a few nm per microstep). :class:`FromAbove` uses both facts:

* **heavy load** (L >= ``heavy_load``), rod below the target: jog up at ``jog_rate``
  until the rod is c L + ``margin`` above the target, stop, wait ``wait`` for the slide
  back, then come down;
* **coming down** (rod above the target, any load): lower at the rate that would close
  the gap in ``tau`` (rate = u / (tau x lowering microstep), u the height above the
  target, the microstep (s0 + 2 c L) / 8192 from the closed form), at least
  ``min_rate``, at most ``jog_rate``, and stop (rate 0, a powered hold) once u <= ``stop``;
* **light load**, rod below the target: the same proportional approach upward (microstep
  (s0 - 2 c L) / 8192, at least s0 / 5 / 8192), stopping once u >= -``stop``;
* **holding**: back to coming down if u > ``tolerance``; back to the approach from below
  (a jog under heavy load) if u < -``tolerance``.

The loop reads the position error and the hanging weight from the observation
(``observe_load=True``): unlike a PMD401, which knows nothing of the load, it is told the
weight, as the learned policies of the position task are. s0 and c are the calibrated
motor's, measured by the step-length study; ``heavy_load`` defaults to the closed form's
stall of slow lifting, s0 / (2 c). Batched over N envs like the PMD controllers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_env.physics.microstep import MICROSTEPS_PER_STEP

from .pmd import ERROR_NAMES, MAX_RATE, _Batched, _GainsBase

__all__ = ["ApproachSettings", "FromAbove", "START", "JOG_UP", "WAIT", "DOWN", "UP", "HOLD",
           "LOAD_NAMES"]

START, JOG_UP, WAIT, DOWN, UP, HOLD = 0, 1, 2, 3, 4, 5
"""Phases of :class:`FromAbove` (START: the first step of an episode decides)."""

LOAD_NAMES = ("load_n",)
"""Observation entries that hold the hanging weight [N]."""


@dataclass(frozen=True)
class ApproachSettings(_GainsBase):
    """Settings of :class:`FromAbove` (SI units; the stored set of the position task is in
    configs/closedloop/position.yaml, section ``above``)."""

    step_length: float = 3.018e-6
    """s0: the unloaded Delta step played slowly [m] (step-length study, calibrated set,
    stiction law: 3.018 um)."""
    pair_compliance: float = 6.146e-7
    """c: the sag per newton of the rod resting on one leg pair [m/N] (the same study:
    614.6 nm/N); the stroke one hand-over costs is c L."""
    heavy_load: float = 2.455
    """Loads at or above this [N] are approached from above only (default s0 / (2 c),
    where slow lifting stalls)."""
    margin: float = 3e-7
    """How far above c L to stop a heavy lift [m] (the slide-back varies with the phase
    at the stop)."""
    wait: float = 2e-3
    """Time at rate 0 after a heavy lift before coming down [s] (the slide-back takes
    about 2 ms)."""
    tau: float = 1e-3
    """Time constant of the proportional approach down [s]."""
    tau_up: float = 1.5e-3
    """Time constant of the proportional approach up under light loads [s]."""
    min_rate: float = 1e4
    """Slowest approach rate [microsteps/s] (about 1 microstep per 100 us period)."""
    stop: float = 6e-9
    """Stop (rate 0) once this close to the target from the side approached [m]."""
    tolerance: float = 1e-8
    """Leave the hold once the error exceeds this [m] (the task's band)."""
    jog_rate: float = 1.927e7
    """Jog rate [microsteps/s] (action 0.98, the top speed at every load)."""

    _POSITIVE = ("step_length", "pair_compliance", "tau", "tau_up", "min_rate", "tolerance",
                 "jog_rate")


class FromAbove(_Batched):
    """Jog, then approach the target from above under heavy loads, for N envs at once.

    ``FromAbove(settings, observation_names, num_envs=N, dt=control_period, max_rate=...,
    rate_curve=...)``; ``act(obs)`` (N, D) -> actions (N, 1); ``from_env(env, settings)``
    reads the names, period, max rate and rate curve off an env, which must observe the
    load (``observe_load=True``). ``rate_from(error_m, load_n)`` steps it on raw signals.
    """

    _state_names = ("phase", "timer")
    _roles = {"error": (ERROR_NAMES, 1e-6), "load": (LOAD_NAMES, 1.0)}

    def __init__(self, settings: ApproachSettings | None = None,
                 observation_names: Sequence[str] = (), num_envs: int = 1, dt: float = 1e-4,
                 max_rate: float = MAX_RATE, rate_curve: float = 3.0,
                 names: dict[str, str] | None = None):
        if settings is None:
            settings = ApproachSettings()
        if not isinstance(settings, ApproachSettings):
            raise TypeError(f"settings must be ApproachSettings, got {type(settings).__name__}")
        self.settings = settings
        super().__init__(observation_names, num_envs, dt, max_rate, rate_curve, names)

    def rate_from(self, error, load) -> np.ndarray:
        """Position errors e = target - reading (N,) [m] and loads (N,) [N] -> rates (N,)
        [microsteps/s]; advances the phases."""
        s = self.settings
        u = -np.asarray(error, float)  # height above the target
        load = np.asarray(load, float)
        heavy = load >= s.heavy_load
        cl = s.pair_compliance * load
        ph = self.phase
        tm = self.timer
        low_side = np.where(heavy, JOG_UP, UP)  # how to come up from below
        ph = np.where(ph == START, np.where(u > 0.0, DOWN, low_side), ph)
        ph = np.where((ph == JOG_UP) & (u >= cl + s.margin), WAIT, ph)
        tm = np.where(ph == WAIT, tm + self.dt, 0.0)
        waited = (ph == WAIT) & (tm >= s.wait - 1e-12)
        ph = np.where(waited, np.select([u > s.stop, u < -s.tolerance], [DOWN, low_side],
                                        HOLD), ph)
        ph = np.where((ph == DOWN) & (u <= s.stop), HOLD, ph)
        ph = np.where((ph == UP) & (u >= -s.stop), HOLD, ph)
        ph = np.where(((ph == HOLD) | (ph == DOWN)) & (u < -s.tolerance), low_side, ph)
        ph = np.where((ph == HOLD) & (u > s.tolerance), DOWN, ph)
        self.phase = ph.astype(float)
        self.timer = tm
        ml_down = (s.step_length + 2.0 * cl) / MICROSTEPS_PER_STEP
        ml_up = np.maximum(s.step_length - 2.0 * cl, 0.2 * s.step_length) / MICROSTEPS_PER_STEP
        down = np.clip(u / (s.tau * ml_down), s.min_rate, s.jog_rate)
        up = np.clip(-u / (s.tau_up * ml_up), s.min_rate, s.jog_rate)
        self.rate = np.select([ph == JOG_UP, ph == DOWN, ph == UP], [s.jog_rate, -down, up],
                              0.0)
        return self.rate

    def act(self, obs) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, float))
        return self.to_action(self.rate_from(self._read(obs, "error"),
                                             self._read(obs, "load")))
