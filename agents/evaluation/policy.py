"""The trained policies piezo-eval runs: a run directory's model and VecNormalize files
(:class:`PolicyRun`, :func:`resolve_run`; with its low-load policy, :func:`policy_for`
picks the one that drives a load), deterministic fixed-load episodes with their
metrics and exported drive cycle (:func:`rollout_policy`), and the driver voltages the
env applied for a sequence of actions (:func:`applied_voltages`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import export
from agents.rl import resolve
from agents.rl.checkpoints import (
    latest_checkpoint,
    load_vecnormalize,
    read_run_config,
    stats_path,
)
from agents.rl.config import TrainConfig

__all__ = [
    "POLICY_INFO_KEYS",
    "EvalError",
    "PolicyRun",
    "applied_voltages",
    "deterministic_rows",
    "policy_for",
    "resolve_run",
    "rollout_policy",
]

POLICY_INFO_KEYS = ("rod_speed_mps", "electrical_power_w", "time_s")
"""The env info keys a policy rollout records."""


class EvalError(RuntimeError):
    """An evaluation that cannot run (a missing run or model, a bad option)."""


@dataclass
class PolicyRun:
    """A trained run to evaluate."""

    name: str
    run: Path
    cfg: TrainConfig
    model_path: Path
    norm_path: Path | None
    model: object = None
    env_config: object = None
    extra: dict = field(default_factory=dict)
    low_load: PolicyRun | None = None
    """The run's low-load policy (its low_load/ run), which drives the loads below
    ``low_load_below``; None: the run's own policy drives every load."""
    low_load_below: float = 0.0
    """[N]; see ``low_load``."""


def policy_for(pr: PolicyRun, load: float) -> PolicyRun:
    """The policy of ``pr`` that drives ``load`` [N] (its low-load policy below
    ``low_load_below``), its model loaded."""
    from agents.rl.checkpoints import load_model

    if pr.low_load is not None and load < pr.low_load_below:
        pr = pr.low_load
    if pr.model is None:
        pr.model = load_model(pr.model_path, device="cpu")
    return pr


def resolve_run(run: str | Path, which: str | None = None, name: str = "ppo") -> PolicyRun:
    """The model and VecNormalize files of a run directory (``which``: best, final,
    latest or a model .zip; None: the model the run's config names, ``eval.model``), and
    of its low-load policy when the run has one (the same choice; when ``which`` is a
    file or None, the one its own config names)."""
    from agents.rl.low_load import LOW_LOAD_DIR, low_load_config

    pr = _resolve_one(run, which, name)
    if low_load_config(pr.cfg) is not None:
        sub = pr.run / LOW_LOAD_DIR
        if not (sub / "config.yaml").is_file():
            raise EvalError(f"{pr.run}: its low-load policy (loads below "
                            f"{pr.cfg.low_load.below:g} N) is not trained yet ({sub} holds "
                            f"no run); train it with: piezo-train --resume {pr.run}")
        pr.low_load = _resolve_one(sub, which if which in ("best", "final", "latest")
                                   else None, name)
        pr.low_load_below = float(pr.cfg.low_load.below)
    return pr


def _resolve_one(run: str | Path, which: str, name: str) -> PolicyRun:
    run = Path(run)
    if not run.is_dir():
        raise EvalError(f"{run} is not a training run directory (no such folder)")
    cfg = read_run_config(run)
    if which is None:
        which = cfg.eval.model
    if which not in ("best", "final", "latest"):
        p = Path(which)
        if not p.is_file():
            raise EvalError(f"--model {which}: no such model file (expected best, final, "
                            "latest or the path of a model .zip)")
        norm = stats_path(p)  # a checkpoint's, the final model's or vecnormalize.pkl
        return PolicyRun(name, run, cfg, p, norm if norm.exists() else None)
    cands = []
    if which == "best":
        cands.append((run / "best" / "best_model.zip", run / "best" / "vecnormalize.pkl"))
    if which in ("best", "final"):
        cands.append((run / "final_model.zip", run / "final_vecnormalize.pkl"))
    for m, n in cands:
        if m.exists():
            return PolicyRun(name, run, cfg, m, n if n.exists() else None)
    last = latest_checkpoint(run)
    if last is None:
        raise EvalError(f"{run} holds no model: no best/best_model.zip, final_model.zip or "
                        "checkpoint")
    return PolicyRun(name, run, cfg, last[0], last[1])


def deterministic_rows(model) -> Callable[[np.ndarray], np.ndarray]:
    """obs (N, D) float32 -> the model's deterministic actions (N, A), each row through its
    own forward pass: ``model.predict(obs[i:i + 1], deterministic=True)`` row by row, bit
    for bit. For an SB3 actor-critic policy with a Box action space (PPO's) it calls the
    policy's layers directly, without predict's per-call checks and conversions (about
    3 x faster per row); any other model goes through predict."""
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy

    pol = getattr(model, "policy", None)
    fast = (isinstance(pol, ActorCriticPolicy) and isinstance(pol.action_space, spaces.Box)
            and isinstance(pol.action_dist, DiagGaussianDistribution)
            and not pol.squash_output and isinstance(pol.observation_space, spaces.Box)
            and not pol.normalize_images)
    if not fast:
        return lambda o: np.concatenate([model.predict(o[i:i + 1], deterministic=True)[0]
                                         for i in range(o.shape[0])])
    low, high = pol.action_space.low, pol.action_space.high

    def rows(o: np.ndarray) -> np.ndarray:
        pol.set_training_mode(False)
        x = torch.as_tensor(np.asarray(o, np.float32), device=pol.device)
        with torch.no_grad():
            # get_distribution's path: the actor's features, its latent, the mean action
            out = [pol.action_net(pol.mlp_extractor.forward_actor(BasePolicy.extract_features(
                pol, x[i:i + 1], pol.pi_features_extractor))) for i in range(x.shape[0])]
        a = torch.cat(out).cpu().numpy().reshape((-1, *pol.action_space.shape))
        return np.clip(a, low, high)

    return rows


def applied_voltages(config: Any, actions: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The driver's output at every physics step of an episode, rebuilt from the actions
    by the config's driver (:mod:`piezo_env.physics.driver`), as the env plays them.
    Returns (t (S+1,), volts (S+1, 4), dt (S,))."""
    c = config
    if c.action_mode not in ("channels", "waveform"):
        raise EvalError(f"action_mode {c.action_mode!r} is not supported by the evaluation")
    player = c.player()
    a = np.clip(np.asarray(actions, float), -1.0, 1.0)
    u = np.zeros((1, 4))
    vs, dts = [u[0].copy()], []
    for ak in a:  # one env step at a time, as the env plays them
        if c.action_mode == "waveform":
            volts, level, _ = player.play(ak[None], u)
            dts += [float(player.step_durations[level[0]])] * player.steps_per_cycle
        else:
            volts, _, _ = player.play(ak[None], u)
            dts += [c.dt] * player.substeps
        vs += list(volts[1:, 0])
        u = volts[-1]
    dts = np.array(dts)
    return np.concatenate([[0.0], np.cumsum(dts)]), np.array(vs), dts


def rollout_policy(pr: PolicyRun, load: float, n_seeds: int, seed: int = 12345) -> dict:
    """One deterministic episode per seed at a fixed load, driven by the run's policy for
    that load (:func:`policy_for`). Returns per-seed metrics and the applied voltages of
    seed 0."""
    from piezo_env.sb3 import make_sb3_vec_env

    pr = policy_for(pr, load)

    kw = resolve.env_kwargs(pr.cfg, load=float(load), randomize=False)
    venv = make_sb3_vec_env(n_seeds, seed=seed, info_keys=POLICY_INFO_KEYS, **kw)
    env = venv
    if pr.norm_path is not None:
        env = load_vecnormalize(pr.norm_path, venv)
        env.training = False
        env.norm_reward = False
    elif pr.cfg.normalize.obs:
        raise EvalError(f"{pr.model_path}: the VecNormalize statistics the policy needs are "
                        "missing")
    config = venv.config
    obs = env.reset()
    n = n_seeds
    alive = np.ones(n, bool)
    acts = [[] for _ in range(n)]
    recs = [[] for _ in range(n)]  # (t_end, v, p)
    while alive.any():
        action, _ = pr.model.predict(obs, deterministic=True)
        obs, _, dones, infos = env.step(action)
        for i in np.flatnonzero(alive):
            acts[i].append(np.clip(action[i], -1, 1))
            inf = infos[i]
            recs[i].append((inf["time_s"], inf["rod_speed_mps"], inf["electrical_power_w"]))
            if dones[i]:
                alive[i] = False
    sign = 1.0 if config.direction == "lift" else -1.0
    speeds, powers, slews = [], [], []
    for i in range(n):
        r = np.array(recs[i])
        t_end = r[:, 0]
        t_start = np.concatenate([[0.0], t_end[:-1]])
        w = t_start >= 0.5 * t_end[-1] - 1e-12
        d = t_end[w] - t_start[w]
        speeds.append(sign * (r[w, 1] * d).sum() / d.sum() * 1e3)
        powers.append((r[w, 2] * d).sum() / d.sum())
        tt, vv, dts = applied_voltages(config, np.array(acts[i]))
        ws = tt[:-1] >= 0.5 * tt[-1] - 1e-12
        slew = np.abs(np.diff(vv, axis=0)).max(axis=1) / dts
        slews.append(float(slew[ws].max() / config.slew_rate))
        if i == 0:
            first = (tt, vv, dts, np.array(acts[0]))
    venv.close()
    tt, vv, dts, a0 = first
    if config.action_mode == "waveform":
        cands = [export.cycle_from_waveform(config, load, tt, vv, dts, a0)]
    else:
        k = config.substeps
        cands = export.channel_cycle_candidates(config, load, tt[::k], vv[::k])
    cyc, cand_speeds = export.select_cycle(cands, float(speeds[0]), config.motor_params,
                                           config.episode_duration, config.slew_rate,
                                           config.friction)
    return {"speeds": np.array(speeds), "powers": np.array(powers),
            "current_limit_use": float(np.max(slews)), "cycle": cyc, "config": config,
            "candidate_speeds": cand_speeds}
