"""PiezoLegsEnv: the single Gymnasium environment (the batched core with one motor)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import inputs
from .config import RENDER_MODES as CONFIG_RENDER_MODES
from .config import PiezoLegsConfig, check_options, make_config
from .core import PiezoLegsCore
from .inputs import RENDER_FPS, FrameClock

__all__ = ["RESET_NEEDED", "PiezoLegsEnv"]

RESET_NEEDED = "Cannot call {}.step() before calling reset(): reset the environment first"


class PiezoLegsEnv(gym.Env):
    """PiezoLegs-v0: drive a four-legged walking piezo motor (PiezoLEGS class) to lift or
    lower a hanging weight, with the voltages a real driver can deliver.

    ## Description

    Four bimorph legs, each with an upper and a lower stack electrode, stand under a drive
    rod pressed onto their tips by a preload (50 N). Pair A (legs 1 and 3) and pair B (legs 2
    and 4) are wired to two driver channels each (upper, lower). Bending and extending the
    legs in the right phase walks the rod along its axis against the hanging weight L0
    (gravity pulls down, -x). The physics is :mod:`piezo_env.physics`: reduced Timoshenko
    piezo legs, normal load sharing between the legs, slip-velocity (or Coulomb, LuGre)
    friction, implicit and second-order; see its docs.

    The driver: voltages in [voltage_min, voltage_max] (0-24 V); each output is slew-limited
    to current_limit / channel_capacitance (100 mA over ~0.79 uF: ~127 V/ms); in the
    waveform mode the cycle frequency is at most max_frequency (2500 Hz). What a limit cuts
    off is ``info["clipped_v"]``.

    ## Action space

    ``Box(-1, 1, (A,), float32)``; values are clipped to [-1, 1]; NaN, inf or a wrong shape
    raise ``ValueError``. a in [-1, 1] maps linearly to V = voltage_min + (a + 1)/2
    (voltage_max - voltage_min).

    | ``action_mode`` | A | one step | a[j] sets |
    |---|---|---|---|
    | ``"channels"`` (default) | 4 | ``control_period`` (25 us) | channel j target [V] |
    | ``"electrodes"`` | 8 | ``control_period`` | electrode j target [V] |
    | ``"waveform"`` | K + 1 (17) | one drive cycle | a[0] frequency, a[1:] table [V] |

    * channels: A upper, A lower, B upper, B lower. Each output ramps linearly from its
      present voltage toward the target over the period, slew-limited; the physics steps
      (12.5 us) see the ramp.
    * electrodes: leg 1 upper, leg 1 lower, ..., leg 4 lower, each ramped the same way.
    * waveform: a[0] in [-1, 1] picks one of ``frequency_levels`` (256) log-spaced cycle
      frequencies in [min_frequency, max_frequency] (100-2500 Hz); a[1:] is the K-sample
      table, played (linear, periodic) on the four channels with the lower stack lagging
      the upper by 90 deg and pair B lagging pair A by 180 deg (the stack lag reversed for
      ``direction="lower"``), as a PiezoLEGS driver plays its tables; the cycle is
      ``steps_per_cycle`` (64) physics steps of 1 / (f steps_per_cycle), each slew-limited.

    ## Observation space

    ``Box(float32)``; the default (``observe="sensor"``) is what a controller measures:

    | index | observation | unit | bounds: +/- or range (typical) |
    |---|---|---|---|
    | 0 | rod velocity from the position sensor, (x_k - x_k-1) / step | mm/s | 1e5 (10) |
    | 1 | rod displacement since reset (+ noise ``position_noise``) | um | 1e6 (200) |
    | 2 .. 1+A | previous action (after reset: the action holding 0 V) | - | 1 |
    | 2+A, 3+A | sin, cos of the drive-clock phase 2 pi clock_frequency t | - | 1 |

    ``observe="full"`` appends, at the end of the step:

    | offset | observation | unit | bounds: +/- or range (typical) |
    |---|---|---|---|
    | +0 .. +3 | tip axial displacement, legs 1-4 | um | 1e3 (2) |
    | +4 .. +7 | tip transverse displacement, legs 1-4 | um | 1e3 (2) |
    | +8 .. +11 | normal force of each leg on the rod (sharing the preload) | N | 0-1e4 (0-50) |
    | +12 .. +15 | friction force of each leg on the rod, up positive | N | 1e4 (15) |

    ``observe_load=True`` appends L0 [N] (last, [0, 50]). The bounds are the sensors'
    ranges: readings saturate there (the physics stays far inside them). No other scaling
    is applied: the units are chosen so that typical values are O(1)-O(100); wrap with
    ``NormalizeObservation`` / ``VecNormalize`` for learning. Names, in order:
    ``env.unwrapped.observation_names``.

    ## Rewards

    reward = rod speed along the task direction over the step [mm/s] (displacement over the
    step / step duration; up for ``"lift"``, down for ``"lower"``)
    - energy_weight * electrical energy over the step [mJ] - clip_weight * clipped voltage
    [V]. ``info`` holds ``reward_speed``, ``reward_energy`` and ``reward_clip``, which sum
    exactly to the reward, and ``rod_speed_mps`` (signed, up positive), ``electrical_power_w``
    (mean over the step), ``electrical_energy_mj``, ``normal_forces_n`` (4,), ``load_n``,
    ``clipped_v`` (channels/electrodes: sum over the outputs of |target - reached| at the
    end of the step; waveform: its mean over the cycle's physics steps), ``time_s`` and
    ``frequency_hz`` (waveform).

    ## Starting state

    Motor at rest: legs undeformed, all voltages 0 V, rod at x = 0 with zero velocity. L0 is
    ``load`` or drawn from ``load_range`` (0-6 N; uniform unless ``load_skew``) with
    ``np_random``; with
    ``randomize=True`` the friction scale, preload and actuation are drawn too (see
    :data:`piezo_env.config.RANDOMIZATION`). ``reset(options={"load": L})`` fixes L0 for one
    episode; any other option raises ``ValueError``. Reset info: ``load_n``, ``preload_n``,
    ``friction_scale``, ``actuation``.

    ## Episode end

    Truncation after ``episode_duration`` (0.02 s: 800 steps in the channels mode; the
    registered waveform id uses 0.04 s, at most 100 cycles). The env truncates by itself,
    so ``gym.make``, ``gym.make_vec`` and ``make_sb3_vec_env`` give the same episodes for any
    ``episode_duration``: the ids are registered without ``max_episode_steps`` (their
    ``spec.max_episode_steps`` is None; ``gym.make(id, max_episode_steps=N)`` still adds a
    ``TimeLimit`` that truncates earlier). Termination only when the rod leaves its stroke,
    |x| > ``travel`` (10 mm): a real rod runs out of its bearings. ``step()`` before the
    first ``reset()`` raises ``gymnasium.error.ResetNeeded``.

    The ids' ``reward_threshold`` is the return of an episode whose mean lifting speed is
    5 mm/s (:data:`piezo_env.THRESHOLD_SPEED_MM_S`): 4000 for ``PiezoLegs-v0`` (800 steps
    x 5 mm/s; the paper's trapezoid gets about 2500 at the mean load 3 N, a 2500 Hz
    trapezoid about 6100) and 500 for ``PiezoLegsWaveform-v0`` (100 cycles at the 2500 Hz
    cap x 5 mm/s: its return sums one speed per cycle, so it also rewards cycling fast).

    ## Arguments

    Keyword arguments: the fields of :class:`piezo_env.config.PiezoLegsConfig` (each
    documented with its unit and allowed range; a bad value raises ``ValueError`` naming the
    field and range, an unknown keyword raises ``ValueError`` naming it), or
    ``config=PiezoLegsConfig(...)``. Seeds: None or an integer >= 0 (else ``TypeError`` /
    ``ValueError``). Actions: real numbers of any integer or float dtype; complex, bool or
    string actions raise ``TypeError``.

    Rendering (front-end keywords, not config fields): ``render_mode`` None, ``"rgb_array"``
    (``render()`` returns the frame, 320 x 480 x 3 uint8: see :mod:`piezo_env.render`) or
    ``"human"`` (a pygame window, updated by ``reset`` and ``step``; needs
    ``pip install pygame``); ``render_speed`` (None, or simulated seconds shown per real
    second, (0, 100]): with it only the steps that cross a multiple of render_speed /
    render_fps simulated seconds are frames (``env.frame_due``), so the human window, at
    ``metadata["render_fps"]`` (30), shows real motion slowed down 1 / render_speed times
    (1e-3: 1000 x, one 0.02 s episode in 20 s); None: every step is a frame (one 25 us step
    per frame, 1333 x slow motion).

    >>> import gymnasium as gym, piezo_env
    >>> env = gym.make("PiezoLegs-v0", load=2.0, observe="full")
    >>> envs = gym.make_vec("PiezoLegs-v0", num_envs=256)      # native batched

    ## Version history

    * v0: initial release (channels, electrodes and waveform modes; driver limits; lifting
      and lowering; sensor and full observations).
    """

    metadata = {"render_modes": list(inputs.RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, config: PiezoLegsConfig | None = None, **kwargs):
        mode, speed, kwargs = inputs.split_front_end_kwargs(config, kwargs, CONFIG_RENDER_MODES)
        self.config = make_config(config, **kwargs)
        self.render_mode = mode
        self.render_speed = speed
        self._core = PiezoLegsCore(self.config, 1)
        lo, hi = self._core.task.observation_bounds()
        self.observation_space = spaces.Box(lo, hi, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.config.action_dim,), dtype=np.float32)
        self._shape = (self.config.action_dim,)
        self._needs_reset = True
        self._clock = FrameClock(speed, self.metadata["render_fps"])
        self.frame_due = False
        """Whether the last reset or step is a frame at ``render_speed`` (always True when
        render_speed is None): a recorder keeps ``render()`` of those steps only."""
        self._window = None
        if mode == "human":
            from .render import HumanWindow

            self._window = HumanWindow(self.metadata["render_fps"])

    @property
    def core(self) -> PiezoLegsCore:
        """The batched core (one motor) under this env."""
        return self._core

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Name of every observation entry, in order (the task's observation table)."""
        return self._core.task.observation_names

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = inputs.check_seed(seed)
        check_options(options)  # before the generator is touched
        super().reset(seed=seed)
        core = self._core
        core.rngs[0] = self.np_random
        info = core.reset(None, options)
        self._needs_reset = False
        self._clock.reset()
        self.frame_due = self._clock.due(0.0)
        if self.render_mode == "human":
            self.render()
        return core.observe()[0], {k: v[0] for k, v in info.items()}

    def step(self, action):
        if self._needs_reset:
            raise gym.error.ResetNeeded(RESET_NEEDED.format(type(self).__name__))
        core = self._core
        a = inputs.check_actions(action, self._shape)
        obs, reward, terminated, truncated, info = core.step(a[None])
        clock = self._clock
        self.frame_due = True if clock.period is None else clock.due(float(core.t[0]))
        if self.render_mode == "human" and self.frame_due:
            self.render()
        return (obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                {k: v[0] for k, v in info.items()})

    def render(self):
        """rgb_array: the frame now, (320, 480, 3) uint8. human: shows it in the pygame
        window (reset and the steps that are frames at ``render_speed`` do so themselves)
        and returns None."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; use render_mode='rgb_array' or "
                "'human'"
            )
            return None
        from .render import render_frame

        frame = render_frame(self._core, 0)
        if self.render_mode == "human":
            self._window.show(frame)
            return None
        return frame

    def close(self):
        if self._window is not None:
            self._window.close()
        super().close()
