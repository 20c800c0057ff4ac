"""The task interface: what an episode asks of the motor, apart from the physics.

A :class:`Task` (in the style of MuJoCo v5 and gym-electric-motor) says what is drawn at
reset, what is observed (one table of :class:`ObsField` rows: name, unit, bounds and how
to read it), the reward as ``(reward, reward_info)``, when an episode terminates or is
truncated, and the metrics it reports. The batched core (:mod:`piezo_env.core`) owns the
physics, the driver and the sensors and calls the task; a task never steps the physics.
Every method works on all N motors at once.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..physics.microstep import MICROSTEPS_PER_STEP
from ..physics.scalars import const

if TYPE_CHECKING:
    from ..config import PiezoLegsConfig
    from ..core import PiezoLegsCore, StepRecord

__all__ = ["ObsField", "Task", "NoOptions", "LOAD_MAX", "prev_action_field", "load_field"]

LOAD_MAX = 50.0
"""Upper bound of any hanging weight [N] (far beyond the motor's ~8 N stall)."""

MILLI = const(1e3)
"""J -> mJ (and m/s -> mm/s), a 0-d constant of the step path."""


class ObsField(NamedTuple):
    """One block of the observation: ``size`` entries read by ``read(core)`` -> (N, size)."""

    name: str
    """Name of the entry, or of the block (see ``names``)."""
    unit: str
    """Unit of the observed value ('-' for dimensionless)."""
    low: float
    """Lower bound: the reading saturates there."""
    high: float
    """Upper bound."""
    read: Callable[[Any], np.ndarray]
    """core -> values (N, size) or (N,) in ``unit``."""
    size: int = 1
    names: tuple[str, ...] | None = None
    """Names of a block's entries (default: name_0 ... name_{size-1})."""

    def entry_names(self) -> tuple[str, ...]:
        if self.size == 1:
            return (self.name,)
        return self.names or tuple(f"{self.name}_{k}" for k in range(self.size))


def _read_prev_action(core) -> np.ndarray:
    a = core.prev_action
    return a[:, 0] if a.shape[1] == 1 else a  # a block of one entry reads (N,)


def _read_load(core) -> np.ndarray:
    return core.cond.load


def prev_action_field(action_dim: int) -> ObsField:
    """The previous action (after reset: the action of rest), ``action_dim`` entries."""
    return ObsField("prev_action", "-", -1.0, 1.0, _read_prev_action, action_dim)


def _read_phase(core) -> np.ndarray:
    angle = (2.0 * np.pi / MICROSTEPS_PER_STEP) * np.mod(core.table_position,
                                                         MICROSTEPS_PER_STEP)
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


def phase_field() -> ObsField:
    """The driver's position in its waveform table (microstep action mode) as the angle
    2 pi (position mod 8192) / 8192 [rad] of one full step: (cos, sin) [-]. The driver keeps
    this count itself; it tells a controller where in the step cycle the legs are (which
    pair carries the rod, how close the next handover is)."""
    return ObsField("table_phase", "-", -1.0, 1.0, _read_phase, 2,
                    ("table_phase_cos", "table_phase_sin"))


def _read_sqrt_load(core) -> np.ndarray:
    return np.sqrt(core.cond.load)


def load_field(feature: str = "linear") -> ObsField:
    """The hanging weight (``observe_load``): L0 [N] (``feature`` 'linear') or its square
    root [sqrt(N)] ('sqrt', which spreads the light loads over more of the input)."""
    if feature == "sqrt":
        return ObsField("load_sqrt_n", "sqrt(N)", 0.0, float(np.sqrt(LOAD_MAX)),
                        _read_sqrt_load)
    return ObsField("load_n", "N", 0.0, LOAD_MAX, _read_load)


@dataclass(frozen=True)
class NoOptions:
    """A task without options of its own."""


class Task(ABC):
    """Base of the tasks; subclasses set ``name`` and register in :data:`TASKS`.

    A task with settings of its own declares them as a frozen dataclass ``Options`` (one
    docstring per field, SI units; checked in ``__post_init__``); the env keyword
    ``task_options`` (a dict) fills it, and the task reads ``self.options``.
    """

    name: str = ""
    step_info_keys: tuple[str, ...] = ()
    """Keys of the step info every step returns (front-ends rely on them)."""
    Options: type = NoOptions

    def __init__(self, config: PiezoLegsConfig):
        self.config = config
        self.options = self.make_options(config.task_options)
        self.fields = self.observation_spec()
        if config.observe_phase:  # the driver's own state, the same for every task
            self.fields += (phase_field(),)
        lo, hi = [], []
        for f in self.fields:
            lo += [f.low] * f.size
            hi += [f.high] * f.size
        self._lo = np.asarray(lo, np.float32)
        self._hi = np.asarray(hi, np.float32)
        self._full_bounds: tuple[np.ndarray, np.ndarray] | None = None
        # the step path's constants: where each block goes in the observation, and the
        # weights and limits as float64 0-d arrays (the same arithmetic as the Python
        # floats, without their conversion in every operation)
        layout, j = [], 0
        for f in self.fields:
            layout.append((f.read, j, f.size))
            j += f.size
        self._layout = tuple(layout)
        self._neg_energy_weight = const(-config.energy_weight)
        self._neg_clip_weight = const(-config.clip_weight)
        self._waveform = config.action_mode == "waveform"
        self._t_end = config.episode_duration * (1.0 - 1e-12)

    # --- observation ---
    @abstractmethod
    def observation_spec(self) -> tuple[ObsField, ...]:
        """The observation's blocks, in order."""

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Name of every observation entry, in order."""
        return tuple(n for f in self.fields for n in f.entry_names())

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of one observation, float32."""
        return self._lo.copy(), self._hi.copy()

    def observe(self, core: PiezoLegsCore) -> np.ndarray:
        """Observations of all motors, (N, D) float32, clipped to the bounds."""
        n = core.num_envs
        if n == 1:  # one motor (the single env): its row filled directly, with fewer views
            row = np.empty(self._lo.size, np.float32)
            for read, j, size in self._layout:
                row[j:j + size] = read(core).reshape(size)
            np.maximum(row, self._lo, out=row)
            return np.minimum(row, self._hi, out=row)[None]
        obs = np.empty((n, self._lo.size), np.float32)
        cols = obs.T  # (D, N): a block's rows are the observation's columns
        for read, j, size in self._layout:  # a few blocks, each (N, size) at once
            if size == 1:
                cols[j] = read(core)
            else:  # column by column: numpy casts a (N, size) block in N runs of size
                block = read(core)
                for c in range(size):
                    cols[j + c] = block[:, c]
        lo, hi = self._bounds_for(n)
        np.maximum(obs, lo, out=obs)  # np.clip to the bounds, with less overhead
        return np.minimum(obs, hi, out=obs)

    def _bounds_for(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The bounds (D,) for a few motors, or repeated (N, D) for a batch: a flat pass
        instead of N short rows of D (the same values). Below 16 motors the short rows cost
        less than keeping the copies."""
        if n < 16:
            return self._lo, self._hi
        full = self._full_bounds
        if full is None or full[0].shape[0] != n:
            full = self._full_bounds = (np.tile(self._lo, (n, 1)), np.tile(self._hi, (n, 1)))
        return full

    @classmethod
    def make_options(cls, options: dict | None):
        """The task's Options from a dict; an unknown key raises ValueError naming it."""
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise ValueError(f"task_options = {options!r} is invalid: it must be a dict or None")
        names = [f.name for f in dataclasses.fields(cls.Options)]
        unknown = [k for k in options if k not in names]
        if unknown:
            raise ValueError(f"unknown task option(s) {unknown} for task {cls.name!r}; "
                             f"allowed: {names}")
        return cls.Options(**options)

    # --- episode ---
    def reset_load(self, rng: np.random.Generator) -> float:
        """The hanging weight L0 [N] of a new episode (no reset option given): the fixed
        ``load``, else a draw from ``load_range`` (:meth:`draw_load`)."""
        c = self.config
        return c.load if c.load is not None else self.draw_load(rng)

    def draw_load(self, rng: np.random.Generator) -> float:
        """One hanging weight [N] from ``load_range``: ``low + (high - low) * u**load_skew``
        with ``u`` uniform on [0, 1) (``load_skew = 1``: uniform), or ``low + (high - low)
        * X`` with X ~ Beta(``load_beta``). With ``load_tail = (share, start)`` a draw is
        uniform on [start, high] with probability ``share``, else the shape's draw over
        [low, start]."""
        c = self.config
        lo, hi = c.load_range
        if c.load_tail is not None:
            share, start = c.load_tail
            if rng.random() < share:
                return rng.uniform(start, hi)
            hi = start
        if c.load_beta is not None:
            return lo + (hi - lo) * rng.beta(*c.load_beta)
        if c.load_skew == 1.0:
            return rng.uniform(lo, hi)
        return lo + (hi - lo) * rng.random() ** c.load_skew

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        """This task's own per-episode draws for one motor (after the load), name -> value."""
        return {}

    def on_reset(self, core: PiezoLegsCore, idx: np.ndarray, draws: dict) -> None:
        """Store the draws (name -> (len(idx),)) of the motors ``idx`` just reset."""
        return None

    def reset_info(self, core: PiezoLegsCore, idx: np.ndarray) -> dict:
        """Extra reset info of the motors ``idx``, name -> (len(idx), ...)."""
        return {}

    def on_step(self, core: PiezoLegsCore, rec: StepRecord) -> None:
        """Update the task's own state after the physics of a step (before the reward)."""
        return None

    def driver_penalties(self, rec: StepRecord) -> tuple[np.ndarray, np.ndarray]:
        """(reward_energy, reward_clip) (N,): -energy_weight per mJ drawn over the step and
        -clip_weight per volt the driver limits cut off (the config's weights)."""
        return (self._neg_energy_weight * (rec.energy * MILLI),
                self._neg_clip_weight * rec.clipped)

    @abstractmethod
    def reward(self, core: PiezoLegsCore, rec: StepRecord) -> tuple[np.ndarray, dict]:
        """(reward (N,), reward_info: its parts, name -> (N,)) of the step just taken."""

    @abstractmethod
    def terminated(self, core: PiezoLegsCore) -> np.ndarray:
        """(N,) bool: the episode reached a terminal state."""

    def truncated(self, core: PiezoLegsCore) -> np.ndarray:
        """(N,) bool: the episode's time is up (``episode_duration``)."""
        if self._waveform:
            return core.t >= self._t_end
        return core.steps >= core.episode_steps

    @abstractmethod
    def step_info(self, core: PiezoLegsCore, rec: StepRecord, reward_info: dict) -> dict:
        """The step info, name -> (N, ...) arrays (``step_info_keys`` at least)."""
