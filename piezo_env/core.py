"""The batched core: N motors in lockstep under one config and one task; no gymnasium.

:class:`PiezoLegsCore` owns the physics (kernel tables, a backend picked by name, the state),
the driver (:mod:`piezo_env.physics.driver`), the sensors and each motor's generator for
resets; the task (:mod:`piezo_env.tasks`) says what is drawn, observed, rewarded and when an
episode ends. Actions in; observations, rewards, terminations, truncations and per-motor
info arrays out. The single env (N = 1), the native vector env and the SB3 VecEnv only add
their API's autoreset and info conventions on top, so they give identical trajectories.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .config import RANDOMIZATION, PiezoLegsConfig, check_options
from .physics.backends import get_backend
from .physics.drives import CHANNEL_OF_ELECTRODE
from .physics.kernel import Conditions, MotorState, motor_tables
from .physics.params import GRAVITY
from .physics.rollout import rollout
from .physics.scalars import const
from .physics.sensors import counter_normal
from .tasks import LOAD_MAX, make_task

__all__ = ["PiezoLegsCore", "StepRecord"]

assert np.array_equal(CHANNEL_OF_ELECTRODE, [0, 1, 2, 3, 0, 1, 2, 3])  # see step()

_ONE = const(1, np.int64)
_new = tuple.__new__  # a named tuple without its constructor's argument handling


class StepRecord(NamedTuple):
    """What one env step did, per motor, for the task's reward and info."""

    duration: float | np.ndarray
    """Simulated time of the step [s], scalar or (N,)."""
    rod_speed: np.ndarray
    """Mean rod velocity over the step, up positive [m/s], (N,)."""
    energy: np.ndarray
    """Electrical energy drawn over the step [J], (N,)."""
    clipped: np.ndarray
    """Volts the driver limits cut off, (N,)."""
    frequency: np.ndarray | None
    """Drive-cycle frequency [Hz] (waveform mode), (N,), else None."""


class PiezoLegsCore:
    """N PiezoLEGS motors stepped in lockstep, with per-motor generators for resets.

    ``rngs[i]`` is sub-env i's ``np.random.Generator`` (the front-ends seed it). The step
    path is vectorised over motors; only resets loop over the motors being reset.
    """

    def __init__(self, config: PiezoLegsConfig, num_envs: int = 1,
                 max_episode_steps: int | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid: it must be an integer >= 1")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps = {max_episode_steps!r} is invalid: it must be None or an "
                "integer >= 1"
            )
        self.config = c = config
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.waveform = c.action_mode == "waveform"
        self.microstep = c.action_mode == "microstep"
        self.n_out = 8 if c.action_mode == "electrodes" else 4
        self.action_dim = c.action_dim
        self.task = make_task(c)
        self.obs_dim = len(self.task.observation_names)
        self.player = c.player()
        if self.waveform:
            self.episode_steps = None
        else:
            self.episode_steps = max(1, math.ceil(c.episode_duration / c.control_period - 1e-9))
        self._build_model()
        self.cond = self._conditions(n)
        self.state = self.model.initial_state(n)
        z = np.zeros
        self.u = z((n, self.n_out))  # driver output voltages now [V]
        self.prev_action = z((n, self.action_dim))
        self.t = z(n)
        self.steps = z(n, np.int64)
        self.x_meas = z(n)
        self.v_meas = z(n)
        self.tip = z((n, 4, 2))
        self.normal = z((n, 4))
        self.friction = z((n, 4))
        self.noise_key = z(n, np.uint64)
        self.table_position = z(n)
        """Microstep mode: each motor's position in the waveform table [microsteps]."""
        self.rate = z(n)
        """Microstep mode: the rate played over the last step [microsteps/s]."""
        self.encoder = c.encoder()
        self.counts = z(n, np.int64)
        """Encoder reading [counts] (with an encoder)."""
        self.enc_state = self.encoder.init(n) if self.encoder is not None else None
        # constants of the step path
        self._copies = 2 if self.n_out == 4 else 1
        """Copies of the driver outputs side by side on the electrodes (the wiring)."""
        self._period = const(c.control_period)
        """The control period [s] as a 0-d float64 array."""
        self._plain_sensor = self.encoder is None and c.position_noise == 0.0
        """The position reading is the rod position (no noise, no encoder)."""

    # --- construction and pickling ---
    def _build_model(self):
        c = self.config
        self._backend = get_backend(c.backend)
        if self.waveform:
            dts = tuple(self.player.step_durations.tolist())
            self.model = motor_tables(c.motor_params, dts, c.friction)
        else:
            self.model = motor_tables(c.motor_params, c.dt, c.friction)

    def __getstate__(self):  # the tables and the task are rebuilt from the config
        d = self.__dict__.copy()
        d.pop("model")
        d.pop("task")
        d.pop("_backend")
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self.task = make_task(self.config)
        self._build_model()

    def _conditions(self, n, load=0.0, preload=None, friction_scale=1.0, actuation=1.0):
        c = self.model.conditions(n, load=load, direction=self.config.direction,
                                  preload=preload, friction_scale=friction_scale,
                                  actuation=actuation)
        f = c.friction._replace(slope=c.friction.slope.copy(), mu_max=c.friction.mu_max.copy(),
                                scale=c.friction.scale.copy())
        return Conditions(c.load.copy(), c.preload.copy(), c.mass.copy(), f,
                          c.actuation.copy())

    def _action_of_rest(self) -> np.ndarray:
        """The action that holds the reset voltages (0 V, clipped into the range)."""
        c = self.config
        a0 = np.clip((0.0 - c.voltage_min) / (0.5 * (c.voltage_max - c.voltage_min)) - 1.0,
                     -1.0, 1.0)
        if self.microstep:
            return np.zeros(self.action_dim)  # rate 0: the table stays where it is
        a = np.full(self.action_dim, a0)
        if self.waveform:
            a[0] = -1.0
        return a

    # --- reset ---
    def reset(self, idx=None, options: dict | None = None) -> dict[str, np.ndarray]:
        """Reset the motors ``idx`` (all if None) from their generators; returns the reset
        info arrays over those motors."""
        c = self.config
        idx = np.arange(self.num_envs) if idx is None else np.asarray(idx, np.intp)
        override = check_options(options)
        k = idx.size
        loads = np.empty(k)
        pre = np.full(k, c.motor_params.preload)
        fscale = np.ones(k)
        act = np.ones(k)
        keys = np.zeros(k, np.uint64)
        draws: dict[str, np.ndarray] = {}
        for j, i in enumerate(idx.tolist()):  # draws from each motor's own generator
            rng = self.rngs[i]
            if rng is None:
                from gymnasium.utils import seeding

                rng = self.rngs[i] = seeding.np_random()[0]
            if "load" in override:
                loads[j] = override["load"]
            else:
                loads[j] = self.task.reset_load(rng)
            for name, value in self.task.draw(rng).items():
                draws.setdefault(name, np.empty(k))[j] = value
            if c.randomize:
                fscale[j] = rng.uniform(*RANDOMIZATION["friction_scale"])
                pre[j] *= rng.uniform(*RANDOMIZATION["preload"])
                act[j] = rng.uniform(*RANDOMIZATION["actuation"])
            if c.position_noise > 0.0:
                keys[j] = rng.integers(0, 2**63, dtype=np.uint64)
        new = self._conditions(k, loads, pre, fscale, act)
        cond = self.cond
        for full, part in ((cond.load, new.load), (cond.preload, new.preload),
                           (cond.mass, new.mass), (cond.actuation, new.actuation),
                           *zip(cond.friction, new.friction, strict=True)):
            full[idx] = part
        init = self.model.initial_state(k)
        self.state = MotorState(*(f.copy() for f in self.state))
        for full, part in zip(self.state, init, strict=True):
            full[idx] = part
        # copy before writing, so arrays handed out earlier (obs, info) never change
        for name in ("u", "prev_action", "t", "steps", "noise_key", "x_meas", "v_meas", "tip",
                     "normal", "friction"):
            setattr(self, name, getattr(self, name).copy())
        self.u[idx] = 0.0
        self.prev_action[idx] = self._action_of_rest()
        self.t[idx] = 0.0
        self.steps[idx] = 0
        self.noise_key[idx] = keys
        self.x_meas[idx] = self._noise(idx)
        self.v_meas[idx] = 0.0
        self.tip[idx] = 0.0
        self.normal[idx] = 0.0
        self.friction[idx] = 0.0
        if self.microstep:
            self.table_position = self.table_position.copy()
            self.table_position[idx] = 0.0
            self.rate = self.rate.copy()
            self.rate[idx] = 0.0
        if c.settle_time > 0.0:
            self._settle(idx)
        if self.encoder is not None:
            self.enc_state = self.encoder.reset(self.enc_state, idx, 0.0)
            self.counts = self.counts.copy()
            self.counts[idx] = 0
            self.x_meas[idx] = 0.0
        self.task.on_reset(self, idx, draws)
        return {
            "load_n": cond.load[idx].copy(),
            "preload_n": cond.preload[idx].copy(),
            "friction_scale": cond.friction.scale[idx, 0].copy(),
            "actuation": cond.actuation[idx, 0, 0].copy(),
            **self.task.reset_info(self, idx),
        }

    def _settle(self, idx: np.ndarray) -> None:
        """Hold the motors ``idx`` (just reset) at rest under their loads for the config's
        ``settle_time``: the action of rest through the same driver and physics as a step,
        as one run of the backend; then their rod position is counted from where it came
        to rest (the rod's velocity, the legs and contacts keep their settled state)."""
        c = self.config
        k = idx.size
        n = max(1, round(c.settle_time / c.control_period))
        u = self.u[idx]
        rate, position = np.zeros(k), self.table_position[idx]  # the table stays put
        rest = np.broadcast_to(self._action_of_rest(), (k, self.action_dim))
        chunks = []
        for _ in range(n):  # the slew limit is sequential; vectorised over motors
            if self.microstep:
                volts, _, _, _ = self.player.play(rate, position, u, c.control_period,
                                                  c.substeps)
                elec = np.concatenate((volts, volts), axis=-1)
                u = volts[-1]
            else:
                elec, u, _ = self.player.play(rest, u, self._copies)
            chunks.append(elec if not chunks else elec[1:])
        cond = self.cond
        sub = Conditions(cond.load[idx], cond.preload[idx], cond.mass[idx],
                         type(cond.friction)(*(x[idx] for x in cond.friction)),
                         cond.actuation[idx])
        state = MotorState(*(field[idx] for field in self.state))
        st, out, _, _ = rollout(self.model, state, np.concatenate(chunks, axis=0), sub,
                                backend=self._backend)
        for full, part in zip(self.state, st, strict=True):
            full[idx] = part
        self.state.rod_x[idx] = 0.0
        self.u[idx] = u
        self.tip[idx], self.normal[idx], self.friction[idx] = out.tip, out.normal, out.friction

    def set_load(self, idx, load) -> None:
        """Change the hanging weight L0 [N] of the motors ``idx`` now (a load step within an
        episode); the moving mass follows. Arrays handed out earlier do not change."""
        idx = np.asarray(idx, np.intp)
        load = np.broadcast_to(np.asarray(load, float), idx.shape)
        if not np.all(np.isfinite(load) & (load >= 0.0) & (load <= LOAD_MAX)):
            raise ValueError(f"load must be within [0, {LOAD_MAX}] N, got {load!r}")
        cond = self.cond
        new_load, new_mass = cond.load.copy(), cond.mass.copy()
        new_load[idx] = load
        new_mass[idx] = self.config.motor_params.rod_mass + load / GRAVITY
        self.cond = cond._replace(load=new_load, mass=new_mass)

    def _measure(self, x: np.ndarray) -> np.ndarray:
        """The position reading [m] of every motor after a step: the encoder's count (with
        its noise and latency), or the rod position plus the sensor noise."""
        if self.encoder is None:
            return x + self._noise()
        keys = self.noise_key if self.config.position_noise > 0.0 else None
        counters = self.steps if keys is not None else None
        self.counts, self.enc_state = self.encoder.read(self.enc_state, x, keys, counters)
        return self.encoder.to_length(self.counts)

    def _noise(self, idx=None) -> np.ndarray:
        """Sensor noise [m] of motors idx (all if None) at their current step index."""
        s = self.config.position_noise
        if s == 0.0:
            return np.zeros(self.num_envs if idx is None else len(idx))
        if idx is None:
            return s * counter_normal(self.noise_key, self.steps)
        return s * counter_normal(self.noise_key[idx], self.steps[idx])

    # --- the step ---
    def step(self, a: np.ndarray):
        """Advance every motor by one env step with checked actions a (N, A) in [-1, 1].

        Returns (obs (N, D) float32, reward (N,), terminated (N,), truncated (N,), info
        dict of (N, ...) arrays)."""
        x0 = self.state.rod_x
        if self.waveform:
            volts, level, clipped = self.player.play(a, self.u)
            freq = self.player.grid[level]
            duration = dur = 1.0 / freq
            rate = level
            u1 = volts[-1]
            elec = np.concatenate((volts, volts), axis=-1)  # the wiring (see below)
        elif self.microstep:
            c = self.config
            a0 = a[:, 0]
            cmd = np.sign(a0) * np.abs(a0) ** c.rate_curve * self.player.max_rate
            if c.hold_action:  # the hold entry > 0: rate 0, whatever a0 commands
                cmd = np.where(a[:, 1] > 0.0, 0.0, cmd)
            volts, self.table_position, clipped, _ = self.player.play(
                cmd, self.table_position, self.u, c.control_period, c.substeps)
            self.rate = cmd
            u1 = volts[-1]
            freq, rate, duration, dur = None, None, c.control_period, self._period
            # the wiring feeds channels 0-3 to legs 1-2, then again 3-4
            elec = np.concatenate((volts, volts), axis=-1)
        else:  # the ramp itself: the backend plays it (with the wiring's copies)
            elec, u1, clipped = self.player.ramp(a, self.u, self._copies)
            freq, rate, duration, dur = None, None, self.config.control_period, self._period
        st, out, energy, _ = rollout(self.model, self.state, elec, self.cond,
                                     backend=self._backend, rate=rate)
        self.state = st
        self.u = u1
        self.tip, self.normal, self.friction = out.tip, out.normal, out.friction
        self.prev_action = a
        # (dur: the duration as a float64 array, 0-d for a fixed period: the same arithmetic
        # as the Python float, without its conversion in every operation)
        self.t = self.t + dur
        self.steps = self.steps + _ONE
        x = st.rod_x
        speed = (x - x0) / dur
        if self._plain_sensor:
            # the reading is the rod position itself, so the measured velocity is the rod's
            # mean speed (the last reading is x0: the same floats)
            self.x_meas, self.v_meas = x, speed
        else:
            x_meas = self._measure(x)
            self.v_meas = (x_meas - self.x_meas) / dur
            self.x_meas = x_meas
        rec = _new(StepRecord, (duration, speed, energy, clipped, freq))
        task = self.task
        task.on_step(self, rec)
        reward, reward_info = task.reward(self, rec)
        terminated = task.terminated(self)
        truncated = task.truncated(self)
        if self.max_episode_steps is not None:
            truncated = truncated | (self.steps >= self.max_episode_steps)
        info = task.step_info(self, rec, reward_info)
        return task.observe(self), reward, terminated, truncated, info

    # --- observation ---
    def observe(self) -> np.ndarray:
        """Observations of all motors, (N, D) float32 (the task's observation table)."""
        return self.task.observe(self)

    def electrode_voltages(self) -> np.ndarray:
        """Present electrode voltages [V], (N, 8)."""
        return self.u[:, CHANNEL_OF_ELECTRODE] if self.n_out == 4 else self.u
