"""The training side of residual control: a VecEnv whose actions are corrections on top of
the baseline controller (:class:`agents.closedloop.residual.Residual`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents.closedloop.residual import Residual
from agents.rl.config import RESIDUAL_TASKS, TrainConfig

__all__ = ["ResidualVecEnv", "residual_of", "with_baseline_gains"]


def residual_of(cfg: TrainConfig, correction=None) -> Residual | None:
    """The config's :class:`Residual` (unbound), or None when ``residual.baseline`` is
    'none'."""
    r = cfg.residual
    if r.baseline == "none":
        return None
    from agents.closedloop.baselines import make

    task = RESIDUAL_TASKS[cfg.env_id]
    return Residual(make(task, r.baseline, r.gains), r.scale, correction, r.limit, r.gate)


def with_baseline_gains(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with the stored tuned gains written into ``residual.gains`` and
    ``imitate.gains`` where the section names a baseline but no gains (the run's
    config.yaml then holds the loop it trains on or imitates)."""
    import dataclasses

    from agents.closedloop.baselines import settings_dict

    for sec in ("residual", "imitate"):
        r = getattr(cfg, sec)
        if r.baseline == "none" or r.gains:
            continue
        gains = settings_dict(RESIDUAL_TASKS[cfg.env_id], r.baseline)
        cfg = dataclasses.replace(cfg, **{sec: dataclasses.replace(r, gains=gains)})
    return cfg


class ResidualVecEnv(VecEnvWrapper):
    """Actions in [-1, 1] are corrections: the env below gets
    ``residual.combine(obs, action)``, the baseline stepping on the last observation; the
    baseline's state of every finished sub-env starts again (SB3 autoreset)."""

    def __init__(self, venv: Any, residual: Residual):
        super().__init__(venv)
        self.residual = residual.bind(venv)
        self._obs: np.ndarray | None = None

    def reset(self):
        obs = self.venv.reset()
        self.residual.reset(self.num_envs)
        self._obs = obs
        return obs

    def step_async(self, actions) -> None:
        if self._obs is None:
            raise RuntimeError("reset() the env before step()")
        self.venv.step_async(self.residual.combine(self._obs, actions).astype(np.float32))

    def step_wait(self):
        obs, reward, done, infos = self.venv.step_wait()
        if np.any(done):
            self.residual.reset(idx=np.asarray(done, bool))
        self._obs = obs
        return obs, reward, done, infos
