"""Building the pieces of a training run from a :class:`~agents.rl.config.TrainConfig`:
the batched SB3 VecEnv (under VecMonitor), the fixed-load evaluation env, VecNormalize,
the PPO hyperparameters and model, and the SB3 logger formats.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.rl import resolve
from agents.rl.config import TrainConfig

__all__ = [
    "build_model",
    "env_kwargs_of",
    "logger_formats",
    "make_eval_env",
    "make_vec_env",
    "ppo_hyperparameters",
    "wrap_normalize",
]


def env_kwargs_of(cfg: TrainConfig) -> dict:
    """Resolved env keyword arguments (registration defaults of env_id, then the config);
    see :func:`agents.rl.resolve.env_kwargs`."""
    return resolve.env_kwargs(cfg)


def make_vec_env(cfg: TrainConfig, n_envs: int, seed: int | None, **overrides: Any) -> Any:
    """The SB3 VecEnv (batched physics) under VecMonitor, from the config's env kwargs;
    with a residual baseline, its actions are corrections (:mod:`agents.rl.residual_env`)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.rl.residual_env import ResidualVecEnv, residual_of
    from piezo_env.sb3 import make_sb3_vec_env
    from piezo_env.tasks import TASKS

    kw = resolve.env_kwargs(cfg, **overrides)
    task_keys = TASKS[resolve.env_config(cfg, **overrides).task].step_info_keys
    wanted = ("rod_speed_mps", "electrical_power_w", "reward_speed", "time_s") + \
        (("load_n",) if cfg.ppo.gamma_by_load is not None else ())
    keys = tuple(k for k in wanted if k in task_keys)  # what the logs, the evaluation and
    # the load discount read, where given
    venv = make_sb3_vec_env(n_envs, seed=seed, info_keys=keys, **kw)
    residual = residual_of(cfg)
    if residual is not None:  # the policy's actions correct a baseline controller
        venv = ResidualVecEnv(venv, residual)
    return VecMonitor(venv)


def make_eval_env(cfg: TrainConfig, seed: int) -> Any:
    """The periodic-evaluation env: one episode per sub-env, each at a fixed load spread
    evenly over the training load range (the configured fixed load, if any), so that
    successive evaluations, and the best-model choice, compare like with like; with
    ``eval.repeat_episodes`` every reset reseeds it with ``seed``, so the task's own
    draws repeat too."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    n = max(1, cfg.eval.n_episodes)
    repeat = cfg.eval.repeat_episodes
    ec = resolve.env_config(cfg)
    if ec.load is not None:
        loads = [float(ec.load)] * n
    else:
        lo, hi = ec.load_range
        loads = np.linspace(lo, hi, n).tolist()

    class FixedLoads(VecEnvWrapper):
        """Re-applies the per-sub-env loads at every reset()."""

        def reset(self):
            if repeat:
                self.venv.seed(seed)
            self.venv.set_options([{"load": x} for x in loads])
            return self.venv.reset()

        def step_wait(self):
            return self.venv.step_wait()

    return wrap_normalize(FixedLoads(make_vec_env(cfg, n, seed)), cfg, training=False)


def wrap_normalize(venv: Any, cfg: TrainConfig, training: bool = True) -> Any:
    """``venv`` under VecNormalize as the config's ``normalize`` section says (rewards
    normalised only while ``training``)."""
    from stable_baselines3.common.vec_env import VecNormalize

    n = cfg.normalize
    return VecNormalize(venv, training=training, norm_obs=n.obs,
                        norm_reward=n.reward and training, clip_obs=n.clip_obs,
                        clip_reward=n.clip_reward, gamma=cfg.ppo.gamma)


def _schedule(kind: str, value: float) -> Any:
    if kind == "linear":
        from stable_baselines3.common.utils import LinearSchedule

        return LinearSchedule(value, 0.0, 1.0)
    return value


def ppo_hyperparameters(cfg: TrainConfig) -> dict:
    """The PPO arguments of the config that a loaded model takes over on --resume (all
    but the policy network and use_sde, which the saved weights fix)."""
    p = cfg.ppo
    buffer = None  # SB3's default
    if p.gamma_by_load is not None:
        from agents.rl.discount import LoadDiscountBuffer

        buffer = LoadDiscountBuffer
    return dict(rollout_buffer_class=buffer,
                learning_rate=_schedule(p.lr_schedule, p.learning_rate), n_steps=p.n_steps,
                batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma,
                gae_lambda=p.gae_lambda, clip_range=_schedule(p.clip_schedule, p.clip_range),
                ent_coef=p.ent_coef, vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm,
                target_kl=p.target_kl, sde_sample_freq=p.sde_sample_freq,
                normalize_advantage=p.normalize_advantage)


def build_model(cfg: TrainConfig, venv: Any) -> Any:
    """A new SB3 PPO model (MlpPolicy) on ``venv`` from the config's policy and ppo
    sections."""
    import torch
    from stable_baselines3 import PPO

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU,
           "leaky_relu": torch.nn.LeakyReLU}[cfg.policy.activation_fn]
    pk = dict(net_arch=dict(pi=list(cfg.policy.net_arch),
                            vf=list(cfg.policy.vf_arch or cfg.policy.net_arch)),
              activation_fn=act, log_std_init=cfg.policy.log_std_init,
              ortho_init=cfg.policy.ortho_init)
    return PPO("MlpPolicy", venv, use_sde=cfg.ppo.use_sde, policy_kwargs=pk, seed=cfg.seed,
               device=cfg.device, verbose=0, **ppo_hyperparameters(cfg))


def logger_formats() -> list[str]:
    """CSV always; TensorBoard when it is importable (in the dev extra; not a runtime
    dependency)."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return ["csv"]
    return ["csv", "tensorboard"]
