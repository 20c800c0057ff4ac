"""The tracking task: follow a speed reference while the hanging weight changes.

Each episode draws a speed reference of ``segments`` equal segments. Segment k has a level
v_k: magnitude log-uniform in [speed_min, speed_max], random sign. It is reached from the
previous level (0 before the first segment) either by a step at the segment's start, or,
with probability ``ramp_probability``, by a linear ramp over ``ramp_fraction`` of the
segment. The hanging weight starts at a draw from ``load_range`` and steps ``load_steps``
times to new draws from ``load_range``, at random control steps within the middle 80 % of
the episode (:meth:`PiezoLegsCore.set_load`).

The speed is estimated from the encoder the way a driver does it: the difference of the
position readings over the last ``estimate_window`` control periods, divided by that time.
Reward per step (parts in the step info)::

    reward_error = -error_weight * ln(1 + |r - v| / (|r| + error_floor))
    reward_energy = -energy_weight * electrical energy over the step [mJ]
    reward_clip = -clip_weight * volts cut off by the driver limits

with r the reference and v the estimate, both at the end of the step. The episode
terminates when the rod leaves its travel and is truncated at ``episode_duration``.
docs/tasks.md describes the task and its metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import ObsField, Task, load_field, prev_action_field
from .position import check_number
from .speed import OBS_VELOCITY_RANGE

__all__ = ["TrackingTask", "TrackingOptions", "TrackingState", "reference_at",
           "LOAD_STEP_SPAN"]

LOAD_STEP_SPAN = (0.1, 0.9)
"""Load steps fall on control steps drawn uniformly within this fraction of the episode."""


@dataclass(frozen=True)
class TrackingOptions:
    """Options of the tracking task (env keyword ``task_options``), SI units."""

    speed_min: float = 5e-5
    """Smallest reference magnitude [m/s], (0, 1]; also the floor of the relative error
    in the reward unless ``error_floor`` is set."""
    speed_max: float = 1e-2
    """Largest reference magnitude [m/s], [speed_min, 1]."""
    segments: int = 4
    """Segments of the reference per episode, each of equal length, [1, 100]."""
    ramp_fraction: float = 0.5
    """Fraction of a segment its ramp takes [-], [0, 1] (0: every change is a step)."""
    ramp_probability: float = 0.5
    """Probability that a segment is entered by a ramp rather than a step [-], [0, 1]."""
    load_steps: int = 1
    """Load steps per episode, [0, 20]."""
    estimate_window: int = 10
    """Control periods over which the speed is estimated from the encoder, [1, 1000]."""
    metric_window: float = 5e-3
    """Window after each change (reference change or load step) over which the RMS speed
    error is taken [s], (0, 100]."""
    settle_window: float = 5e-3
    """Time after the start of a constant-reference stretch (or a load step) before the
    velocity ripple is measured [s], [0, 100]."""
    error_weight: float = 1.0
    """Weight of the relative speed error term [-/step], [0, 1e6]."""
    window_weight: float = 0.0
    """Extra weight of the error term in the metric windows [-], [0, 1e3]: a step inside
    the ``metric_window`` after any change weighs (1 + window_weight) x error_weight, so
    the reward counts the moments the metric counts. 0: every step weighs the same."""
    error_floor: float | None = None
    """Floor of the reward's relative error [m/s], (0, 1]: the error is taken relative to
    |r| + error_floor. None: speed_min. A floor near speed_max makes the reward close to
    the absolute error (the metrics' measure); at speed_min every reference counts
    alike."""
    observe_window: bool = False
    """Observe the estimate's window as well: the rod's mean speed over each of the last
    ``estimate_window - 1`` control periods from the encoder (oldest first). With it a
    controller knows which motion leaves the estimate next, so it can compensate the
    estimate's lag."""

    def __post_init__(self):
        lo = check_number("speed_min", self.speed_min, 0.0, 1.0, "m/s", low_open=True)
        check_number("speed_max", self.speed_max, lo, 1.0, "m/s")
        check_number("segments", self.segments, 1, 100, integer=True)
        check_number("ramp_fraction", self.ramp_fraction, 0.0, 1.0)
        check_number("ramp_probability", self.ramp_probability, 0.0, 1.0)
        check_number("load_steps", self.load_steps, 0, 20, integer=True)
        check_number("estimate_window", self.estimate_window, 1, 1000, integer=True)
        check_number("metric_window", self.metric_window, 0.0, 100.0, "s", low_open=True)
        check_number("settle_window", self.settle_window, 0.0, 100.0, "s")
        check_number("error_weight", self.error_weight, 0.0, 1e6)
        check_number("window_weight", self.window_weight, 0.0, 1e3)
        if self.error_floor is not None:
            check_number("error_floor", self.error_floor, 0.0, 1.0, "m/s", low_open=True)
        if not isinstance(self.observe_window, bool):
            raise ValueError(f"observe_window = {self.observe_window!r} is invalid: it must "
                             "be true or false")


def reference_at(n, levels, ramps, seg_start, ramp_len) -> np.ndarray:
    """The speed reference [m/s] at control step n (time n T) of each motor.

    n: (N,) step indices; levels, ramps: (N, S) segment levels [m/s] and whether each is
    entered by a ramp; seg_start: (S,) first step of each segment (seg_start[0] = 0);
    ramp_len: steps of a ramp. Before a ramp ends, the reference runs linearly from the
    previous level (0 before segment 0) to the segment's level; otherwise it is the level.
    """
    n = np.asarray(n)
    rows = np.arange(levels.shape[0])
    k = np.searchsorted(seg_start, n, side="right") - 1
    level = levels[rows, k]
    prev = np.where(k > 0, levels[rows, np.maximum(k - 1, 0)], 0.0)
    into = n - seg_start[k]
    ramping = ramps[rows, k] & (into < ramp_len)
    frac = into / max(ramp_len, 1)
    return np.where(ramping, prev + (level - prev) * frac, level)


class TrackingState:
    """Per-motor schedule, speed estimate and metric accumulators of the tracking task."""

    def __init__(self, n: int, options: TrackingOptions, episode_steps: int,
                 control_period: float):
        o = options
        s, m = o.segments, o.load_steps
        self.period = control_period
        self.seg_start = np.array([round(k * episode_steps / s) for k in range(s)], np.int64)
        self.ramp_len = round(o.ramp_fraction * episode_steps / s)
        self.metric_steps = max(1, round(o.metric_window / control_period))
        self.settle_steps = round(o.settle_window / control_period)
        self.window = o.estimate_window
        z = np.zeros
        self.levels = z((n, s))
        self.ramps = z((n, s), bool)
        self.load_at = z((n, m), np.int64)
        self.load_to = z((n, m))
        self.buffer = z((n, self.window))  # the last `window` position readings [m]
        self.head = 0
        self.estimate = z(n)
        self.reference = z(n)
        self.change_sq = z((n, s + m))
        self.change_n = z((n, s + m), np.int64)
        self.stretch_start = np.full(n, -1, np.int64)
        self.cur_n = z(n, np.int64)
        self.cur_sum = z(n)
        self.cur_sq = z(n)
        self.tot_n = z(n, np.int64)
        self.tot_ss = z(n)
        self.in_window = z(n, bool)
        """Whether the last sample lies in the metric window after a change."""

    def reset(self, idx, draws: dict, x0) -> None:
        s, m = self.levels.shape[1], self.load_at.shape[1]
        for k in range(s):
            self.levels[idx, k] = draws[f"level_{k}"]
            self.ramps[idx, k] = draws[f"ramp_{k}"] > 0.5
        for j in range(m):
            self.load_at[idx, j] = draws[f"load_step_{j}"]
            self.load_to[idx, j] = draws[f"load_to_{j}"]
        self.buffer[idx] = np.asarray(x0, float)[:, None]
        self.estimate[idx] = 0.0
        self.change_sq[idx] = 0.0
        self.change_n[idx] = 0
        self.stretch_start[idx] = -1
        self.in_window[idx] = False
        for a in (self.cur_n, self.cur_sum, self.cur_sq, self.tot_n, self.tot_ss):
            a[idx] = 0
        self.reference = self.reference.copy()
        self.reference[idx] = reference_at(np.zeros(len(idx), np.int64), self.levels[idx],
                                           self.ramps[idx], self.seg_start, self.ramp_len)

    def change_steps(self) -> np.ndarray:
        """(N, S + L): the step of every change (segment starts, then load steps)."""
        return np.concatenate([np.broadcast_to(self.seg_start, self.levels.shape),
                               self.load_at], axis=1)

    def estimate_speed(self, x_meas) -> None:
        """Take the position readings [m] after a step: the speed estimate is the change of
        the reading over the last ``window`` steps / (window x control period)."""
        old = self.buffer[:, self.head]
        self.estimate = (x_meas - old) / (self.window * self.period)
        self.buffer[:, self.head] = x_meas
        self.head = (self.head + 1) % self.window

    def update_metrics(self, n, reference, estimate) -> None:
        """One sample of every motor at step n (N,): reference and estimate [m/s]."""
        n = np.asarray(n, np.int64)
        e = reference - estimate
        # RMS error over the metric window after each change: samples c < n <= c + W
        ch = self.change_steps()
        inside = (n[:, None] > ch) & (n[:, None] <= ch + self.metric_steps)
        self.change_sq = self.change_sq + np.where(inside, (e * e)[:, None], 0.0)
        self.change_n = self.change_n + inside
        self.in_window = inside.any(axis=1)
        # ripple: std of the estimate within constant-reference stretches after settling
        rows = np.arange(n.size)
        k = np.searchsorted(self.seg_start, n, side="right") - 1
        const_from = self.seg_start[k] + np.where(self.ramps[rows, k], self.ramp_len, 0)
        applied = np.where(self.load_at <= n[:, None], self.load_at, -1)
        start = np.maximum(const_from, applied.max(axis=1, initial=-1))
        constant = n >= const_from
        new = start != self.stretch_start
        if new.any():  # fold the finished stretch into the totals
            self.tot_n = self.tot_n + np.where(new, self.cur_n, 0)
            self.tot_ss = self.tot_ss + np.where(new, self._cur_ss(), 0.0)
            self.cur_n = np.where(new, 0, self.cur_n)
            self.cur_sum = np.where(new, 0.0, self.cur_sum)
            self.cur_sq = np.where(new, 0.0, self.cur_sq)
            self.stretch_start = start
        take = constant & (n - start >= self.settle_steps)
        self.cur_n = self.cur_n + take
        self.cur_sum = self.cur_sum + np.where(take, estimate, 0.0)
        self.cur_sq = self.cur_sq + np.where(take, estimate * estimate, 0.0)

    def window_speeds(self) -> np.ndarray:
        """(N, window - 1): the mean speed over each of the last window - 1 control periods,
        from consecutive readings, oldest first [m/s]."""
        order = (self.head + np.arange(self.window)) % self.window  # oldest reading first
        return np.diff(self.buffer[:, order], axis=1) / self.period

    def _cur_ss(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            ss = self.cur_sq - self.cur_sum ** 2 / np.maximum(self.cur_n, 1)
        return np.maximum(ss, 0.0)

    @property
    def rms_after_change(self) -> np.ndarray:
        """Mean over the changes so far (those with a sample in their window) of the RMS
        speed error over the window after each [m/s]; inf before any (never NaN, see
        :class:`~piezo_env.tasks.position.MoveMetrics`)."""
        has = self.change_n > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.sqrt(self.change_sq / np.maximum(self.change_n, 1))
            return np.where(has.any(axis=1), (rms * has).sum(axis=1) / has.sum(axis=1),
                            np.inf)

    @property
    def ripple(self) -> np.ndarray:
        """Pooled standard deviation of the speed estimate within the constant-reference
        stretches so far, after their settling window [m/s]; inf before any sample."""
        n = self.tot_n + self.cur_n
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, np.sqrt((self.tot_ss + self._cur_ss()) / np.maximum(n, 1)),
                            np.inf)


# observation readers: core -> (N,), in the unit of the field
def _state(k) -> TrackingState:
    return k.task.state(k)


def _error(k):
    st = _state(k)
    return (st.reference - st.estimate) * 1e3


def _reference(k):
    return _state(k).reference * 1e3


def _estimate(k):
    return _state(k).estimate * 1e3


def _window_speeds(k):
    return _state(k).window_speeds() * 1e3


class TrackingTask(Task):
    """Follow a speed reference of steps and ramps while the hanging weight steps."""

    name = "tracking"
    Options = TrackingOptions
    step_info_keys = ("reward_error", "reward_energy", "reward_clip", "reference_mps",
                      "speed_estimate_mps", "speed_error_mps", "rms_error_after_change_mps",
                      "velocity_ripple_mps", "rod_speed_mps", "load_n",
                      "electrical_energy_j", "time_s")

    def __init__(self, config):
        super().__init__(config)
        if config.action_mode == "waveform":
            raise ValueError("task 'tracking' needs a fixed control period: action_mode must "
                             "not be 'waveform'")
        self.episode_steps = max(1, math.ceil(config.episode_duration / config.control_period
                                              - 1e-9))

    def observation_spec(self) -> tuple[ObsField, ...]:
        c = self.config
        v = OBS_VELOCITY_RANGE
        spec = [
            ObsField("speed_error_mm_s", "mm/s", -v, v, _error),
            ObsField("reference_mm_s", "mm/s", -v, v, _reference),
            ObsField("speed_estimate_mm_s", "mm/s", -v, v, _estimate),
            prev_action_field(c.action_dim),
        ]
        w = self.options.estimate_window - 1
        if self.options.observe_window and w > 0:
            spec.append(ObsField("window_speed_mm_s", "mm/s", -v, v, _window_speeds, w,
                                 tuple(f"window_speed_mm_s_{j}" for j in range(w))))
        if c.observe_load:
            spec.append(load_field(self.config.load_feature))
        return tuple(spec)

    def state(self, core) -> TrackingState:
        """The schedule and metrics of ``core``'s motors (kept on the core, so that they
        pickle with it)."""
        st = getattr(core, "task_state", None)
        if not isinstance(st, TrackingState):
            st = core.task_state = TrackingState(core.num_envs, self.options,
                                                 self.episode_steps, self.config.control_period)
            st.energy = np.zeros(core.num_envs)
        return st

    # --- episode ---
    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        o = self.options
        out: dict[str, float] = {}
        lo, hi = math.log(o.speed_min), math.log(o.speed_max)
        for k in range(o.segments):
            sign = 1.0 if rng.random() < 0.5 else -1.0
            mag = min(max(math.exp(rng.uniform(lo, hi)), o.speed_min), o.speed_max)
            out[f"level_{k}"] = sign * mag
            out[f"ramp_{k}"] = float(rng.random() < o.ramp_probability)
        e = self.episode_steps
        first = max(1, math.ceil(LOAD_STEP_SPAN[0] * e))
        last = max(first, math.floor(LOAD_STEP_SPAN[1] * e))
        at = np.sort(rng.integers(first, last + 1, size=o.load_steps))
        for j in range(o.load_steps):
            out[f"load_step_{j}"] = float(at[j])
            out[f"load_to_{j}"] = self.draw_load(rng)
        return out

    def on_reset(self, core, idx, draws) -> None:
        st = self.state(core)
        st.reset(idx, draws, core.x_meas[idx])
        st.energy[idx] = 0.0

    def schedule(self, core, i: int) -> dict:
        """Motor i's episode: segment levels [m/s], ramps (bool), segment start times [s],
        ramp duration [s], load step times [s] and new loads [N]."""
        st, t = self.state(core), self.config.control_period
        return {"levels": st.levels[i].copy(), "ramps": st.ramps[i].copy(),
                "segment_start_s": st.seg_start * t, "ramp_s": st.ramp_len * t,
                "load_step_s": st.load_at[i] * t, "load_to_n": st.load_to[i].copy()}

    def on_step(self, core, rec) -> None:
        st = self.state(core)
        n = core.steps
        for j in range(st.load_at.shape[1]):  # load steps due after this step's physics
            due = np.flatnonzero(st.load_at[:, j] == n)
            if due.size:
                core.set_load(due, st.load_to[due, j])
        st.estimate_speed(core.x_meas)
        st.reference = reference_at(n, st.levels, st.ramps, st.seg_start, st.ramp_len)
        st.update_metrics(n, st.reference, st.estimate)
        st.energy = st.energy + rec.energy

    def reward(self, core, rec) -> tuple[np.ndarray, dict]:
        o = self.options
        st = self.state(core)
        floor = o.speed_min if o.error_floor is None else o.error_floor
        rel = np.abs(st.reference - st.estimate) / (np.abs(st.reference) + floor)
        r_error = -o.error_weight * np.log1p(rel)
        if o.window_weight:
            r_error = r_error * (1.0 + o.window_weight * st.in_window)
        r_energy, r_clip = self.driver_penalties(rec)
        return r_error + r_energy + r_clip, {"reward_error": r_error,
                                              "reward_energy": r_energy,
                                              "reward_clip": r_clip}

    def terminated(self, core) -> np.ndarray:
        return np.abs(core.state.rod_x) > self.config.travel

    def step_info(self, core, rec, reward_info: dict) -> dict:
        st = self.state(core)
        return {
            **reward_info,
            "reference_mps": st.reference.copy(),
            "speed_estimate_mps": st.estimate.copy(),
            "speed_error_mps": st.reference - st.estimate,
            "rms_error_after_change_mps": st.rms_after_change,
            "velocity_ripple_mps": st.ripple,
            "rod_speed_mps": rec.rod_speed,
            "load_n": core.cond.load.copy(),
            "electrical_energy_j": st.energy.copy(),
            "time_s": core.t,
        }
