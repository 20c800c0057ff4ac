"""Hover above the target, stop, climb back to it under heavy loads: a load-aware loop.

Under a hanging weight above about 2.5 N the Delta table played slowly walks a lifted load
*down*: each hand-over between the leg pairs costs the stroke c L that strains the new
pair's contacts, against an unloaded step s0 of about 3 um (docs/drive_modes.md, "Under
load"; ``python -m agents.studies.step_length``). The rod lifts only when the table plays
fast, and a stop then lets it slide back. From rest it can still rise, by microsteps, to
the end of the rising segment of the sawtooth it sits on (the climb, 0.3 to 1.2 um), and
slow lowering is monotone (a few nm per microstep). So a heavy lift that ends at rest at
the target must stop above the target by the slide-back less the climb;
``python -m agents.studies.lift_overshoot`` measures that floor, close to c L - s0 / 2
(2.1 um at 6 N). :class:`FromAbove` is built to come close to it:

* **hover** (heavy load, L >= ``heavy_load``, rod below the target): walk at the rate that
  holds the load (the stall rate r_s(L), a fit of the speed curve), corrected in
  proportion to the distance to the hover height u_h = c L - s0 / 2 + ``margin`` above the
  target and to the speed (from far below the correction saturates at the jog rate; above
  u_h it walks down at no less than ``hover_floor`` r_s);
* **stop**: once the rod hovers within ``hover_band`` of u_h, slower than ``hover_speed``,
  play on to table phase ``stop_phase`` (the last period lands on it exactly) and stop;
  wait ``wait`` for the slide-back;
* **climb** (heavy load, rod below the target): microsteps up at the rate that would
  close the gap in ``tau_up`` on the rising segment (``climb_microstep`` per microstep),
  at most ``climb_rate``, stopping once u >= -``stop`` (or, inside the band, once the rod
  stops rising: the segment's top); if a hand-over drops the rod by
  ``drop`` below the best height of the climb, hover again;
* **coming down** (rod above the target, any load): lower at the rate that would close
  the gap in ``tau`` (rate = u / (tau x lowering microstep), u the height above the
  target, the microstep (s0 + 2 c L) / 8192 from the closed form), at least
  ``min_rate``, at most ``jog_rate``, and stop (rate 0, a powered hold) once u <= ``stop``;
* **light load**, rod below the target: the same proportional approach upward (microstep
  (s0 - 2 c L) / 8192, at least s0 / 5 / 8192), stopping once u >= -``stop``;
* **holding**: back to coming down if u > ``tolerance``; below -``tolerance``, back to
  the climb (heavy load) or the approach from below (light load).

The loop reads the position error, the encoder's speed estimate, the previous action and
the hanging weight from the observation (``observe_load=True``). Unlike a PMD401, which
knows nothing of the load, it is told the weight, as the learned policies of the position
task are; like a PMD401, it knows where in its table it is: it counts the microsteps the
previous actions played (the table starts at phase 0 at every reset). s0 and c are the
calibrated motor's, measured by the step-length study; ``heavy_load`` defaults to the
closed form's stall of slow lifting, s0 / (2 c). Batched over N envs like the PMD
controllers. (The name is kept from the loop's first version, which jogged past the
slide-back and always came down; heavy lifts still pass the target from above, by the
hover height.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_env.physics.microstep import MICROSTEPS_PER_STEP

from .pmd import ERROR_NAMES, MAX_RATE, VELOCITY_NAMES, _Batched, _GainsBase, action_to_rate

__all__ = ["ApproachSettings", "FromAbove", "START", "HOVER", "WAIT", "DOWN", "UP", "HOLD",
           "CLIMB", "LOAD_NAMES", "ACTION_NAMES"]

START, HOVER, WAIT, DOWN, UP, HOLD, CLIMB = 0, 1, 2, 3, 4, 5, 6
"""Phases of :class:`FromAbove` (START: the first step of an episode decides)."""

LOAD_NAMES = ("load_n",)
"""Observation entries that hold the hanging weight [N]."""

ACTION_NAMES = ("prev_action",)
"""Observation entries that hold the previous action (the one the env played)."""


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
    """Loads at or above this [N] are lifted by hover, stop and climb (default s0 / (2 c),
    where slow lifting stalls)."""
    stall_rate_slope: float = 1.705e6
    """The stall rate r_s(L) = ``stall_rate_slope`` (L - ``stall_rate_load``) [microsteps/s
    per N]: the rate at which the table neither lifts nor lowers the load (a straight line
    through the speed curve's zeros at 3 to 6 N, within 0.5 %)."""
    stall_rate_load: float = 1.747
    """Where that straight line crosses rate 0 [N] (a fit parameter, not a load the motor
    stalls at)."""
    margin: float = 2.5e-7
    """Hover this far above c L - s0 / 2 [m] (so that the rest after the stop lies inside
    the climb below the target)."""
    rate_gain: float = 3e-10
    """Speed per rate above the stall rate [m per microstep] (the speed curve's slope at
    its zero, 4 to 6 N); scales the hover's correction."""
    tau_hover: float = 1e-3
    """Time constant of the hover's correction [s]."""
    hover_damping: float = 5e-4
    """Speed term of the hover's correction [s] (u_h - u - hover_damping x v)."""
    hover_floor: float = 0.5
    """The hover's slowest rate, as a fraction of the stall rate (a rod above the hover
    height walks down; at rates near 0 it would rest there instead)."""
    hover_band: float = 1.5e-7
    """Stop once within this of the hover height [m] ..."""
    hover_speed: float = 5e-4
    """... and slower than this [m/s]."""
    stop_phase: float = 0.9
    """Table phase of the stop [cycles], [0, 1) (the climb after it is 0.7 to 0.9 um at 3
    to 6 N; lift-overshoot study)."""
    wait: float = 2e-3
    """Time at rate 0 after a stop before climbing or coming down [s] (the slide-back
    takes about 2 ms)."""
    climb_microstep: float = 5.8e-10
    """Rod rise per microstep on a rising segment [m] (4.74 um per table cycle / 8192, the
    same at every load)."""
    climb_rate: float = 4.096e5
    """Fastest climb [microsteps/s] (50 table steps/s: quasi-static)."""
    lock_window: float = 1e-6
    """With a gated residual on top (``residual.gate``), corrections are off in the hover
    from this far below its height on [m], in the period that lands the stop and while
    the loop holds: there the overshoot and the final error are the loop's."""
    drop: float = 2e-7
    """A climb that loses this much below its best height has met a hand-over [m]."""
    tau: float = 1e-3
    """Time constant of the proportional approach down [s]."""
    tau_up: float = 1.5e-3
    """Time constant of the climb and of the approach up under light loads [s]."""
    min_rate: float = 1e4
    """Slowest approach rate [microsteps/s] (about 1 microstep per 100 us period)."""
    stop: float = 6e-9
    """Stop (rate 0) once this close to the target from the side approached [m]."""
    tolerance: float = 1e-8
    """Leave the hold once the error exceeds this [m] (the task's band)."""
    jog_rate: float = 1.927e7
    """Jog rate [microsteps/s] (action 0.98, the top speed at every load)."""

    _POSITIVE = ("step_length", "pair_compliance", "stall_rate_slope", "rate_gain",
                 "tau_hover", "hover_band", "hover_speed", "climb_microstep", "climb_rate",
                 "drop", "tau", "tau_up", "min_rate", "tolerance", "jog_rate")

    def __post_init__(self):
        super().__post_init__()
        if not self.stop_phase < 1.0:
            raise ValueError(f"stop_phase = {self.stop_phase!r} is invalid: it must be in "
                             "[0, 1) cycles")


class FromAbove(_Batched):
    """Hover, stop and climb under heavy loads, approach from either side under light
    ones, for N envs at once.

    ``FromAbove(settings, observation_names, num_envs=N, dt=control_period, max_rate=...,
    rate_curve=...)``; ``act(obs)`` (N, D) -> actions (N, 1); ``from_env(env, settings)``
    reads the names, period, max rate and rate curve off an env, which must observe the
    load (``observe_load=True``). ``rate_from(error_m, load_n, velocity_mps, played)``
    steps it on raw signals.
    """

    _state_names = ("phase", "timer", "table", "best", "locked")
    _roles = {"error": (ERROR_NAMES, 1e-6), "velocity": (VELOCITY_NAMES, 1e-3),
              "action": (ACTION_NAMES, 1.0), "load": (LOAD_NAMES, 1.0)}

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

    def hover_height(self, load) -> np.ndarray:
        """u_h = c L - s0 / 2 + margin [m] above the target, for loads (N,) [N]."""
        s = self.settings
        return s.pair_compliance * np.asarray(load, float) - 0.5 * s.step_length + s.margin

    def stall_rate(self, load) -> np.ndarray:
        """r_s(L) [microsteps/s] (>= 0) for loads (N,) [N]."""
        s = self.settings
        return np.maximum(s.stall_rate_slope * (np.asarray(load, float) - s.stall_rate_load),
                          0.0)

    def rate_from(self, error, load, velocity=None, played=None) -> np.ndarray:
        """Position errors e = target - reading (N,) [m], loads (N,) [N], speed estimates
        (N,) [m/s] (None: 0) and the rates the previous period played (N,)
        [microsteps/s] (None: this controller's last command) -> rates (N,)
        [microsteps/s]; advances the phases and the table count."""
        s = self.settings
        u = -np.asarray(error, float)  # height above the target
        load = np.asarray(load, float)
        v = np.zeros_like(u) if velocity is None else np.asarray(velocity, float)
        played = self.rate if played is None else np.asarray(played, float)
        self.table = self.table + played * self.dt
        heavy = load >= s.heavy_load
        low_side = np.where(heavy, HOVER, UP)  # how to come up from below
        ph, tm, best = self.phase, self.timer, self.best
        u_h = self.hover_height(load)
        ph = np.where(ph == START, np.where(u > 0.0, DOWN, np.where(heavy, HOVER, UP)), ph)
        # hover: stall rate + a correction towards u_h
        r_s = self.stall_rate(load)
        hover = r_s + (u_h - u - s.hover_damping * v) / (s.tau_hover * s.rate_gain)
        hover = np.clip(hover, s.hover_floor * r_s, s.jog_rate)
        steady = (ph == HOVER) & (np.abs(u - u_h) <= s.hover_band) & (np.abs(v) <= s.hover_speed)
        m = MICROSTEPS_PER_STEP
        gap = np.mod(s.stop_phase - np.mod(self.table, m) / m, 1.0) * m  # microsteps
        land = steady & (hover > 0.0) & (gap <= hover * self.dt)
        # the end of the wait
        tm = np.where(ph == WAIT, tm + self.dt, 0.0)
        waited = (ph == WAIT) & (tm >= s.wait - 1e-12)
        ph = np.where(waited, np.select([u > s.stop, u < -s.stop], [DOWN, CLIMB], HOLD), ph)
        # the climb: best height so far; a drop means a hand-over: hover again
        best = np.where(ph == CLIMB, np.where(self.phase == CLIMB, np.maximum(best, u), u), u)
        ph = np.where((ph == CLIMB) & (u < best - s.drop), HOVER, ph)
        ph = np.where((ph == CLIMB) & ((u >= -s.stop) | ((u >= -s.tolerance) & (u < best))),
                      HOLD, ph)  # at the target, or inside the band at the segment's top
        ph = np.where((ph == DOWN) & (u <= s.stop), HOLD, ph)
        ph = np.where((ph == UP) & (u >= -s.stop), HOLD, ph)
        ph = np.where(((ph == HOLD) | (ph == DOWN)) & (u < -s.tolerance), low_side, ph)
        ph = np.where((ph == HOLD) & (u > s.tolerance), DOWN, ph)
        ml_down = (s.step_length + 2.0 * s.pair_compliance * load) / m
        ml_up = np.maximum(s.step_length - 2.0 * s.pair_compliance * load,
                           0.2 * s.step_length) / m
        down = np.clip(u / (s.tau * ml_down), s.min_rate, s.jog_rate)
        up = np.clip(-u / (s.tau_up * ml_up), s.min_rate, s.jog_rate)
        climb = np.clip(-u / (s.tau_up * s.climb_microstep), s.min_rate, s.climb_rate)
        rate = np.select([land, ph == HOVER, ph == DOWN, ph == UP, ph == CLIMB],
                         [gap / self.dt, hover, -down, up, climb], 0.0)
        ph = np.where(land, WAIT, ph)
        self.locked = (land | (ph == HOLD)
                       | ((ph == HOVER) & (u >= u_h - s.lock_window))).astype(float)
        self.phase = ph.astype(float)
        self.timer = np.where(land, 0.0, tm)
        self.best = best
        self.rate = rate
        return rate

    def correctable(self) -> np.ndarray:
        """Not in the period that lands the stop on its table phase, not while holding,
        and not in the hover from ``lock_window`` below its height on (see
        :class:`ApproachSettings`)."""
        return self.locked == 0.0

    def act(self, obs) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, float))
        played = action_to_rate(self._read(obs, "action"), self.max_rate, self.rate_curve)
        return self.to_action(self.rate_from(self._read(obs, "error"), self._read(obs, "load"),
                                             self._read(obs, "velocity"), played))
