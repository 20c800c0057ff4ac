"""PiezoLegsVectorEnv: a natively batched ``gymnasium.vector.VectorEnv`` (next-step autoreset).

All sub-envs are motors of one :class:`~piezo_env.core.PiezoLegsCore`; the physics steps
them in lockstep. Sub-env i has its own generator (``reset(seed=s)`` seeds it with s + i),
so sub-env i follows the same trajectory as ``PiezoLegsEnv`` reset with seed s + i.

Autoreset (``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``, as Gymnasium's
SyncVectorEnv): the step after a sub-env terminates or truncates resets it, ignores its
action and returns its reset observation, reward 0 and no termination or truncation; its
step-info entries are masked out (``info["_key"]`` False) and the reset-info entries
(``load_n``, ``preload_n``, ``friction_scale``, ``actuation``) are given.

Inputs are checked before any work (:mod:`piezo_env.inputs`): ``step()`` before the first
``reset()`` raises ``gymnasium.error.ResetNeeded``; seeds must be None, an int >= 0 or
``num_envs`` such seeds; actions real numbers of shape (num_envs, A).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import error, spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import inputs
from .config import RENDER_MODES as CONFIG_RENDER_MODES
from .config import PiezoLegsConfig, check_options, make_config
from .core import PiezoLegsCore
from .env import RESET_NEEDED
from .inputs import RENDER_FPS, FrameClock, seeds_for

__all__ = ["PiezoLegsVectorEnv", "seeds_for"]


class PiezoLegsVectorEnv(VectorEnv):
    """``num_envs`` PiezoLegs motors batched in one physics call (see PiezoLegsEnv).

    Arguments: ``num_envs``; ``max_episode_steps`` (extra truncation by step count, as
    ``gym.make_vec(..., max_episode_steps=N)`` passes it; None: only ``episode_duration``);
    ``render_mode`` (None, 'rgb_array': ``render()`` gives a tuple of the sub-envs' frames;
    'human': sub-env 0 in a pygame window, updated by reset and step) and ``render_speed``
    (as PiezoLegsEnv: simulated seconds per real second, frames taken on sub-env 0's
    clock); and the keyword arguments of :class:`~piezo_env.config.PiezoLegsConfig` (or
    ``config=``).
    """

    metadata = {
        "render_modes": list(inputs.RENDER_MODES),
        "render_fps": RENDER_FPS,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 config: PiezoLegsConfig | None = None, **kwargs):
        mode, speed, kwargs = inputs.split_front_end_kwargs(config, kwargs, CONFIG_RENDER_MODES)
        self.config = make_config(config, **kwargs)
        self._core = PiezoLegsCore(self.config, num_envs, max_episode_steps)
        self.num_envs = self._core.num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = mode
        self.render_speed = speed
        self._clock = FrameClock(speed, self.metadata["render_fps"])
        self.frame_due = False
        self._window = None
        if mode == "human":
            from .render import HumanWindow

            self._window = HumanWindow(self.metadata["render_fps"])
        self._needs_reset = True
        lo, hi = self._core.task.observation_bounds()
        self.single_observation_space = spaces.Box(lo, hi, dtype=np.float32)
        self.single_action_space = spaces.Box(
            -1.0, 1.0, (self.config.action_dim,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._shape = (self.num_envs, self.config.action_dim)
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._every = np.ones(self.num_envs, dtype=bool)
        self._every.flags.writeable = False  # the mask of an entry every sub-env has
        self._masks: dict[tuple, dict] = {}  # info keys -> {"_key": self._every}

    @property
    def core(self) -> PiezoLegsCore:
        return self._core

    def reset(self, *, seed=None, options: dict[str, Any] | None = None):
        """Reset every sub-env. seed: None (continue each generator), an int s (sub-env i
        gets s + i) or a list of per-sub-env seeds. options: as PiezoLegsEnv, for all."""
        core = self._core
        seeds = seeds_for(seed, self.num_envs)
        check_options(options)  # before any generator is touched
        for i, s in enumerate(seeds):
            if s is not None or core.rngs[i] is None:
                core.rngs[i] = seeding.np_random(s)[0]
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        info = core.reset(None, options)
        self._prev_done[:] = False
        self._needs_reset = False
        self._clock.reset()
        self.frame_due = self._clock.due(0.0)
        if self.render_mode == "human":
            self.render()
        return core.observe(), self._with_masks(info)

    def step(self, actions):
        if self._needs_reset:
            raise error.ResetNeeded(RESET_NEEDED.format(type(self).__name__))
        core = self._core
        a = inputs.check_actions(actions, self._shape)
        obs, reward, terminated, truncated, info = core.step(a)
        done = self._prev_done
        out: dict[str, Any] = {}
        if done.any():
            idx = np.flatnonzero(done)
            rinfo = core.reset(idx)
            obs[idx] = core.observe()[idx]
            reward[idx] = 0.0
            terminated[idx] = False
            truncated[idx] = False
            live = ~done
            for k, v in info.items():
                v = v.copy()
                v[idx] = 0
                out[k] = v
                out["_" + k] = live
            for k, v in rinfo.items():
                if k in out:
                    out[k][idx] = v
                    out["_" + k] = np.ones(self.num_envs, dtype=bool)
                else:
                    col = np.zeros(self.num_envs, dtype=v.dtype)
                    col[idx] = v
                    out[k] = col
                    out["_" + k] = done.copy()
        else:
            out = self._with_masks(info)
        self._prev_done = terminated | truncated
        if done[0]:
            self._clock.reset()
        self.frame_due = self._clock.due(float(core.t[0]))
        if self.render_mode == "human" and self.frame_due:
            self.render()
        return obs, reward, terminated, truncated, out

    def _with_masks(self, info: dict) -> dict[str, Any]:
        """info with the mask ``_key`` of every entry: all sub-envs (one read-only array)."""
        keys = tuple(info)
        masks = self._masks.get(keys)
        if masks is None:
            masks = self._masks[keys] = dict.fromkeys(["_" + k for k in keys], self._every)
        out = dict(info)
        out.update(masks)
        return out

    def render(self):
        """rgb_array: a tuple of ``num_envs`` frames; human: shows sub-env 0 in the window
        (returns None); no render_mode: None."""
        if self.render_mode is None:
            return None
        from .render import render_frame

        if self.render_mode == "human":
            self._window.show(render_frame(self._core, 0))
            return None
        return tuple(render_frame(self._core, i) for i in range(self.num_envs))

    def close_extras(self, **kwargs):
        if self._window is not None:
            self._window.close()
