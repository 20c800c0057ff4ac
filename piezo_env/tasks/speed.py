"""The speed task: walk the rod as fast as possible, lifting or lowering the hanging weight.

Reward per step: the rod's mean speed over the step along the task direction [mm/s], minus
``energy_weight`` per mJ of electrical energy and ``clip_weight`` per volt the driver
limits cut off. The episode terminates when the rod leaves its travel and is truncated at
``episode_duration``. L0 is fixed (``load``) or drawn uniformly from ``load_range``.
"""

from __future__ import annotations

import numpy as np

from .base import LOAD_MAX, ObsField, Task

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


def _clock(core, fn):
    return fn((2.0 * np.pi * core.config.clock_frequency) * core.t)


class SpeedTask(Task):
    """Top speed, lifting (``direction='lift'``) or lowering the weight."""

    name = "speed"
    step_info_keys = ("reward_speed", "reward_energy", "reward_clip", "rod_speed_mps",
                      "electrical_power_w", "electrical_energy_mj", "normal_forces_n",
                      "load_n", "clipped_v", "time_s")

    def __init__(self, config):
        self.sign = 1.0 if config.direction == "lift" else -1.0
        super().__init__(config)

    def observation_spec(self) -> tuple[ObsField, ...]:
        c = self.config
        v, x, tip, force = OBS_VELOCITY_RANGE, OBS_POSITION_RANGE, OBS_TIP_RANGE, \
            OBS_FORCE_RANGE
        spec = [
            ObsField("rod_velocity_mm_s", "mm/s", -v, v, lambda k: k.v_meas * 1e3),
            ObsField("rod_displacement_um", "um", -x, x, lambda k: k.x_meas * 1e6),
            *[ObsField(f"prev_action_{i}", "-", -1.0, 1.0,
                       lambda k, i=i: k.prev_action[:, i]) for i in range(c.action_dim)],
            ObsField("clock_sin", "-", -1.0, 1.0, lambda k: _clock(k, np.sin)),
            ObsField("clock_cos", "-", -1.0, 1.0, lambda k: _clock(k, np.cos)),
        ]
        if c.observe == "full":
            spec += [
                *[ObsField(f"tip_axial_um_leg{j}", "um", -tip, tip,
                           lambda k, j=j: k.tip[:, j - 1, 0] * 1e6) for j in range(1, 5)],
                *[ObsField(f"tip_transverse_um_leg{j}", "um", -tip, tip,
                           lambda k, j=j: k.tip[:, j - 1, 1] * 1e6) for j in range(1, 5)],
                *[ObsField(f"normal_force_n_leg{j}", "N", 0.0, force,
                           lambda k, j=j: k.normal[:, j - 1]) for j in range(1, 5)],
                *[ObsField(f"friction_force_n_leg{j}", "N", -force, force,
                           lambda k, j=j: k.friction[:, j - 1]) for j in range(1, 5)],
            ]
        if c.observe_load:
            spec.append(ObsField("load_n", "N", 0.0, LOAD_MAX, lambda k: k.cond.load))
        return tuple(spec)

    def reset_load(self, rng: np.random.Generator) -> float:
        c = self.config
        return c.load if c.load is not None else rng.uniform(*c.load_range)

    def reward(self, core, rec) -> tuple[np.ndarray, dict]:
        c = self.config
        r_speed = self.sign * rec.rod_speed * 1e3
        r_energy = -c.energy_weight * (rec.energy * 1e3)
        r_clip = -c.clip_weight * rec.clipped
        return r_speed + r_energy + r_clip, {"reward_speed": r_speed,
                                              "reward_energy": r_energy,
                                              "reward_clip": r_clip}

    def terminated(self, core) -> np.ndarray:
        return np.abs(core.state.rod_x) > self.config.travel

    def step_info(self, core, rec, reward_info: dict) -> dict:
        info = {
            **reward_info,
            "rod_speed_mps": rec.rod_speed,
            "electrical_power_w": rec.energy / rec.duration,
            "electrical_energy_mj": rec.energy * 1e3,
            "normal_forces_n": core.normal,
            "load_n": core.cond.load.copy(),
            "clipped_v": rec.clipped,
            "time_s": core.t,
        }
        if rec.frequency is not None:
            info["frequency_hz"] = rec.frequency
        return info
