"""SB3 callbacks of piezo-train: the progress bar, the mean rod speed of each rollout,
periodic atomic checkpoints, the policy warm-up (value updates only at the start), and the
periodic evaluation (with its mean rod speed) whose
best model is replaced only by a strictly better mean reward (also across resumed
segments, via best/best.json).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from agents.rl.checkpoints import read_best, save_best, save_checkpoint
from agents.rl.config import TrainConfig

__all__ = ["PolicyWarmup", "ProgressBar", "SpeedEvalCallback", "make_callbacks",
           "policy_parameters"]


def _progress_callback_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


def _eval_callback_base():
    from stable_baselines3.common.callbacks import EvalCallback

    return EvalCallback


class SpeedEvalCallback(_eval_callback_base()):
    """SB3's EvalCallback that also measures each evaluation's mean rod speed along the
    task direction [mm/s]: the mean of ``reward_speed`` over the evaluation's steps (the
    steps evaluate_policy counts, as passed to the EvalCallback's per-step evaluation
    hook). It is logged as ``eval/speed_mm_s`` with the evaluation's other eval/ values
    and kept as :attr:`last_speed_mm_s`, already set when ``callback_on_new_best`` and
    ``callback_after_eval`` run (an SB3 without that hook: no speed, None)."""

    last_speed_mm_s: float | None = None
    """Mean rod speed of the last evaluation [mm/s]; None before the first one, or when
    the env reports no ``reward_speed``."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._speed_sum = 0.0
        self._speed_n = 0

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:  # evaluates now
            self.last_speed_mm_s = None
            self._speed_sum, self._speed_n = 0.0, 0
        return super()._on_step()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]
                              ) -> None:
        super()._log_success_callback(locals_, globals_)
        v = (locals_.get("info") or {}).get("reward_speed")
        if v is None:
            return
        self._speed_sum += float(v)
        self._speed_n += 1
        self.last_speed_mm_s = self._speed_sum / self._speed_n
        # before the EvalCallback dumps the logger: in the evaluation's row
        self.logger.record("eval/speed_mm_s", self.last_speed_mm_s)


class ProgressBar(_progress_callback_base()):
    """tqdm progress bar with frames per second, ETA and the rollout's mean speed; prints
    a line every ~10 % when tqdm is not installed or the output is not a terminal."""

    def __init__(self, total: int, enabled: bool = True):
        super().__init__()
        self.total = int(total)
        self.enabled = enabled
        self.bar = None
        self._t0 = None
        self._start = 0
        self._next_print = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.time()
        self._start = self.num_timesteps
        if not self.enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None and sys.stderr.isatty():
            self.bar = tqdm(total=self.total, initial=self.num_timesteps, unit="step",
                            unit_scale=True, dynamic_ncols=True, smoothing=0.1)
        self._next_print = self.num_timesteps

    last_speed: float | None = None
    """Mean rod speed of the last rollout [mm/s] (set by the speed logger)."""

    def _speed(self) -> str:
        v = self.last_speed
        return "" if v is None else f"rollout speed {v:.2f} mm/s"

    def _on_step(self) -> bool:
        if not self.enabled:
            return True
        n = self.num_timesteps
        if self.bar is not None:
            self.bar.n = min(n, self.total)
            if n % max(1, self.total // 200) < self.training_env.num_envs:
                self.bar.set_postfix_str(self._speed(), refresh=False)
            self.bar.refresh() if n % (self.training_env.num_envs * 16) == 0 else None
        elif n >= self._next_print:
            el = time.time() - self._t0
            fps = (n - self._start) / el if el > 0 else 0.0
            eta = (self.total - n) / fps if fps > 0 else float("nan")
            print(f"  {n:>9d}/{self.total} steps  {fps:7.0f} steps/s  ETA {eta:6.0f} s  "
                  f"{self._speed()}", flush=True)
            self._next_print = n + max(1, self.total // 10)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.n = min(self.num_timesteps, self.total)
            self.bar.close()


def policy_parameters(policy) -> list:
    """The parameters of an SB3 ActorCriticPolicy that act (the policy network, the action
    head and the log std), not the value network's."""
    import torch

    params = list(policy.mlp_extractor.policy_net.parameters())
    params += list(policy.action_net.parameters())
    if isinstance(getattr(policy, "log_std", None), torch.nn.Parameter):
        params.append(policy.log_std)
    return params


class PolicyWarmup(_progress_callback_base()):
    """Freezes the acting parameters (:func:`policy_parameters`) until ``until`` timesteps
    have been collected: the updates before then train the value network only. Frozen
    parameters get no gradient, so Adam leaves them (and their moments) untouched. A run
    resumed past ``until`` starts unfrozen."""

    def __init__(self, until: int):
        super().__init__()
        self.until = int(until)
        self.frozen = False

    def _set(self, frozen: bool) -> None:
        for p in policy_parameters(self.model.policy):
            p.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set(self.model.num_timesteps < self.until)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:  # before this rollout's update
        if self.frozen and self.model.num_timesteps > self.until:
            self._set(False)

    def _on_training_end(self) -> None:
        if self.frozen:
            self._set(False)


def make_callbacks(cfg: TrainConfig, run: Path, eval_env: Any, segment: str, total: int,
                   stage: str = "main") -> Any:
    """The CallbackList of a training segment: rollout speed logger, progress bar up to
    ``total`` timesteps, checkpoints every ``cfg.checkpoint_freq`` timesteps and, with
    ``eval_env``, the periodic evaluation (:class:`SpeedEvalCallback`) logged to eval/
    (eval/<segment>/ when resumed) that saves a best model strictly better than the
    ``stage``'s best so far (a first training stage's best does not count for the
    second)."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    class SpeedLogger(BaseCallback):
        """Logs the mean rod speed along the task direction [mm/s] of each rollout."""

        def __init__(self):
            super().__init__()
            self._sum = 0.0
            self._n = 0

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                v = info.get("reward_speed")
                if v is not None:
                    self._sum += v
                    self._n += 1
            return True

        def _on_rollout_end(self) -> None:
            if self._n:
                self.logger.record("rollout/speed_mm_s", self._sum / self._n)
                bar.last_speed = self._sum / self._n
            self._sum, self._n = 0.0, 0

    class Checkpoint(BaseCallback):
        """Atomic checkpoint (model + VecNormalize statistics) every ``every`` calls."""

        def __init__(self, every: int):
            super().__init__()
            self.every = every

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                save_checkpoint(self.model, run)
            return True

    class SaveBest(BaseCallback):
        """On a new best evaluation: best_model.zip and vecnormalize.pkl, replaced only
        when strictly better than best.json's mean reward."""

        def __init__(self, best: float):
            super().__init__()
            self.best = best

        def _on_step(self) -> bool:
            reward = float(self.parent.best_mean_reward)
            if not reward > self.best:
                return True
            save_best(self.model, run, reward, self.best, stage)
            self.best = reward
            return True

    bar = ProgressBar(total, cfg.progress_bar)
    cbs = [SpeedLogger(), bar]
    if cfg.ppo.policy_warmup > 0:
        cbs.append(PolicyWarmup(cfg.ppo.policy_warmup))
    if cfg.ppo.gamma_by_load is not None:
        from agents.rl.discount import LoadDiscount

        cbs.append(LoadDiscount(cfg.ppo.gamma_by_load, cfg.ppo.gamma_reward_scale))
    step_calls = lambda t: max(1, t // cfg.n_envs)  # noqa: E731 - callbacks count vec steps
    if cfg.checkpoint_freq > 0:
        cbs.append(Checkpoint(step_calls(cfg.checkpoint_freq)))
    if eval_env is not None and cfg.eval.freq > 0:
        best = read_best(run, stage)
        ev = SpeedEvalCallback(
            eval_env, callback_on_new_best=SaveBest(best),
            n_eval_episodes=cfg.eval.n_episodes, eval_freq=step_calls(cfg.eval.freq),
            log_path=str(run / "eval" / segment) if segment else str(run / "eval"),
            best_model_save_path=None, deterministic=cfg.eval.deterministic, verbose=0)
        ev.best_mean_reward = best  # only a strictly better evaluation is a new best
        cbs.append(ev)
    return CallbackList(cbs)
