"""Behaviour cloning before PPO (``imitate`` in a training config).

A fresh run with ``imitate.baseline: pmd`` first rolls the task's tuned PMD loop out on
the training envs and fits the policy's mean action to the loop's actions, then PPO
trains from that policy (Ross and Bagnell's plain behaviour cloning, the first step of
most demonstration-started RL). The loop reads the raw observations below VecNormalize,
the policy the normalised ones, with the statistics the rollouts leave, which PPO then
continues from. The value network and the log std are left as built: ``ppo.policy_warmup``
fits the critic to the cloned policy before PPO moves it, ``policy.log_std_init`` sets
how far PPO explores around it.

Only the baseline acts during the rollouts. Letting the cloned policy act and relabelling
its states with the loop (DAgger) was tried on the position task and did worse
(docs/closedloop.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.config import RESIDUAL_TASKS, TrainConfig

__all__ = ["clone_term", "fit_mean_action", "imitate", "imitation_controller", "load_rollouts",
           "rollouts", "save_rollouts"]


def imitation_controller(cfg: TrainConfig):
    """The config's baseline controller (unbound), or None for ``imitate.baseline: none``."""
    from agents.closedloop.baselines import make

    im = cfg.imitate
    if im.baseline == "none":
        return None
    return make(RESIDUAL_TASKS[cfg.env_id], im.baseline, im.gains)


def rollouts(venv: Any, controller: Any, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``steps`` steps of every sub-env of ``venv`` (a VecNormalize, whose statistics the
    steps update) with ``controller``'s actions on the raw observations; the controller's
    state restarts for each finished sub-env. Returns the raw observations (steps x N, D)
    and the actions (steps x N, A), float32."""
    controller.bind(venv.venv)
    venv.reset()
    xs, ys = [], []
    for _ in range(steps):
        raw = venv.get_original_obs()
        a = controller.act(raw).astype(np.float32)
        xs.append(np.asarray(raw, np.float32))
        ys.append(a)
        _, _, done, _ = venv.step(a)
        if np.any(done):
            controller.reset(idx=np.asarray(done, bool))
    return np.concatenate(xs), np.concatenate(ys)


def _actor_parameters(p: Any) -> list:
    """The parameters of an SB3 actor-critic policy's mean action: its features extractor,
    actor layers and action layer (not the value network, not the log std)."""
    return [*p.pi_features_extractor.parameters(), *p.mlp_extractor.policy_net.parameters(),
            *p.action_net.parameters()]


def _cloning_loss(p: Any, x, y):
    """Mean squared error of the policy's mean action on (normalised) observations x."""
    return ((p.get_distribution(x).distribution.mean - y) ** 2).mean()


def fit_mean_action(policy: Any, obs: np.ndarray, actions: np.ndarray, epochs: int,
                    batch_size: int, learning_rate: float,
                    log: Callable[..., Any] = print) -> list[float]:
    """Fit an SB3 actor-critic ``policy``'s mean action to ``actions`` on the (normalised)
    ``obs`` by mean squared error with Adam. Returns the mean loss of each epoch."""
    import torch

    p = policy
    opt = torch.optim.Adam(_actor_parameters(p), lr=learning_rate)
    x = torch.as_tensor(obs, dtype=torch.float32, device=p.device)
    y = torch.as_tensor(actions, dtype=torch.float32, device=p.device)
    n = len(x)
    losses = []
    p.set_training_mode(True)
    for ep in range(epochs):
        perm = torch.randperm(n, device=p.device)
        total = 0.0
        for i in range(0, n, batch_size):
            b = perm[i:i + batch_size]
            loss = _cloning_loss(p, x[b], y[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
        losses.append(total / n)
        log(f"imitate: epoch {ep + 1}/{epochs}, mean squared error {losses[-1]:.5f}")
    p.set_training_mode(False)
    return losses


def save_rollouts(path, raw: np.ndarray, actions: np.ndarray) -> None:
    """The rollouts as an npz (atomic), for a resumed run to keep cloning from."""
    from agents.rl.checkpoints import atomic_write

    atomic_write(Path(path), lambda f: np.savez_compressed(f, obs=raw, actions=actions))


def load_rollouts(path) -> tuple[np.ndarray, np.ndarray]:
    """The rollouts :func:`save_rollouts` wrote (raw observations, actions)."""
    with np.load(Path(path)) as z:
        return z["obs"], z["actions"]


def clone_term(cfg: TrainConfig, raw: np.ndarray, actions: np.ndarray) -> Any:
    """The SB3 callback of ``imitate.keep_batches``: after each PPO update (at the start of
    the next rollout) k minibatches of ``ppo.batch_size`` rollout samples, drawn with the
    run's seed and normalised with the current VecNormalize statistics, each one Adam step
    of the cloning loss, k = round(keep_batches x (1 - timesteps / total_timesteps)); none
    while ``ppo.policy_warmup`` holds the policy. The loss and k go to the log
    (imitate/keep_loss, imitate/keep_batches). Keeping the loop's behaviour in the loss
    is the demonstration-augmented policy gradient's idea (Rajeswaran et al. 2018)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    im, total, warmup = cfg.imitate, cfg.total_timesteps, cfg.ppo.policy_warmup
    batch = cfg.ppo.batch_size

    class CloneTerm(BaseCallback):
        def __init__(self):
            super().__init__()
            self.rng = np.random.default_rng(cfg.seed)
            self.opt = None
            self.updates_seen = None

        def _on_rollout_start(self) -> None:
            m = self.model
            seen, self.updates_seen = self.updates_seen, m._n_updates
            if seen is None or seen == m._n_updates or m.num_timesteps < warmup:
                return  # no PPO update since the last rollout (or the policy is held)
            k = int(round(im.keep_batches * max(0.0, 1.0 - m.num_timesteps / total)))
            p, vn = m.policy, m.get_vec_normalize_env()
            if self.opt is None:
                self.opt = torch.optim.Adam(_actor_parameters(p), lr=im.keep_learning_rate)
            loss = None
            p.set_training_mode(True)
            for _ in range(k):
                idx = self.rng.integers(0, len(raw), batch)
                obs = raw[idx] if vn is None or not vn.norm_obs else vn.normalize_obs(raw[idx])
                loss = _cloning_loss(p, torch.as_tensor(obs, dtype=torch.float32,
                                                        device=p.device),
                                     torch.as_tensor(actions[idx], device=p.device))
                self.opt.zero_grad()
                loss.backward()
                self.opt.step()
            p.set_training_mode(False)
            self.logger.record("imitate/keep_batches", k)
            if loss is not None:
                self.logger.record("imitate/keep_loss", loss.item())

        def _on_step(self) -> bool:
            return True

    return CloneTerm()


def imitate(model: Any, venv: Any, cfg: TrainConfig, log: Callable[..., Any] = print
            ) -> tuple[dict, tuple[np.ndarray, np.ndarray]] | None:
    """Behaviour cloning of the config's baseline into ``model``'s policy on ``venv`` (the
    training VecNormalize), as ``cfg.imitate`` says; None when it names no baseline.
    Returns what imitation.json records (samples, loss per epoch, seconds) and the
    rollouts (raw observations, actions)."""
    controller = imitation_controller(cfg)
    if controller is None:
        return None
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(venv, VecNormalize):
        raise ValueError("imitate needs the training env under VecNormalize "
                         "(normalize.obs or normalize.reward)")
    im = cfg.imitate
    steps = im.timesteps // venv.num_envs
    t0 = time.time()
    log(f"imitate: {steps} steps of the {im.baseline} loop on {venv.num_envs} envs")
    raw, actions = rollouts(venv, controller, steps)
    t_roll = time.time() - t0
    obs = venv.normalize_obs(raw) if venv.norm_obs else raw
    losses = fit_mean_action(model.policy, obs, actions, im.epochs, im.batch_size,
                             im.learning_rate, log)
    record = {"baseline": im.baseline, "samples": int(len(raw)),
              "loss_first_epoch": losses[0], "loss_last_epoch": losses[-1],
              "losses": losses, "rollout_s": t_roll, "fit_s": time.time() - t0 - t_roll}
    return record, (raw, actions)
