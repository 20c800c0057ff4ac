"""The position task: move the rod by a target displacement and hold it there.

Each episode draws a target displacement d (both signs, magnitude log-uniform in
[target_min, target_max], or the fixed ``target``) and a hanging weight from ``load_range``;
the controller sees the position error from the encoder and must bring the rod within
``tolerance`` of d and keep it there. Reward per step (parts in the step info)::

    reward_error = -error_weight * log10(1 + |e| / tolerance)
    reward_bonus = tolerance_bonus if |e| <= tolerance else 0
    reward_progress = progress_weight * (|e| one step before - |e|)
    reward_energy = -energy_weight * electrical energy over the step [mJ]
    reward_clip = -clip_weight * volts cut off by the driver limits

with e = d - x the error of the rod's true displacement x since reset. The episode
terminates when the rod leaves its travel and is truncated at ``episode_duration``. The
move metrics (settle time, overshoot, final and hold error, energy) are in every step's
info, as their values so far; at the episode's last step they are final. docs/tasks.md
describes the task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import ObsField, Task, load_field, prev_action_field
from .speed import OBS_POSITION_RANGE, OBS_VELOCITY_RANGE

__all__ = ["LOG_VELOCITY_SCALE", "PositionTask", "PositionOptions", "MoveMetrics", "draw_target",
           "check_number"]


def check_number(name: str, value, lo: float, hi: float, unit: str = "", *,
                 integer: bool = False, low_open: bool = False) -> float | int:
    """``value`` as float (int with ``integer``) if it is a real number in [lo, hi]
    ((lo, hi] with ``low_open``), else ValueError naming ``name`` and the range."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and \
        not isinstance(value, (bool, np.bool_))
    if ok and integer:
        ok = float(value) == int(value)
    ok = ok and math.isfinite(float(value)) and lo <= float(value) <= hi
    if ok and low_open:
        ok = float(value) > lo
    if not ok:
        kind = "an integer" if integer else "a finite number"
        rng = ("(" if low_open else "[") + f"{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")
        raise ValueError(f"{name} = {value!r} is invalid: it must be {kind} in {rng}")
    return int(value) if integer else float(value)


@dataclass(frozen=True)
class PositionOptions:
    """Options of the position task (env keyword ``task_options``), SI units."""

    target_min: float = 1e-6
    """Smallest drawn target magnitude [m], (0, 1]."""
    target_max: float = 2e-4
    """Largest drawn target magnitude [m], [target_min, 1]; below the config's travel."""
    tolerance: float = 1e-8
    """Half-width of the band around the target that counts as settled [m], (0, 1e-3]
    (1e-8: +/- 10 nm, about 8 counts of a 1.22 nm encoder)."""
    target: float | None = None
    """A fixed target displacement [m] for every episode, |target| <= 1 and below the
    config's travel (for evaluation); None: drawn per episode."""
    error_weight: float = 1.0
    """Weight of the log-scaled error term [-/step], [0, 1e6]."""
    tolerance_bonus: float = 1.0
    """Reward per step with the error inside the tolerance [-/step], [0, 1e6]."""
    progress_weight: float = 0.0
    """Weight of the progress term w (|e_before| - |e_after|) per step [1/m], [0, 1e9]
    (1e6: 1 per um of progress). Over an episode it sums to w (|d| - |e_end|) whatever the
    path, so it changes what is optimal only through discounting, which makes early
    progress worth more: it gives large moves the urgency that the log error term, flat
    at large errors, lacks."""
    observe_log_error: bool = False
    """Also observe the error on a log scale, sign(e) log10(1 + |e| / tolerance) [-]
    (after the linear error): it resolves nanometres near the target where the linear
    error in um, normalised over moves of up to 200 um, does not."""
    observe_log_velocity: bool = False
    """Also observe the velocity estimate on a log scale, sign(v) log10(1 + |v| /
    LOG_VELOCITY_SCALE) [-] (after the linear velocity), LOG_VELOCITY_SCALE = 1e-5 m/s,
    about one 1.22 nm encoder count per 100 us period: near the hold the estimate moves
    by single counts per period, which the linear velocity in mm/s, normalised over
    speeds of mm/s, does not resolve."""
    error_clip: float | None = None
    """Saturate the observed linear error at +/- error_clip [m], (0, 1]; None: unclipped.
    Beyond a few tens of um the best action no longer depends on the distance (walk at
    the largest rate), so a clip keeps the largest moves' errors inside the input range
    the policy learns on, while the log-scaled error (``observe_log_error``) still tells
    the distances apart. The reward and the metrics use the true error."""

    def __post_init__(self):
        lo = check_number("target_min", self.target_min, 0.0, 1.0, "m", low_open=True)
        check_number("target_max", self.target_max, lo, 1.0, "m")
        check_number("tolerance", self.tolerance, 0.0, 1e-3, "m", low_open=True)
        if self.target is not None:
            check_number("target", self.target, -1.0, 1.0, "m")
        check_number("error_weight", self.error_weight, 0.0, 1e6)
        check_number("tolerance_bonus", self.tolerance_bonus, 0.0, 1e6)
        check_number("progress_weight", self.progress_weight, 0.0, 1e9, "1/m")
        check_flag("observe_log_error", self.observe_log_error)
        check_flag("observe_log_velocity", self.observe_log_velocity)
        if self.error_clip is not None:
            check_number("error_clip", self.error_clip, 0.0, 1.0, "m", low_open=True)


def check_flag(name: str, value) -> bool:
    """``value`` as a bool, or ValueError naming the field."""
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} = {value!r} is invalid: it must be True or False")
    return bool(value)


def draw_target(rng: np.random.Generator, target_min: float, target_max: float) -> float:
    """One target displacement [m]: a random sign (+/- with probability 1/2 each) times
    a magnitude log-uniform in [target_min, target_max]."""
    sign = 1.0 if rng.random() < 0.5 else -1.0
    magnitude = math.exp(rng.uniform(math.log(target_min), math.log(target_max)))
    return sign * min(max(magnitude, target_min), target_max)


class MoveMetrics:
    """The move metrics of N motors, updated once per step from the error e = target - x.

    * ``settle_time`` [s]: the time of the first sample of the run of samples with
      |e| <= tolerance that lasts up to now; inf while |e| > tolerance (not settled).
    * ``overshoot`` [m]: the largest excursion past the target in the move's direction,
      max(0, max_k sign(target) (x_k - target)) (for a zero target: max_k |e_k|).
    * ``final_error`` [m]: |e| at the latest sample.
    * ``hold_rms`` [m]: RMS of e over the samples from the settle time on; inf while
      unsettled.

    Undefined values are inf, never NaN: Gymnasium's determinism check compares step infos
    with ``==``, which NaN fails.
    * ``energy`` [J]: the electrical energy so far.
    """

    def __init__(self, n: int, tolerance: float):
        self.tolerance = float(tolerance)
        self.target = np.zeros(n)
        self.error = np.zeros(n)
        self.prev_error = np.zeros(n)
        self.settle_time = np.full(n, np.inf)
        self.overshoot = np.zeros(n)
        self.final_error = np.zeros(n)
        self.hold_sq = np.zeros(n)
        self.hold_count = np.zeros(n, np.int64)
        self.energy = np.zeros(n)

    def reset(self, idx, target) -> None:
        """Motors ``idx`` start a move to ``target`` [m] from x = 0."""
        target = np.asarray(target, float)
        self.target[idx] = target
        self.error[idx] = target
        self.prev_error[idx] = target
        self.settle_time[idx] = np.inf
        self.overshoot[idx] = 0.0
        self.final_error[idx] = np.abs(target)
        self.hold_sq[idx] = 0.0
        self.hold_count[idx] = 0
        self.energy[idx] = 0.0

    def update(self, t, error, energy=0.0) -> None:
        """One sample of every motor: time t [s], error e [m], energy over the step [J]."""
        t = np.broadcast_to(np.asarray(t, float), self.target.shape)
        e = np.asarray(error, float)
        inside = np.abs(e) <= self.tolerance
        entering = inside & np.isinf(self.settle_time)
        self.settle_time = np.where(entering, t, np.where(inside, self.settle_time, np.inf))
        self.hold_sq = np.where(inside, np.where(entering, 0.0, self.hold_sq) + e * e, 0.0)
        self.hold_count = np.where(inside, np.where(entering, 0, self.hold_count) + 1, 0)
        d = np.sign(self.target)
        past = np.where(d != 0.0, -d * e, np.abs(e))
        self.overshoot = np.maximum(self.overshoot, past)
        self.prev_error = self.error
        self.error = e.copy()
        self.final_error = np.abs(e)
        self.energy = self.energy + energy

    @property
    def hold_rms(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.hold_count > 0,
                            np.sqrt(self.hold_sq / np.maximum(self.hold_count, 1)), np.inf)


# observation readers: core -> (N,), in the unit of the field
def _error_um(k):
    return (k.task.state(k).target - k.x_meas) * 1e6


def _log_error(k):
    e = k.task.state(k).target - k.x_meas
    return np.sign(e) * np.log10(1.0 + np.abs(e) / k.task.options.tolerance)


def _velocity(k):
    return k.v_meas * 1e3


LOG_VELOCITY_SCALE = 1e-5
"""Velocity scale of the log-scaled velocity observation [m/s]: about one count of a
1.22 nm encoder per 100 us control period (1.22e-5 m/s)."""


def _log_velocity(k):
    return np.sign(k.v_meas) * np.log10(1.0 + np.abs(k.v_meas) / LOG_VELOCITY_SCALE)


class PositionTask(Task):
    """Move by a target displacement (drawn per episode) and hold it within the tolerance."""

    name = "position"
    Options = PositionOptions
    step_info_keys = ("reward_error", "reward_bonus", "reward_progress", "reward_energy",
                      "reward_clip", "target_m", "error_m", "final_error_m", "overshoot_m",
                      "settle_time_s", "hold_rms_error_m", "electrical_energy_j", "load_n",
                      "time_s")

    def __init__(self, config):
        super().__init__(config)
        o = self.options
        for name, value in (("target_max", o.target_max),
                            ("target", None if o.target is None else abs(o.target))):
            if value is not None and value >= config.travel:
                raise ValueError(f"task_options {name} = {value!r} m must be below the "
                                 f"travel {config.travel!r} m")

    def observation_spec(self) -> tuple[ObsField, ...]:
        c = self.config
        x, v = OBS_POSITION_RANGE, OBS_VELOCITY_RANGE
        spec = [
            ObsField("position_error_um", "um", -x, x, _error_um),
        ]
        if self.options.error_clip is not None:  # (the observation saturates at the bounds)
            ec = self.options.error_clip * 1e6
            spec[0] = ObsField("position_error_um", "um", -min(x, ec), min(x, ec), _error_um)
        if self.options.observe_log_error:
            lg = math.log10(1.0 + 1.0 / self.options.tolerance)  # a metre of error
            spec.append(ObsField("log_error", "-", -lg, lg, _log_error))
        spec += [
            ObsField("velocity_mm_s", "mm/s", -v, v, _velocity),
        ]
        if self.options.observe_log_velocity:
            lv = math.log10(1.0 + v * 1e-3 / LOG_VELOCITY_SCALE)  # the velocity bound
            spec.append(ObsField("log_velocity", "-", -lv, lv, _log_velocity))
        spec += [
            prev_action_field(c.action_dim),
        ]
        if c.observe_load:
            spec.append(load_field(self.config.load_feature))
        return tuple(spec)

    # --- episode ---
    def state(self, core) -> MoveMetrics:
        """The metrics and targets of ``core``'s motors (kept on the core, so that they
        pickle with it)."""
        st = getattr(core, "task_state", None)
        if not isinstance(st, MoveMetrics):
            st = core.task_state = MoveMetrics(core.num_envs, self.options.tolerance)
        return st

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        o = self.options
        if o.target is not None:
            return {"target": float(o.target)}
        return {"target": draw_target(rng, o.target_min, o.target_max)}

    def on_reset(self, core, idx, draws) -> None:
        self.state(core).reset(idx, draws["target"])

    def reset_info(self, core, idx) -> dict:
        return {"target_m": self.state(core).target[idx].copy()}

    def on_step(self, core, rec) -> None:
        st = self.state(core)
        st.update(core.t, st.target - core.state.rod_x, rec.energy)

    def reward(self, core, rec) -> tuple[np.ndarray, dict]:
        o = self.options
        err = np.abs(self.state(core).error)
        r_error = -o.error_weight * np.log10(1.0 + err / o.tolerance)
        r_bonus = np.where(err <= o.tolerance, o.tolerance_bonus, 0.0)
        r_progress = o.progress_weight * (np.abs(self.state(core).prev_error) - err)
        r_energy, r_clip = self.driver_penalties(rec)
        return r_error + r_bonus + r_progress + r_energy + r_clip, {
            "reward_error": r_error, "reward_bonus": r_bonus, "reward_progress": r_progress,
            "reward_energy": r_energy, "reward_clip": r_clip}

    def terminated(self, core) -> np.ndarray:
        return np.abs(core.state.rod_x) > self.config.travel

    def step_info(self, core, rec, reward_info: dict) -> dict:
        st = self.state(core)
        return {
            **reward_info,
            "target_m": st.target.copy(),
            "error_m": st.error.copy(),
            "final_error_m": st.final_error.copy(),
            "overshoot_m": st.overshoot.copy(),
            "settle_time_s": st.settle_time.copy(),
            "hold_rms_error_m": st.hold_rms,
            "electrical_energy_j": st.energy.copy(),
            "load_n": core.cond.load.copy(),
            "time_s": core.t,
        }
