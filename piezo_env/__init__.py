"""piezo-env: simulator and RL environments for walking piezoelectric linear motors.

Importing the package registers the Gymnasium ids (nothing heavier is imported):

* ``PiezoLegs-v0``: channel-voltage actions every 25 us, 0.02 s episodes (800 steps);
* ``PiezoLegsWaveform-v0``: one drive cycle (frequency + 16-sample table) per step,
  0.04 s episodes (at most 100 cycles);
* ``PiezoLegsPosition-v0``: task 'position' (move by a drawn target and hold it), one
  microstep rate (Delta table) per 100 us, 1.22 nm encoder, 0.08 s episodes (800 steps);
* ``PiezoLegsSpeed-v0``: task 'tracking' (follow a speed reference of steps and ramps
  while the weight steps), same drive and encoder, 0.1 s episodes (1000 steps).

``gym.make("piezo_env:PiezoLegs-v0")`` works in a fresh process, and
``gym.make_vec("PiezoLegs-v0", num_envs=N)`` returns the native batched
:class:`~piezo_env.vector_env.PiezoLegsVectorEnv`. ``PiezoLegsEnv``, ``PiezoLegsVectorEnv``,
``PiezoLegsConfig`` and ``make_sb3_vec_env`` are importable from here (lazily).

The ids are registered without ``max_episode_steps``: the env truncates by its own
``episode_duration``, so ``gym.make(id, episode_duration=T)``, ``gym.make_vec`` and
``make_sb3_vec_env`` give the same episode length (``spec.max_episode_steps`` is None;
``gym.make(id, max_episode_steps=N)`` still truncates earlier, after N steps). Their
``reward_threshold`` is the return of a default episode at a mean speed of
:data:`THRESHOLD_SPEED_MM_S` along the task direction (the reward of a step is the rod
speed over it in mm/s): 800 steps x 5 = 4000, and 100 cycles (0.04 s at the 2500 Hz cap)
x 5 = 500 for the waveform id. The position and tracking ids have no reward threshold
(None); their metrics are in the step info (docs/tasks.md).
"""

from __future__ import annotations

THRESHOLD_SPEED_MM_S = 5.0
"""Mean rod speed [mm/s] of the registered reward thresholds: above the paper's trapezoid
(3.2 mm/s at the mean load 3 N of the default 0-6 N draw), below the tuned drives (9.4)."""


def episode_return(speed_mm_s: float, steps: float) -> float:
    """Return of an episode of ``steps`` steps at a mean speed of ``speed_mm_s`` [mm/s]
    along the task direction, with no penalties (reward = speed in mm/s per step)."""
    return float(speed_mm_s) * float(steps)


ENV_IDS = {
    "PiezoLegs-v0": {
        "steps": round(0.02 / 25e-6),  # default episode_duration / control_period: 800
        "kwargs": {},
    },
    "PiezoLegsWaveform-v0": {
        "steps": round(0.04 * 2500.0),  # episode_duration x max_frequency: 100 cycles
        "kwargs": {"action_mode": "waveform", "episode_duration": 0.04},
    },
    "PiezoLegsPosition-v0": {
        "steps": round(0.08 / 1e-4),  # 800 control periods of 100 us
        "reward_threshold": None,
        "kwargs": {"task": "position", "action_mode": "microstep", "microstep_table": "delta",
                   "control_period": 1e-4, "encoder_resolution": 1.22e-9,
                   "episode_duration": 0.08},
    },
    "PiezoLegsSpeed-v0": {
        "steps": round(0.1 / 1e-4),  # 1000 control periods of 100 us: 4 segments of 25 ms
        "reward_threshold": None,
        "kwargs": {"task": "tracking", "action_mode": "microstep", "microstep_table": "delta",
                   "control_period": 1e-4, "encoder_resolution": 1.22e-9,
                   "episode_duration": 0.1},
    },
}
"""Registered ids: their kwargs, the episode's steps and the reward threshold (the return
at :data:`THRESHOLD_SPEED_MM_S` over those steps unless ``reward_threshold`` is given;
None: no threshold)."""

_LAZY = {
    "PiezoLegsEnv": "piezo_env.env",
    "PiezoLegsVectorEnv": "piezo_env.vector_env",
    "PiezoLegsConfig": "piezo_env.config",
    "PiezoLegsSB3VecEnv": "piezo_env.sb3",
    "make_sb3_vec_env": "piezo_env.sb3",
}


def _register() -> None:
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # the physics works without gymnasium
        return
    for env_id, spec in ENV_IDS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="piezo_env.env:PiezoLegsEnv",
                vector_entry_point="piezo_env.vector_env:PiezoLegsVectorEnv",
                reward_threshold=spec["reward_threshold"] if "reward_threshold" in spec
                else episode_return(THRESHOLD_SPEED_MM_S, spec["steps"]),
                kwargs=dict(spec["kwargs"]),
            )


_register()


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'piezo_env' has no attribute {name!r}")


__all__ = ["ENV_IDS", "THRESHOLD_SPEED_MM_S", "episode_return", *_LAZY]
