"""The environments' configuration: one typed, validated set of keyword arguments.

:class:`PiezoLegsConfig` holds the keyword arguments of every PiezoLegs environment
(CleanRL style, one docstring per field, SI units), validated on construction: a bad value
raises ``ValueError`` naming the field and its allowed range. The driver limits it holds
are :attr:`PiezoLegsConfig.limits` (:class:`~piezo_env.physics.driver.DriverLimits`); the
task it runs is named by ``task`` (:mod:`piezo_env.tasks`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .physics.backends import BACKENDS, DEFAULT_BACKEND
from .physics.driver import CyclePlayer, DriverLimits, RampPlayer
from .physics.drives import Delta, Rhomb
from .physics.friction import DEFAULT_FRICTION, LAWS
from .physics.microstep import MicrostepPlayer
from .physics.params import MotorParams, resolve_params
from .physics.sensors import Encoder
from .physics.simulate import DEFAULT_DT
from .tasks import LOAD_MAX, TASKS

__all__ = ["PiezoLegsConfig", "make_config", "check_options", "RANDOMIZATION", "LOAD_MAX",
           "RESET_OPTIONS", "ACTION_MODES", "OBSERVE", "RENDER_MODES"]

ACTION_MODES = ("channels", "electrodes", "waveform", "microstep")
OBSERVE = ("sensor", "full")
RENDER_MODES = ("rgb_array",)
ActionMode = Literal["channels", "electrodes", "waveform", "microstep"]
MICROSTEP_TABLES = ("delta", "rhomb")

RANDOMIZATION = {
    "friction_scale": (0.8, 1.2),
    "preload": (0.9, 1.1),
    "actuation": (0.9, 1.1),
}
"""Domain randomisation (``randomize=True``), drawn uniformly per episode: multiplier on
the friction coefficient (contact wear and humidity, +/- 20 %), on the roller preload
(spring tolerance, +/- 10 %) and on the effective d33 (piezo ceramic batch tolerance,
+/- 10 %)."""

RESET_OPTIONS = ("load",)
"""Keys accepted in ``reset(options=...)``: ``load`` [N] overrides this episode's L0."""

def _number(name: str, value, lo: float, hi: float, unit: str = "", *, integer=False):
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if integer:
        ok = ok and float(value) == int(value)
    rng = f"[{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")
    if not ok or not math.isfinite(float(value)) or not lo <= float(value) <= hi:
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{name} = {value!r} is invalid: it must be {kind} in {rng}")
    return int(value) if integer else float(value)


def _choice(name: str, value, allowed) -> None:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} = {value!r} is invalid: it must be one of {list(allowed)}")


def _flag(name: str, value) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} = {value!r} is invalid: it must be True or False")


@dataclass(frozen=True)
class PiezoLegsConfig:
    """Keyword arguments of the PiezoLegs environments (SI units unless stated).

    Build with ``PiezoLegsConfig(**kwargs)`` or :meth:`from_kwargs` (which names an unknown
    keyword). Every field is checked: a bad value raises ``ValueError`` naming the field and
    its allowed range.
    """

    task: str = "speed"
    """The task (:mod:`piezo_env.tasks`): 'speed' (top speed lifting or lowering the
    weight)."""
    task_options: dict | None = None
    """The task's own settings (its ``Options`` dataclass, see :mod:`piezo_env.tasks`), as
    a dict; None: the task's defaults."""
    backend: str = DEFAULT_BACKEND
    """Physics backend (:mod:`piezo_env.physics.backends`): 'numpy' (reference) or
    'numba' (compiled)."""
    params: str | MotorParams = "calibrated"
    """Motor parameter set: 'calibrated' (Table 1 with the fitted actuation and friction
    slopes, the default), 'table1' (the raw paper set) or a :class:`MotorParams`."""
    friction: str = DEFAULT_FRICTION
    """Contact friction law: 'stiction' (the default: the paper's slip-velocity slope on an
    elastic-plastic element, holds its load at rest; docs/model.md#friction-laws), 'slip'
    (the paper's law; no static friction, so the rod slides down at 0 V), 'coulomb'
    (regularised) or 'lugre'."""
    action_mode: ActionMode = "channels"
    """'channels' (4 channel voltages per control period), 'electrodes' (8 electrode
    voltages), 'waveform' (one drive cycle per step: frequency + K-sample table) or
    'microstep' (a signed microstep rate per control period through the waveform table
    ``microstep_table``, as a closed-loop PMD-class driver plays it)."""
    control_period: float = 25e-6
    """Duration of one env step in the channels and electrodes modes [s], [1e-6, 1e-2]."""
    physics_dt: float | None = None
    """Physics step [s], [1e-8, 1e-4], dividing control_period; None: control_period /
    ceil(control_period / DEFAULT_DT) (12.5 us for the default 25 us). Must be None in the
    waveform mode, whose step is 1 / (frequency * steps_per_cycle)."""
    episode_duration: float = 0.02
    """Simulated time after which an episode is truncated [s], [1e-5, 100]."""
    settle_time: float = 0.0
    """Time the motor holds at rest under its load before each episode [s], [0, 1]: the
    action of rest (rate 0 at table phase 0 in the microstep mode, 0 V in the others) is
    played for round(settle_time / control_period) periods, then the rod's position, the
    time and the energy are counted from there. The episode then starts from the loaded
    equilibrium, as a move of a held motor does, instead of with the weight just hung on
    (which sags the rod by about 0.6 um/N within ~8 ms). Not in the waveform mode."""
    load: float | None = None
    """Fixed hanging weight L0 [N], [0, 50]; None: drawn per episode from load_range."""
    load_range: tuple = (0.0, 6.0)
    """(low, high) of the per-episode draw of L0 [N], 0 <= low <= high <= 50."""
    load_skew: float = 1.0
    """Shape of the L0 draw, [0.1, 10]: L0 = low + (high - low) * u**load_skew with u
    uniform on [0, 1). 1: uniform; above 1 light loads are drawn more often (2: a quarter of
    the draws fall in the lowest 1/16 of the range), below 1 heavy ones."""
    load_beta: tuple | None = None
    """Beta(a, b) shape of the L0 draw instead of ``load_skew``: L0 = low + (high - low) X
    with X ~ Beta(a, b), a and b in [0.05, 20]; None: ``load_skew``'s power law (which is
    Beta(1 / s, 1)). With both below 1 the draws gather at both ends of the range, e.g.
    (0.25, 0.5): 26 % of the draws in the lowest 1/70 of the range (s = 3: 24 %) and 15 %
    in its top seventh (s = 3: 5 %). Needs ``load_skew`` = 1."""
    load_tail: tuple | None = None
    """(share, start [N]) of a uniform tail of the L0 draw: a ``share`` in (0, 1) of the
    draws is uniform on [start, high], the rest follows the shape (``load_skew`` or
    ``load_beta``) over [low, start] instead of [low, high]; low < start < high. It adds
    loads up to the stall without thinning the shape's light and middle loads as a wider
    range does (a U-shaped Beta over [0, 12 N] piles its heavy draws near 12 N, where no
    drive lifts). None: no tail."""
    direction: Literal["lift", "lower"] = "lift"
    """Task direction: 'lift' (move the weight up, +x) or 'lower' (move it down)."""
    voltage_min: float = 0.0
    """Lowest drive voltage [V], [-100, 100], below voltage_max."""
    voltage_max: float = 24.0
    """Highest drive voltage [V], [-100, 100]."""
    current_limit: float = 0.1
    """Driver current limit per channel [A], [1e-4, 10]; enforced as the slew limit
    |dV/dt| <= current_limit / params.channel_capacitance."""
    max_frequency: float = 2500.0
    """Highest drive-cycle frequency in the waveform mode [Hz], [1, 20000] (PMD301)."""
    min_frequency: float = 100.0
    """Lowest drive-cycle frequency in the waveform mode [Hz], [1, max_frequency]."""
    frequency_levels: int = 256
    """Number of log-spaced frequency levels of the waveform mode, [2, 4096]."""
    waveform_samples: int = 16
    """K, samples of the waveform table, [2, 1024]."""
    steps_per_cycle: int = 64
    """Physics steps per drive cycle in the waveform mode, [4, 4096]."""
    microstep_table: Literal["delta", "rhomb"] = "delta"
    """The microstep mode's waveform table: 'delta' (linear, for accuracy) or 'rhomb' (the
    paper's trapezoid, for top speed); see docs/drive_modes.md."""
    rate_curve: float = 3.0
    """Microstep mode: rate = sign(a) |a|^rate_curve x the largest rate (max_frequency x
    8192 microsteps/s), so small actions command fine rates, [1, 5]."""
    hold_action: bool = False
    """Microstep mode: a second action entry, the hold. When it is > 0 the driver holds
    (rate 0: the table position and the electrode voltages stay where they are and static
    friction holds the rod), whatever the first entry commands. Under load the rod's speed
    is not monotonic in the rate (docs/closedloop.md, "Position under load"), so a hold of
    its own lets a controller stop without steering through the rates at which the load
    slides the rod down."""
    encoder_resolution: float = 0.0
    """Linear encoder's count [m] (1.22e-9 for a Mercury II-class encoder), 0 or
    [1e-12, 1e-3]; 0: the position sensor is not quantised."""
    encoder_latency: int = 0
    """Whole control periods by which the position reading lags, [0, 100]."""
    clock_frequency: float = 925.0
    """Frequency of the drive clock whose phase (sin, cos) is observed [Hz], [1e-3, 1e5]."""
    observe: Literal["sensor", "full"] = "sensor"
    """'sensor' (what a controller measures) or 'full' (adds leg tips and contact forces)."""
    observe_load: bool = False
    """Append L0 [N] to the observation."""
    observe_phase: bool = False
    """Microstep mode: append the driver's position in its waveform table as (cos, sin) of
    its phase within the full step [-] (entries ``table_phase_cos``, ``table_phase_sin``,
    last). Under load the rod follows the legs within a step and loses ground at the
    handovers between leg pairs, so a controller can use where the next handover lies."""
    load_feature: Literal["linear", "sqrt"] = "linear"
    """How ``observe_load`` shows L0: 'linear' (L0 [N], entry ``load_n``) or 'sqrt'
    (sqrt(L0) [sqrt(N)], entry ``load_sqrt_n``: the light loads spread over more of the
    input)."""
    position_noise: float = 0.0
    """Standard deviation of the position sensor's noise [m], [0, 1e-3]."""
    energy_weight: float = 0.0
    """Reward penalty per mJ of electrical energy over the step [1/mJ], [0, 1e6]."""
    clip_weight: float = 0.0
    """Reward penalty per volt cut off by the driver limits [1/V], [0, 1e6]."""
    randomize: bool = False
    """Domain randomisation per episode (see :data:`RANDOMIZATION`)."""
    travel: float = 0.01
    """Stroke of the rod [m], [1e-6, 1]: the episode terminates when |x| > travel (the rod
    leaves its bearings' range)."""
    render_mode: str | None = None
    """None or 'rgb_array'."""
    _motor_params: MotorParams = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        _choice("task", self.task, tuple(TASKS))
        TASKS[self.task].make_options(self.task_options)  # names a bad option up front
        _choice("backend", self.backend, tuple(BACKENDS))
        try:
            mp = resolve_params(self.params)
        except TypeError:
            raise ValueError(f"params = {self.params!r} is invalid: it must be 'calibrated', "
                             "'table1' or a MotorParams") from None
        object.__setattr__(self, "_motor_params", mp)
        _choice("friction", self.friction, tuple(LAWS))
        _choice("action_mode", self.action_mode, ACTION_MODES)
        _number("control_period", self.control_period, 1e-6, 1e-2, "s")
        if self.physics_dt is not None:
            _number("physics_dt", self.physics_dt, 1e-8, 1e-4, "s")
            if self.action_mode == "waveform":
                raise ValueError(
                    "physics_dt must be None in the waveform mode (its step is "
                    "1 / (frequency * steps_per_cycle))"
                )
            n = self.control_period / self.physics_dt
            if abs(n - round(n)) > 1e-6 * n or round(n) < 1:
                raise ValueError(
                    f"physics_dt = {self.physics_dt!r} s must divide control_period = "
                    f"{self.control_period!r} s into a whole number of steps"
                )
        _number("episode_duration", self.episode_duration, 1e-5, 100.0, "s")
        if self.action_mode != "waveform" and self.episode_duration < self.control_period:
            raise ValueError("episode_duration must be at least one control_period")
        _number("settle_time", self.settle_time, 0.0, 1.0, "s")
        if self.settle_time > 0.0 and self.action_mode == "waveform":
            raise ValueError(f"settle_time = {self.settle_time!r} s needs a fixed control "
                             "period: it must be 0 in the waveform mode")
        if self.load is not None:
            _number("load", self.load, 0.0, LOAD_MAX, "N")
        lr = self.load_range
        if not isinstance(lr, (tuple, list)) or len(lr) != 2:
            raise ValueError(f"load_range = {lr!r} is invalid: it must be a pair (low, high) [N]")
        lo = _number("load_range[0]", lr[0], 0.0, LOAD_MAX, "N")
        hi = _number("load_range[1]", lr[1], 0.0, LOAD_MAX, "N")
        if lo > hi:
            raise ValueError(f"load_range = {lr!r} is invalid: low must not exceed high")
        object.__setattr__(self, "load_range", (lo, hi))
        object.__setattr__(self, "load_skew", _number("load_skew", self.load_skew, 0.1, 10.0))
        if self.load_beta is not None:
            lb = self.load_beta
            if not isinstance(lb, (tuple, list)) or len(lb) != 2:
                raise ValueError(f"load_beta = {lb!r} is invalid: it must be None or a pair "
                                 "(a, b), each in [0.05, 20]")
            ab = (_number("load_beta[0]", lb[0], 0.05, 20.0),
                  _number("load_beta[1]", lb[1], 0.05, 20.0))
            if self.load_skew != 1.0:
                raise ValueError(f"load_beta = {lb!r} replaces load_skew: load_skew must be 1, "
                                 f"got {self.load_skew!r}")
            object.__setattr__(self, "load_beta", ab)
        if self.load_tail is not None:
            lt = self.load_tail
            if not isinstance(lt, (tuple, list)) or len(lt) != 2:
                raise ValueError(f"load_tail = {lt!r} is invalid: it must be None or a pair "
                                 "(share in (0, 1), start [N] inside load_range)")
            share = _number("load_tail[0]", lt[0], 0.0, 1.0)
            start = _number("load_tail[1]", lt[1], 0.0, LOAD_MAX, "N")
            if not 0.0 < share < 1.0:
                raise ValueError(f"load_tail[0] = {share!r} is invalid: the tail's share must "
                                 "be in (0, 1)")
            if not lo < start < hi:
                raise ValueError(f"load_tail[1] = {start!r} N is invalid: the tail's start "
                                 f"must lie inside load_range, in ({lo:g}, {hi:g}) N")
            object.__setattr__(self, "load_tail", (share, start))
        _choice("direction", self.direction, ("lift", "lower"))
        vmin = _number("voltage_min", self.voltage_min, -100.0, 100.0, "V")
        vmax = _number("voltage_max", self.voltage_max, -100.0, 100.0, "V")
        if not vmin < vmax:
            raise ValueError(
                f"voltage_min = {vmin!r} V must be below voltage_max = {vmax!r} V"
            )
        _number("current_limit", self.current_limit, 1e-4, 10.0, "A")
        fmax = _number("max_frequency", self.max_frequency, 1.0, 20000.0, "Hz")
        _number("min_frequency", self.min_frequency, 1.0, fmax, "Hz")
        _number("frequency_levels", self.frequency_levels, 2, 4096, integer=True)
        _number("waveform_samples", self.waveform_samples, 2, 1024, integer=True)
        spc = _number("steps_per_cycle", self.steps_per_cycle, 4, 4096, integer=True)
        if self.action_mode == "waveform":
            slow = 1.0 / (self.min_frequency * spc)
            fast = 1.0 / (fmax * spc)
            if slow > 1e-2 or fast < 1e-8:
                raise ValueError(
                    f"min_frequency, max_frequency and steps_per_cycle give physics steps "
                    f"[{fast:.3g}, {slow:.3g}] s outside the allowed [1e-8, 1e-2] s"
                )
        _number("clock_frequency", self.clock_frequency, 1e-3, 1e5, "Hz")
        _choice("microstep_table", self.microstep_table, MICROSTEP_TABLES)
        _number("rate_curve", self.rate_curve, 1.0, 5.0)
        _flag("hold_action", self.hold_action)
        if self.hold_action and self.action_mode != "microstep":
            raise ValueError(f"hold_action = True needs action_mode 'microstep' (it holds the "
                             f"microstep rate at 0), got {self.action_mode!r}")
        if self.encoder_resolution != 0:
            _number("encoder_resolution", self.encoder_resolution, 1e-12, 1e-3, "m")
        _number("encoder_latency", self.encoder_latency, 0, 100, integer=True)
        _choice("observe", self.observe, OBSERVE)
        _flag("observe_load", self.observe_load)
        _flag("observe_phase", self.observe_phase)
        if self.observe_phase and self.action_mode != "microstep":
            raise ValueError(f"observe_phase = True needs action_mode 'microstep' (the "
                             f"driver's table phase), got {self.action_mode!r}")
        _choice("load_feature", self.load_feature, ("linear", "sqrt"))
        _number("position_noise", self.position_noise, 0.0, 1e-3, "m")
        _number("energy_weight", self.energy_weight, 0.0, 1e6, "1/mJ")
        _number("clip_weight", self.clip_weight, 0.0, 1e6, "1/V")
        _flag("randomize", self.randomize)
        _number("travel", self.travel, 1e-6, 1.0, "m")
        if self.render_mode is not None:
            _choice("render_mode", self.render_mode, RENDER_MODES)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls) if f.init)

    @classmethod
    def from_kwargs(cls, **kwargs) -> PiezoLegsConfig:
        """A validated config; an unknown keyword raises ValueError naming it."""
        allowed = cls.field_names()
        unknown = [k for k in kwargs if k not in allowed]
        if unknown:
            raise ValueError(
                f"unknown keyword argument(s) {unknown}; allowed: {', '.join(allowed)}"
            )
        return cls(**kwargs)

    # --- derived quantities ---
    @property
    def motor_params(self) -> MotorParams:
        """The resolved :class:`MotorParams`."""
        return self._motor_params

    @property
    def action_dim(self) -> int:
        if self.action_mode == "microstep":
            return 2 if self.hold_action else 1
        return {"channels": 4, "electrodes": 8}.get(self.action_mode, self.waveform_samples + 1)

    @property
    def substeps(self) -> int:
        """Physics steps per env step (channels and electrodes modes)."""
        if self.physics_dt is None:
            return max(1, math.ceil(self.control_period / DEFAULT_DT - 1e-9))
        return max(1, round(self.control_period / self.physics_dt))

    @property
    def dt(self) -> float:
        """Physics step [s] of the channels and electrodes modes."""
        return self.control_period / self.substeps

    @property
    def limits(self) -> DriverLimits:
        """The driver's limits (voltage range, current limit, cycle-frequency cap)."""
        return DriverLimits(self.voltage_min, self.voltage_max, self.current_limit,
                            self.max_frequency)

    @property
    def slew_rate(self) -> float:
        """Largest |dV/dt| of a driver output [V/s]: current_limit / channel capacitance."""
        return self.limits.slew_rate(self.motor_params)

    def player(self) -> RampPlayer | CyclePlayer | MicrostepPlayer:
        """How the driver plays this config's actions (:mod:`piezo_env.physics.driver`)."""
        if self.action_mode == "waveform":
            return CyclePlayer(self.limits, self.slew_rate,
                               tuple(self.frequency_grid.tolist()), self.waveform_samples,
                               self.steps_per_cycle, self.direction)
        if self.action_mode == "microstep":
            table = {"delta": Delta, "rhomb": Rhomb}[self.microstep_table]
            return MicrostepPlayer(self.limits, self.slew_rate, table.from_limits(self.limits))
        return RampPlayer(self.limits, self.slew_rate, self.control_period, self.substeps)

    def encoder(self) -> Encoder | None:
        """The position encoder (None when ``encoder_resolution`` is 0 and there is no
        latency: the reading is the rod position plus ``position_noise``)."""
        if self.encoder_resolution == 0 and self.encoder_latency == 0:
            return None
        return Encoder(self.encoder_resolution or 1e-12, self.position_noise,
                       self.encoder_latency)

    @property
    def frequency_grid(self) -> np.ndarray:
        """The waveform mode's cycle frequencies [Hz], log-spaced, (frequency_levels,)."""
        return np.geomspace(self.min_frequency, self.max_frequency, self.frequency_levels)


def make_config(config: PiezoLegsConfig | None = None, **kwargs) -> PiezoLegsConfig:
    """A config from an existing one (with overrides) or from keyword arguments."""
    if config is None:
        return PiezoLegsConfig.from_kwargs(**kwargs)
    if not isinstance(config, PiezoLegsConfig):
        raise ValueError(f"config = {config!r} is invalid: it must be a PiezoLegsConfig")
    if kwargs:
        PiezoLegsConfig.from_kwargs(**kwargs)  # names unknown keys
        return dataclasses.replace(config, **kwargs)
    return config


def check_options(options) -> dict[str, Any]:
    """Validated reset options; unknown key or bad value: ValueError naming it."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options = {options!r} is invalid: it must be a dict or None")
    unknown = [k for k in options if k not in RESET_OPTIONS]
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(RESET_OPTIONS)}")
    out = dict(options)
    if "load" in out:
        out["load"] = _number("options['load']", out["load"], 0.0, LOAD_MAX, "N")
    return out
