"""The speed task: walk the rod as fast as possible, lifting or lowering the hanging weight.

Reward per step: the rod's mean speed over the step along the task direction [mm/s], minus
``energy_weight`` per mJ of electrical energy and ``clip_weight`` per volt the driver
limits cut off. The episode terminates when the rod leaves its travel and is truncated at
``episode_duration``. L0 is fixed (``load``) or drawn uniformly from ``load_range``.
"""

from __future__ import annotations

import numpy as np

from ..physics.scalars import const
from .base import MILLI as _MILLI
from .base import ObsField, Task, load_field, prev_action_field

__all__ = ["SpeedTask", "OBS_VELOCITY_RANGE", "OBS_POSITION_RANGE", "OBS_TIP_RANGE",
           "OBS_FORCE_RANGE"]

OBS_VELOCITY_RANGE = 1e5
"""Observed rod velocity saturates at +/- 1e5 mm/s (100 m/s)."""
OBS_POSITION_RANGE = 1e6
"""Observed rod displacement saturates at +/- 1e6 um (1 m, the largest travel)."""
OBS_TIP_RANGE = 1e3
"""Observed tip displacements saturate at +/- 1e3 um."""
OBS_FORCE_RANGE = 1e4
"""Observed contact forces saturate at 1e4 N (the largest preload)."""


_MICRO = const(1e6)
CLOCK_TABLE_ROWS = 1 << 16
"""Longest episode (steps + 1) whose clock is looked up in a table (3 floats a row)."""
CLOCK_TABLE_MIN_ENVS = 128
"""Batches of fewer motors compute their clock: the sine and cosine of a few times cost
less than the lookup's five array operations."""
_OMEGA: dict[float, np.ndarray] = {}  # clock frequency -> 2 pi f [rad/s]


def _omega(k) -> np.ndarray:
    f = k.config.clock_frequency
    w = _OMEGA.get(f)
    if w is None:
        w = _OMEGA[f] = const(2.0 * np.pi * f)
    return w


# observation readers: core -> (N,) or (N, size), in the unit of the field
def _velocity(k):
    return k.v_meas * _MILLI


def _displacement(k):
    return k.x_meas * _MICRO


def _clock(k):
    """(sin, cos) of 2 pi f t, (N, 2): for CLOCK_TABLE_MIN_ENVS motors or more looked up
    in the clock table where every motor's time is the table's at its step count, else
    computed."""
    w = _omega(k)
    if k.num_envs >= CLOCK_TABLE_MIN_ENVS:
        table = _clock_table(k, w)
        if table is not None:
            times, sin_cos = table
            steps = k.steps
            if steps.max() < times.shape[0] and (times.take(steps) == k.t).all():
                return sin_cos.take(steps, axis=0)  # (take: fancy indexing costs 5 x)
    a = w * k.t
    return np.array([np.sin(a), np.cos(a)]).T  # (a transposed view: np.stack costs more)


def _clock_table(k, w):
    """With a fixed control period: the times t after 0 .. episode_steps steps, summed
    step by step as the core sums them (the same floats), and (sin(w t), cos(w t)) at
    them, made once per task (None in waveform mode or beyond CLOCK_TABLE_ROWS). The sine
    and cosine of 1024 times cost ~35 us, the lookup ~8 us."""
    task = k.task
    table = task._clock_rows
    if table is None:
        n = None if k.episode_steps is None else k.episode_steps + 1
        if n is None or n > CLOCK_TABLE_ROWS:
            return None
        steps = np.full(n, k._period)
        steps[0] = 0.0
        t = np.add.accumulate(steps)  # sequential: 0, 0 + dt, (0 + dt) + dt, ...
        a = w * t
        table = task._clock_rows = (t, np.stack([np.sin(a), np.cos(a)], axis=1))
    return table


def _tip_axial(k):
    return k.tip[..., 0] * _MICRO


def _tip_transverse(k):
    return k.tip[..., 1] * _MICRO


def _normal(k):
    return k.normal


def _friction(k):
    return k.friction


class SpeedTask(Task):
    """Top speed, lifting (``direction='lift'``) or lowering the weight."""

    name = "speed"
    step_info_keys = ("reward_speed", "reward_energy", "reward_clip", "rod_speed_mps",
                      "electrical_power_w", "electrical_energy_mj", "normal_forces_n",
                      "load_n", "clipped_v", "time_s")

    def __init__(self, config):
        self.sign = 1.0 if config.direction == "lift" else -1.0
        self._sign_milli = const(self.sign * 1e3)
        """m/s -> mm/s along the task direction (sign x 1e3: the same floats as sign x v x 1e3,
        one operation fewer)."""
        self._travel = const(config.travel)
        self._clock_rows: tuple[np.ndarray, np.ndarray] | None = None
        """The clock table (times, (sin, cos) at them), made at its first use."""
        super().__init__(config)

    def observation_spec(self) -> tuple[ObsField, ...]:
        c = self.config
        v, x, tip, force = OBS_VELOCITY_RANGE, OBS_POSITION_RANGE, OBS_TIP_RANGE, \
            OBS_FORCE_RANGE
        legs = tuple(range(1, 5))
        spec = [
            ObsField("rod_velocity_mm_s", "mm/s", -v, v, _velocity),
            ObsField("rod_displacement_um", "um", -x, x, _displacement),
            prev_action_field(c.action_dim),
            ObsField("clock", "-", -1.0, 1.0, _clock, 2, ("clock_sin", "clock_cos")),
        ]
        if c.observe == "full":
            spec += [
                ObsField("tip_axial_um", "um", -tip, tip, _tip_axial, 4,
                         tuple(f"tip_axial_um_leg{j}" for j in legs)),
                ObsField("tip_transverse_um", "um", -tip, tip, _tip_transverse, 4,
                         tuple(f"tip_transverse_um_leg{j}" for j in legs)),
                ObsField("normal_force_n", "N", 0.0, force, _normal, 4,
                         tuple(f"normal_force_n_leg{j}" for j in legs)),
                ObsField("friction_force_n", "N", -force, force, _friction, 4,
                         tuple(f"friction_force_n_leg{j}" for j in legs)),
            ]
        if c.observe_load:
            spec.append(load_field(self.config.load_feature))
        return tuple(spec)

    def reward(self, core, rec) -> tuple[np.ndarray, dict]:
        r_speed = rec.rod_speed * self._sign_milli
        r_energy, r_clip = self.driver_penalties(rec)
        return r_speed + r_energy + r_clip, {"reward_speed": r_speed,
                                              "reward_energy": r_energy,
                                              "reward_clip": r_clip}

    def terminated(self, core) -> np.ndarray:
        return np.abs(core.state.rod_x) > self._travel

    def step_info(self, core, rec, reward_info: dict) -> dict:
        info = {
            **reward_info,
            "rod_speed_mps": rec.rod_speed,
            "electrical_power_w": rec.energy / rec.duration,
            "electrical_energy_mj": rec.energy * _MILLI,
            "normal_forces_n": core.normal,
            "load_n": core.cond.load.copy(),
            "clipped_v": rec.clipped,
            "time_s": core.t,
        }
        if rec.frequency is not None:
            info["frequency_hz"] = rec.frequency
        return info
