"""Stable-Baselines3 VecEnv over the batched PiezoLegs core (same-step autoreset).

SB3's convention, as its DummyVecEnv: when sub-env i ends, ``step_wait`` returns its
reset observation at once, with the final one in ``infos[i]["terminal_observation"]``;
``infos[i]["TimeLimit.truncated"]`` is ``truncated and not terminated`` every step. Seeds
(``seed()`` / ``seed=``: sub-env i gets seed + i) and ``set_options`` apply at the next
``reset()``; they are checked when given (``seed``: None, an int >= 0 or ``num_envs``
such seeds; ``set_options``: None, a dict or ``num_envs`` dicts), actions in
``step_async`` (real numbers of shape (num_envs, A)), and stepping before the first
``reset()`` raises ``gymnasium.error.ResetNeeded``. Works under VecMonitor, VecNormalize
and the SB3 algorithms. Render modes: 'rgb_array' (``render()`` tiles the sub-envs'
frames, ``get_images()`` lists them) and 'human' (sub-env 0 in a pygame window, updated by
reset and step), with ``render_speed`` as PiezoLegsEnv.

>>> from piezo_env.sb3 import make_sb3_vec_env
>>> venv = make_sb3_vec_env(64, seed=0, load_range=(0.0, 4.0))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import error, spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from . import inputs
from .config import RENDER_MODES as CONFIG_RENDER_MODES
from .config import PiezoLegsConfig, check_options, make_config
from .core import PiezoLegsCore
from .env import RESET_NEEDED
from .inputs import RENDER_FPS, FrameClock

__all__ = ["PiezoLegsSB3VecEnv", "make_sb3_vec_env"]


class PiezoLegsSB3VecEnv(VecEnv):
    """``num_envs`` PiezoLegs motors as an SB3 VecEnv.

    Arguments: ``num_envs``; ``seed`` (None or int: seeds the first reset); ``info_keys``
    (which step-info keys go into each ``infos[i]``: None for all, () for none beyond the
    SB3 keys: building N dicts costs time at large N); ``max_episode_steps`` (extra
    truncation by step count); ``render_mode`` and ``render_speed`` (as PiezoLegsEnv);
    and the keyword arguments of :class:`~piezo_env.config.PiezoLegsConfig` (or ``config=``).
    """

    def __init__(self, num_envs: int = 1, seed: int | None = None, *,
                 info_keys: Sequence[str] | None = None,
                 max_episode_steps: int | None = None,
                 config: PiezoLegsConfig | None = None, **kwargs):
        mode, speed, kwargs = inputs.split_front_end_kwargs(config, kwargs, CONFIG_RENDER_MODES)
        self.config = make_config(config, **kwargs)
        self._core = PiezoLegsCore(self.config, num_envs, max_episode_steps)
        self.render_mode = mode
        self.render_speed = speed
        self._clock = FrameClock(speed, RENDER_FPS)
        self.frame_due = False
        self._window = None
        if mode == "human":
            from .render import HumanWindow

            self._window = HumanWindow(RENDER_FPS)
        self._needs_reset = True
        self.info_keys = None if info_keys is None else tuple(info_keys)
        known = self._core.task.step_info_keys + (("frequency_hz",) if self._core.waveform
                                                  else ())
        bad = [k for k in self.info_keys or () if k not in known]
        if bad:
            raise ValueError(f"unknown info_keys {bad}; allowed: {list(known)}")
        lo, hi = self._core.task.observation_bounds()
        obs_space = spaces.Box(lo, hi, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.config.action_dim,), dtype=np.float32)
        super().__init__(self._core.num_envs, obs_space, act_space)
        self.metadata = {"render_modes": list(inputs.RENDER_MODES), "render_fps": RENDER_FPS}
        self._shape = (self.num_envs, self.config.action_dim)
        self._actions = None
        if seed is not None:
            self.seed(seed)

    @property
    def core(self) -> PiezoLegsCore:
        return self._core

    # --- VecEnv API ---
    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seeds for the next reset: an int s >= 0 (sub-env i gets s + i), a list of
        ``num_envs`` seeds (int >= 0 or None), or None (a random base seed, as SB3 does)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = inputs.seeds_for(seed, self.num_envs)
        return self._seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Reset options for the next reset: None, one dict for every sub-env or a list of
        ``num_envs`` dicts (keys: those of PiezoLegsEnv.reset, checked now)."""
        self._options = [o or {} for o in inputs.options_for(options, self.num_envs,
                                                              check_options)]

    def reset(self):
        core = self._core
        for i, s in enumerate(self._seeds):
            if s is not None or core.rngs[i] is None:
                core.rngs[i] = seeding.np_random(s)[0]
        opts = [o or None for o in self._options]
        if all(o == opts[0] for o in opts):
            self._set_reset_infos(np.arange(self.num_envs), core.reset(None, opts[0]))
        else:  # per-env options: reset one by one
            for i, o in enumerate(opts):
                self._set_reset_infos(np.array([i]), core.reset([i], o))
        self._reset_seeds()
        self._reset_options()
        self._needs_reset = False
        self._clock.reset()
        self.frame_due = self._clock.due(0.0)
        if self.render_mode == "human":
            self._show()
        return core.observe()

    def _set_reset_infos(self, idx, info):
        cols = {k: v.tolist() for k, v in info.items()}
        for j, i in enumerate(idx.tolist()):
            self.reset_infos[i] = {k: col[j] for k, col in cols.items()}

    def step_async(self, actions: np.ndarray) -> None:
        if self._needs_reset:
            raise error.ResetNeeded(RESET_NEEDED.format(type(self).__name__))
        self._actions = inputs.check_actions(actions, self._shape, "actions")

    def step_wait(self):
        core = self._core
        a, self._actions = self._actions, None
        if a is None:
            raise RuntimeError("step_wait() called without step_async(actions)")
        obs, reward, terminated, truncated, info = core.step(a)
        dones = terminated | truncated
        keys = list(info) if self.info_keys is None else list(self.info_keys)
        cols = [(truncated & ~terminated).tolist()]
        cols += [info[k].tolist() if info[k].ndim == 1 else list(info[k]) for k in keys]
        names = ["TimeLimit.truncated", *keys]
        infos = [dict(zip(names, vals, strict=True)) for vals in zip(*cols, strict=True)]
        if dones.any():
            idx = np.flatnonzero(dones)
            for i in idx.tolist():
                infos[i]["terminal_observation"] = obs[i].copy()
            self._set_reset_infos(idx, core.reset(idx))
            obs[idx] = core.observe()[idx]
            if dones[0]:
                self._clock.reset()
        self.frame_due = self._clock.due(float(core.t[0]))
        if self.render_mode == "human" and self.frame_due:
            self._show()
        return obs, reward.astype(np.float32), dones, infos

    def render(self, mode: str | None = None):
        """render_mode 'human': shows sub-env 0 in the pygame window (None returned);
        'rgb_array': the sub-envs' frames tiled (SB3's convention), or with mode='human'
        shown tiled in the pygame window."""
        if self.render_mode == "human" and mode in (None, "human"):
            self._show()
            return None
        if self.render_mode == "rgb_array" and mode == "human":  # SB3 would need OpenCV
            from stable_baselines3.common.vec_env.base_vec_env import tile_images

            from .render import HumanWindow

            if self._window is None:
                self._window = HumanWindow(RENDER_FPS)
            self._window.show(tile_images(self.get_images()))
            return None
        return super().render(mode)

    def _show(self):
        from .render import render_frame

        self._window.show(render_frame(self._core, 0))

    def close(self) -> None:
        if self._window is not None:
            self._window.close()

    def _indices(self, indices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """Per-sub-env attributes: 'load' (this episode's L0 [N]), config fields, or
        attributes of this VecEnv (the same for all)."""
        idx = self._indices(indices)
        if attr_name == "load":
            return [float(self._core.cond.load[i]) for i in idx]
        if attr_name in inputs.FRONT_END_KWARGS:
            return [getattr(self, attr_name)] * len(idx)
        if attr_name in type(self.config).field_names():
            return [getattr(self.config, attr_name)] * len(idx)
        return [getattr(self, attr_name)] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        if attr_name in type(self.config).field_names():
            raise ValueError(f"{attr_name} is a config field; build a new env to change it")
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        idx = self._indices(indices)
        if method_name == "render":
            return [self._frame(i) for i in idx]
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self._frame(i) for i in range(self.num_envs)]

    def _frame(self, i: int):
        if self.render_mode is None:
            return None
        from .render import render_frame

        return render_frame(self._core, i)


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs) -> PiezoLegsSB3VecEnv:
    """The SB3 VecEnv of ``num_envs`` PiezoLegs motors from the env keyword arguments
    (those of PiezoLegsConfig, plus ``info_keys``, ``max_episode_steps``, ``render_mode``
    and ``render_speed``)."""
    return PiezoLegsSB3VecEnv(num_envs, seed=seed, **env_kwargs)
