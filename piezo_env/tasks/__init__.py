"""Tasks: what an episode asks of the motor (reset draws, observation, reward, ends).

:data:`TASKS` maps a task's name (the env keyword ``task``) to its class; adding a task is
one module with a :class:`~piezo_env.tasks.base.Task` subclass plus one line here.
"""

from __future__ import annotations

from .base import LOAD_MAX, ObsField, Task
from .position import PositionTask
from .speed import SpeedTask
from .tracking import TrackingTask

__all__ = ["TASKS", "LOAD_MAX", "ObsField", "Task", "SpeedTask", "PositionTask", "TrackingTask",
           "make_task"]

TASKS: dict[str, type[Task]] = {"speed": SpeedTask, "position": PositionTask,
                                 "tracking": TrackingTask}
"""Task name -> class."""


def make_task(config) -> Task:
    """The task a config names."""
    return TASKS[config.task](config)
