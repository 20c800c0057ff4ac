"""The driver's own closed loop, as a PMD401-class driver runs it, batched over N envs.

Target mode (:class:`PMDController`): encoder error -> PID -> velocity command -> limits
(speed, deceleration, microstep final approach, optional deadband) -> signed microstep rate
-> the env's action. Speed mode (:class:`PMDSpeedController`): speed error -> PI(D) plus
feed-forward of the reference -> rate -> action.

Units. The loops work in SI units: errors in m (target mode) or m/s (speed mode), velocity
commands in m/s. A command v becomes a microstep rate r = v / ``microstep_length`` (the
rod advance per microstep, a nominal number: the integral term absorbs its error, slip
under load included). The env plays sign(a) |a|^rate_curve x max_rate microsteps/s for an
action a; :func:`rate_to_action` inverts that exactly.

Every controller holds its state as (N,) arrays, resets a subset of envs with
``reset(n)`` / ``reset(idx=...)`` and acts on a whole batch at once: ``act(obs)`` ->
actions (N, 1); there is no Python loop over envs. ``predict`` has the signature of a
Stable-Baselines3 policy's, so evaluation code treats baselines and learned policies alike.
The observation entries are found by name (the task's ``observation_names``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_env.physics.microstep import MICROSTEPS_PER_STEP

__all__ = [
    "MAX_FREQUENCY",
    "MAX_RATE",
    "MICROSTEP_LENGTH",
    "ERROR_NAMES",
    "VELOCITY_NAMES",
    "SPEED_ERROR_NAMES",
    "REFERENCE_NAMES",
    "SPEED_NAMES",
    "action_to_rate",
    "rate_to_action",
    "find_entry",
    "env_core",
    "PMDGains",
    "PMDSpeedGains",
    "PMDController",
    "PMDSpeedController",
]

MAX_FREQUENCY = 2500.0
"""The driver's default cycle-frequency cap [Hz] (``max_frequency`` of the env config)."""
MAX_RATE = MAX_FREQUENCY * MICROSTEPS_PER_STEP
"""The default largest microstep rate [microsteps/s]: 2500 Hz x 8192 = 2.048e7."""

MICROSTEP_LENGTH = {"delta": 0.47e-9, "rhomb": 0.68e-9}
"""Nominal rod advance per microstep [m] of each table, unloaded (the model's walk at
925 Hz, docs/drive_modes.md): the step length / 8192. Only a scale for the gains."""

# Candidate observation names, first match wins (the tasks' names; a stand-in's too)
ERROR_NAMES = ("position_error_um", "error_um", "target_error_um")
VELOCITY_NAMES = ("velocity_mm_s", "encoder_velocity_mm_s", "speed_estimate_mm_s",
                  "rod_velocity_mm_s")
SPEED_ERROR_NAMES = ("speed_error_mm_s",)
REFERENCE_NAMES = ("reference_mm_s", "speed_reference_mm_s", "reference_speed_mm_s")
SPEED_NAMES = ("speed_estimate_mm_s", "speed_mm_s", "velocity_mm_s", "rod_velocity_mm_s")


def action_to_rate(action, max_rate: float = MAX_RATE, rate_curve: float = 3.0) -> np.ndarray:
    """The env's microstep mode: action a -> rate sign(a) |a|^rate_curve x max_rate
    [microsteps/s] (a clipped to [-1, 1] first, as the env does)."""
    a = np.clip(np.asarray(action, float), -1.0, 1.0)
    return np.sign(a) * np.abs(a) ** rate_curve * max_rate


def rate_to_action(rate, max_rate: float = MAX_RATE, rate_curve: float = 3.0) -> np.ndarray:
    """Inverse of :func:`action_to_rate`: a = sign(r) (|r| / max_rate)^(1 / rate_curve),
    with |r| capped at max_rate (the cap the driver applies anyway)."""
    r = np.asarray(rate, float)
    m = np.minimum(np.abs(r) / max_rate, 1.0)
    return np.sign(r) * m ** (1.0 / rate_curve)


def find_entry(names: Sequence[str], candidates: Sequence[str], what: str) -> int:
    """Index of the first of ``candidates`` in ``names`` (ValueError naming both if none)."""
    names = tuple(names)
    for c in candidates:
        if c in names:
            return names.index(c)
    raise ValueError(f"no {what} entry in the observation: looked for {list(candidates)} in "
                     f"{list(names)}")


def env_core(env):
    """The batched core under a single env, a vector env (or wrappers of them) or a core."""
    if hasattr(env, "task") and hasattr(env, "num_envs") and hasattr(env, "step"):
        return env
    return getattr(env, "unwrapped", env).core


def _check(name, value, lo=0.0, hi=np.inf, lo_open=False):
    """A float (or, for per-env gains, a float array) in [lo, hi] ((lo, hi] with
    ``lo_open``), else ValueError naming it."""
    a = np.asarray(value, float)
    ok = bool(np.all(np.isfinite(a)) and np.all(a > lo if lo_open else a >= lo)
              and np.all(a <= hi))
    if not ok or a.ndim > 1:
        br = "(" if lo_open else "["
        raise ValueError(f"{name} = {value!r} is outside the allowed range {br}{lo:g}, {hi:g}]")
    return float(a) if a.ndim == 0 else a


class _GainsBase:
    """What both gain sets share: every field checked (finite, >= 0; the names in
    ``_POSITIVE`` > 0), ``replace`` and ``to_dict``."""

    _POSITIVE: tuple[str, ...] = ()

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _check(f.name, getattr(self, f.name), lo_open=f.name in self._POSITIVE)

    def replace(self, **kw):
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class PMDGains(_GainsBase):
    """Gains and limits of the target-mode loop (SI units; defaults: the tuned set for the
    position task is in configs/closedloop/position.yaml, :func:`load_gains` reads it).

    v = bias + clip(kp e - kd dx/dt, +-cap(e)) [m/s], bias = ki integral(e dt), with
    e = target - reading [m], dx/dt the (optionally filtered) velocity estimate and
    cap(e) = min(v_max, sqrt(2 a_max |e|)), at most v_fine inside |e| < fine_window and 0
    inside |e| <= deadband. The bias is what holding the rod costs (with a slip law the
    rod slides under its load at rate 0, and the motor must walk to stand still), so the
    limits shape the motion on top of it; ``PMDController(limit_integral=True)`` applies
    them to the whole sum instead.
    """

    kp: float = 200.0
    """Proportional gain [1/s]: the bandwidth of the loop on an integrating plant."""
    ki: float = 2000.0
    """Integral gain [1/s^2]."""
    kd: float = 0.0
    """Derivative gain on the measurement [-] (m/s of command per m/s of rod velocity)."""
    d_filter: float = 0.0
    """Time constant of the first-order filter on the velocity estimate [s] (0: none)."""
    integral_limit: float = 8e-3
    """Anti-windup: |ki x integral| <= integral_limit [m/s]."""
    integral_zone: float = 5e-6
    """Anti-windup: the integral only runs while |e| <= integral_zone [m] (and not while
    the driver's rate cap holds the output back in the direction of the error); outside it
    it keeps its value."""
    v_max: float = 10e-3
    """Speed limit [m/s] (the rate is also capped at the driver's max rate)."""
    a_max: float = 2.0
    """Deceleration limit [m/s^2]: |v| <= sqrt(2 a_max |e|)."""
    fine_window: float = 200e-9
    """Half-width of the final-approach window around the target [m]."""
    v_fine: float = 50e-6
    """Speed limit inside the final-approach window [m/s]."""
    deadband: float = 0.0
    """Inside |e| <= deadband [m] the command is 0 (0: no deadband; the loop holds)."""
    microstep_length: float = MICROSTEP_LENGTH["delta"]
    """Nominal rod advance per microstep [m], r = v / microstep_length."""

    _POSITIVE = ("v_max", "a_max", "v_fine", "microstep_length")


@dataclass(frozen=True)
class PMDSpeedGains(_GainsBase):
    """Gains of the speed-mode loop: v = ff v_ref + kp e_v + ki integral(e_v dt)
    - kd dv/dt [m/s], e_v = reference - speed estimate [m/s]; |v| <= v_max; |dv/dt| of the
    command <= accel (0: no limit)."""

    kp: float = 0.5
    """Proportional gain [-]."""
    ki: float = 200.0
    """Integral gain [1/s]."""
    kd: float = 0.0
    """Derivative gain on the measured speed [s]."""
    d_filter: float = 0.0
    """Time constant of the filter on the speed estimate for P and D [s] (0: none)."""
    ff: float = 1.0
    """Feed-forward of the reference, as a fraction of v_ref / microstep_length."""
    integral_limit: float = 5e-3
    """Anti-windup: |ki x integral| <= integral_limit [m/s]."""
    v_max: float = 10e-3
    """Speed limit of the command [m/s]."""
    accel: float = 0.0
    """Acceleration limit of the command [m/s^2] (0: none)."""
    microstep_length: float = MICROSTEP_LENGTH["delta"]
    """Nominal rod advance per microstep [m]."""

    _POSITIVE = ("v_max", "microstep_length")


def _clamp_integral(integral, ki, limit):
    """Anti-windup clamp |ki x integral| <= limit (the integral is 0 where ki is 0)."""
    ki = np.asarray(ki, float)
    lim = np.asarray(limit, float) / np.where(ki > 0.0, ki, 1.0)
    return np.where(ki > 0.0, np.clip(integral, -lim, lim), 0.0)


class _Batched:
    """State arrays over N envs, the rate -> action map and the SB3-style ``predict``."""

    _state_names: tuple[str, ...] = ()
    _roles: dict[str, tuple[tuple[str, ...], float]] = {}
    """What the controller reads: role -> (candidate observation names, scale to SI)."""

    def __init__(self, observation_names: Sequence[str] = (), num_envs: int = 1,
                 dt: float = 1e-4, max_rate: float = MAX_RATE, rate_curve: float = 3.0,
                 names: dict[str, str] | None = None):
        self.dt = _check("dt", dt, lo_open=True)
        self.max_rate = _check("max_rate", max_rate, lo_open=True)
        self.rate_curve = _check("rate_curve", rate_curve, 1.0, 5.0)
        self.hold_action = False
        """The env has the hold entry (``hold_action``): actions get a column of -1 (not
        held: the loop commands its rates, rate 0 included, itself)."""
        self.names = dict(names or {})
        unknown = [k for k in self.names if k not in self._roles]
        if unknown:
            raise ValueError(f"unknown observation role(s) {unknown}; allowed: "
                             f"{list(self._roles)}")
        self._set_names(observation_names)
        self.num_envs = 0
        self.reset(num_envs)

    def _set_names(self, observation_names: Sequence[str]) -> None:
        self.observation_names = tuple(observation_names)
        self._index: dict[str, int] = {}
        if self.observation_names:
            for role, (cands, _) in self._roles.items():
                cands = (self.names[role],) if role in self.names else cands
                self._index[role] = find_entry(self.observation_names, cands, role)

    def reads(self, observation_names: Sequence[str]) -> bool:
        """True when every entry the controller reads is among ``observation_names``."""
        names = tuple(observation_names)
        return all(any(c in names for c in ((self.names[r],) if r in self.names else cands))
                   for r, (cands, _) in self._roles.items())

    def _read(self, obs, role: str) -> np.ndarray:
        """The ``role`` entries (N,) of observations (N, D), in SI units."""
        if not self._index:
            raise ValueError(f"{type(self).__name__} has no observation names: build it with "
                             "observation_names=..., from_env(env) or bind(env)")
        return obs[:, self._index[role]] * self._roles[role][1]

    def bind(self, env):
        """Read the observation names, envs, period, max rate and rate curve off ``env``
        (single, vector env or core) and reset every env; returns self."""
        core = env_core(env)
        c = core.config
        if c.action_mode != "microstep":
            raise ValueError(f"{type(self).__name__} drives the microstep action mode, the "
                             f"env has action_mode={c.action_mode!r}")
        self.dt = float(c.control_period)
        self.max_rate = float(core.player.max_rate)
        self.rate_curve = float(c.rate_curve)
        self.hold_action = bool(c.hold_action)
        self._set_names(core.task.observation_names)
        self.reset(core.num_envs)
        return self

    def _zero_state(self, n: int) -> dict[str, np.ndarray]:
        return {k: np.zeros(n) for k in self._state_names}

    def reset(self, n: int | None = None, idx=None) -> None:
        """``reset(n)``: new state for n envs; ``reset(idx=...)``: envs idx (indices or a
        mask) start again (the others keep their state); ``reset()``: all envs."""
        if idx is None:
            n = self.num_envs if n is None else int(n)
            if n < 1:
                raise ValueError(f"num_envs = {n!r} must be >= 1")
            self.num_envs = n
            for k, v in self._zero_state(n).items():
                setattr(self, k, v)
            self.rate = np.zeros(n)
            return
        idx = np.asarray(idx)
        for k in (*self._state_names, "rate"):
            getattr(self, k)[idx] = 0.0

    @classmethod
    def from_env(cls, env, *args, **kwargs):
        """A controller for ``env`` (see :meth:`bind`), built with ``args``/``kwargs``."""
        return cls(*args, **kwargs).bind(env)

    def to_action(self, rate) -> np.ndarray:
        """Rates (N,) [microsteps/s] -> actions (N, 1) of the env's microstep mode ((N, 2)
        with the hold entry at -1 where the env has ``hold_action``)."""
        a = rate_to_action(rate, self.max_rate, self.rate_curve)[:, None]
        if self.hold_action:
            a = np.concatenate((a, np.full_like(a, -1.0)), axis=1)
        return a

    def act(self, obs) -> np.ndarray:  # pragma: no cover - subclasses
        raise NotImplementedError

    def correctable(self) -> np.ndarray:
        """(N,) bool: where a residual correction may act on the action of the last
        ``act`` (:class:`~agents.closedloop.residual.Residual` with ``gate``); every env
        unless a controller says otherwise."""
        return np.ones(self.num_envs, bool)

    def __call__(self, obs) -> np.ndarray:
        return self.act(obs)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """SB3 signature: (actions (N, 1), None); ``episode_start`` (N,) resets those envs
        first."""
        obs = np.atleast_2d(np.asarray(obs, float))
        if obs.shape[0] != self.num_envs:
            self.reset(obs.shape[0])
        if episode_start is not None:
            start = np.asarray(episode_start, bool)
            if start.any():
                self.reset(idx=start)
        return self.act(obs).astype(np.float32), None


class PMDController(_Batched):
    """Target mode of a PMD401-class driver, for N envs at once.

    ``PMDController(gains, observation_names, num_envs=N, dt=control_period,
    max_rate=..., rate_curve=...)``; ``act(obs)`` (N, D) -> actions (N, 1). The loop can
    also be stepped on raw signals, ``rate_from(error_m, velocity_mps)`` -> rates (N,).
    ``from_env(env, gains)`` reads the names, period, max rate and rate curve off an env.
    """

    _state_names = ("integral", "v_filt")

    _state_names = ("integral", "v_filt")
    _roles = {"error": (ERROR_NAMES, 1e-6), "velocity": (VELOCITY_NAMES, 1e-3)}

    def __init__(self, gains: PMDGains | None = None, observation_names: Sequence[str] = (),
                 num_envs: int = 1, dt: float = 1e-4, max_rate: float = MAX_RATE,
                 rate_curve: float = 3.0, names: dict[str, str] | None = None,
                 limit_integral: bool = False):
        self.gains = PMDGains() if gains is None else gains
        self.limit_integral = bool(limit_integral)
        super().__init__(observation_names, num_envs, dt, max_rate, rate_curve, names)

    def cap(self, error) -> np.ndarray:
        """The motion limits of target mode at errors (N,) [m] -> the largest |v| [m/s]:
        min(v_max, sqrt(2 a_max |e|)), v_fine inside the final-approach window, 0 inside
        the deadband."""
        g = self.gains
        e = np.abs(np.asarray(error, float))
        cap = np.minimum(g.v_max, np.sqrt(2.0 * g.a_max * e))
        cap = np.where(e < g.fine_window, np.minimum(cap, g.v_fine), cap)
        return np.where(e <= g.deadband, 0.0, cap)

    def rate_from(self, error, velocity) -> np.ndarray:
        """One control period on raw signals: position errors (N,) [m], velocity estimates
        (N,) [m/s] -> microstep rates (N,) [microsteps/s]; updates the state.

        v = bias + clip(kp e - kd v_meas, +-cap(e)), bias = ki integral(e dt) (or, with
        ``limit_integral``, the limits on the whole sum); then |v| <= max_rate x
        microstep_length, r = v / microstep_length."""
        g, dt = self.gains, self.dt
        e = np.asarray(error, float)
        vel = np.asarray(velocity, float)
        alpha = dt / (g.d_filter + dt)  # 1 without a filter
        self.v_filt = self.v_filt + alpha * (vel - self.v_filt)
        cap = self.cap(e)
        hw = self.max_rate * g.microstep_length
        bias = g.ki * self.integral
        pd = g.kp * e - g.kd * self.v_filt
        v_unsat = bias + pd
        if self.limit_integral:
            v = np.clip(v_unsat, -cap, cap)
        else:
            v = bias + np.clip(pd, -cap, cap)
        v = np.clip(v, -hw, hw)
        # anti-windup: integration zone, no integration while the limits hold the output
        # back in the direction the error pushes, and a clamp on ki x integral
        if self.limit_integral:
            held = (v != v_unsat) & (np.sign(e) == np.sign(v_unsat - v))
        else:
            held = (np.abs(v) >= hw) & (np.sign(e) == np.sign(v))
        held = held | (np.abs(e) > g.integral_zone)
        integral = np.where(held, self.integral, self.integral + e * dt)
        self.integral = _clamp_integral(integral, g.ki, g.integral_limit)
        self.rate = v / g.microstep_length
        return self.rate

    def act(self, obs) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, float))
        return self.to_action(self.rate_from(self._read(obs, "error"),
                                             self._read(obs, "velocity")))


class PMDSpeedController(_Batched):
    """Speed mode of a PMD401-class driver, for N envs at once: the reference is fed
    forward (v_ref / microstep_length microsteps/s, scaled by ``ff``) and a PI(D) on the
    speed error corrects it."""

    _state_names = ("integral", "v_filt", "v_cmd", "v_prev")

    _roles = {"reference": (REFERENCE_NAMES, 1e-3), "speed": (SPEED_NAMES, 1e-3)}

    def __init__(self, gains: PMDSpeedGains | None = None,
                 observation_names: Sequence[str] = (), num_envs: int = 1, dt: float = 1e-4,
                 max_rate: float = MAX_RATE, rate_curve: float = 3.0,
                 names: dict[str, str] | None = None):
        self.gains = PMDSpeedGains() if gains is None else gains
        super().__init__(observation_names, num_envs, dt, max_rate, rate_curve, names)

    def rate_from(self, reference, speed) -> np.ndarray:
        """References (N,) and speed estimates (N,) [m/s] -> rates (N,) [microsteps/s]."""
        g, dt = self.gains, self.dt
        ref = np.asarray(reference, float)
        spd = np.asarray(speed, float)
        alpha = dt / (g.d_filter + dt)  # 1 without a filter
        self.v_filt = self.v_filt + alpha * (spd - self.v_filt)
        e = ref - self.v_filt
        dv = (self.v_filt - self.v_prev) / dt
        self.v_prev = self.v_filt
        v_unsat = g.ff * ref + g.kp * e + g.ki * self.integral - g.kd * dv
        cap = np.minimum(g.v_max, self.max_rate * g.microstep_length)
        v = np.clip(v_unsat, -cap, cap)
        step = np.where(np.asarray(g.accel) > 0.0, g.accel * dt, np.inf)
        v = np.clip(v, self.v_cmd - step, self.v_cmd + step)
        held = (np.abs(v - v_unsat) > 0.0) & (np.sign(e) == np.sign(v_unsat - v))
        integral = np.where(held, self.integral, self.integral + e * dt)
        self.integral = _clamp_integral(integral, g.ki, g.integral_limit)
        self.v_cmd = v
        self.rate = v / g.microstep_length
        return self.rate

    def act(self, obs) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, float))
        return self.to_action(self.rate_from(self._read(obs, "reference"),
                                             self._read(obs, "speed")))
