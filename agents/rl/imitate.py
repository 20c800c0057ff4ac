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
from typing import Any

import numpy as np

from agents.rl.config import RESIDUAL_TASKS, TrainConfig

__all__ = ["imitate", "imitation_controller", "rollouts", "fit_mean_action"]


def imitation_controller(cfg: TrainConfig):
    """The config's baseline controller (unbound), or None for ``imitate.baseline: none``."""
    from agents.closedloop.residual import baseline_controller

    im = cfg.imitate
    if im.baseline == "none":
        return None
    return baseline_controller(RESIDUAL_TASKS[cfg.env_id], im.gains)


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


def fit_mean_action(policy: Any, obs: np.ndarray, actions: np.ndarray, epochs: int,
                    batch_size: int, learning_rate: float,
                    log: Callable[..., Any] = print) -> list[float]:
    """Fit an SB3 actor-critic ``policy``'s mean action (its features extractor, actor
    layers and action layer; not the value network, not the log std) to ``actions`` on the
    (normalised) ``obs`` by mean squared error with Adam. Returns the mean loss of each
    epoch."""
    import torch

    p = policy
    params = [*p.pi_features_extractor.parameters(), *p.mlp_extractor.policy_net.parameters(),
              *p.action_net.parameters()]
    opt = torch.optim.Adam(params, lr=learning_rate)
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
            latent = p.mlp_extractor.forward_actor(
                p.extract_features(x[b], p.pi_features_extractor))
            loss = ((p.action_net(latent) - y[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
        losses.append(total / n)
        log(f"imitate: epoch {ep + 1}/{epochs}, mean squared error {losses[-1]:.5f}")
    p.set_training_mode(False)
    return losses


def imitate(model: Any, venv: Any, cfg: TrainConfig,
            log: Callable[..., Any] = print) -> dict | None:
    """Behaviour cloning of the config's baseline into ``model``'s policy on ``venv`` (the
    training VecNormalize), as ``cfg.imitate`` says; None when it names no baseline.
    Returns what imitation.json records: samples, loss per epoch, seconds."""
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
    return {"baseline": im.baseline, "samples": int(len(raw)),
            "loss_first_epoch": losses[0], "loss_last_epoch": losses[-1],
            "losses": losses, "rollout_s": t_roll, "fit_s": time.time() - t0 - t_roll}
