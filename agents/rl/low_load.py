"""A second policy for the low loads (``low_load`` in a training config): a load-scheduled
drive.

The engineered drives piezo-eval compares against are tuned at every load. A run with
``low_load: {below: B, timesteps: T, set: {...}}`` is two policies in the same way: the
run's own, trained first on its config, and a low-load policy trained after it, in the
run's ``low_load/`` directory (an ordinary run directory: config.yaml, checkpoints, best
model, evaluations), for T steps on the config with the ``set`` overrides applied. The
drive hands every load below B newtons to the low-load policy; the task's load L0,
constant through an episode and observed by both policies, picks which one acts
(:func:`agents.evaluation.policy.policy_for`).

``piezo-train --resume RUN`` continues whichever of the two is unfinished; a resume that
adds a ``low_load`` section to a finished run trains only the low-load policy. The run's
config.yaml records the section, so piezo-eval and the sweeps find the second policy.

Example, the shipped lowering drive (``configs/ppo_lower.yaml``): its own policy trains on
0-7 N; on 0-1 N alone, at gamma 0.99 and a constant learning rate, a second policy finds
the faster of the two 0 N cycles that the first misses, and drives the loads below
0.125 N, where the two policies cross::

    low_load:
      below: 0.125
      timesteps: 6000000
      set: {env.load_range: [0.0, 1.0], ppo.gamma_by_load: [[0.0, 0.99]],
            ppo.lr_schedule: constant, ppo.learning_rate: 1.5e-4}
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["FIXED_IN_LOW_LOAD", "LOW_LOAD_DIR", "low_load_config", "low_load_trained",
           "train_low_load"]

LOW_LOAD_DIR = "low_load"
"""The low-load policy's run directory inside the run."""

FIXED_IN_LOW_LOAD = ("seed", "total_timesteps", "env_id", "start", "low_load",
                     "env.observe_load")
"""Keys (and key prefixes) that ``low_load.set`` cannot change: both policies see the same
observation, the load included, so that the load can pick between them."""


def low_load_config(cfg, where: str = "<config>"):
    """The low-load policy's config of ``cfg`` (``low_load.set`` applied, ``total_timesteps``
    = ``low_load.timesteps``, no ``start`` or ``low_load`` of its own), or None when ``cfg``
    has none. ConfigError naming ``low_load.*`` for one that cannot be trained or used."""
    from agents.rl import resolve
    from agents.rl.config import ConfigError
    from agents.rl.start_stage import derived_config

    lo = cfg.low_load
    if lo.below == 0 and lo.timesteps == 0 and not lo.set:
        return None
    ec = resolve.env_config(cfg)
    if ec.task != "speed":
        raise ConfigError(f"{where}: key 'low_load' is for the top-speed envs (PiezoLegs-v0, "
                          f"PiezoLegsWaveform-v0), not {cfg.env_id}")
    if not ec.observe_load:
        raise ConfigError(f"{where}: key 'low_load' needs env.observe_load: true (the load "
                          "picks the policy, so both must observe it)")
    high = float(ec.load_range[1])
    if not 0.0 < lo.below <= high:
        raise ConfigError(f"{where}: key 'low_load.below' = {lo.below!r} is out of range: it "
                          f"must be in (0, {high:g}] N (the upper end of env.load_range)")
    if lo.timesteps < 1:
        raise ConfigError(f"{where}: key 'low_load.timesteps' = {lo.timesteps!r} is out of "
                          "range: the low-load policy needs at least 1 step of training")
    low = derived_config(cfg, "low_load", lo.set, lo.timesteps, FIXED_IN_LOW_LOAD,
                         "for the low-load policy", where)
    lr = resolve.env_config(low).load_range
    if not float(lr[0]) < lo.below:
        raise ConfigError(f"{where}: key 'low_load.set': the low-load policy's env.load_range "
                          f"{list(lr)} has no load below low_load.below = {lo.below:g} N, "
                          "the loads it is to drive")
    return low


def low_load_trained(run: Path, cfg) -> bool:
    """Whether ``run``'s low-load policy (if its config has one) trained all its steps."""
    from agents.rl.checkpoints import read_summary, summary_complete

    low = low_load_config(cfg)
    return low is None or summary_complete(read_summary(Path(run) / LOW_LOAD_DIR),
                                           low.total_timesteps)


def train_low_load(cfg, run: Path, log: Callable[..., Any] = print,
                   extra_callbacks: Sequence[Any] = ()) -> dict | None:
    """Train (or continue) the low-load policy of ``run`` in ``run/low_load/``, after the
    run's own training; records the whole config in ``run/config.yaml`` first. Returns
    its summary, or None when ``cfg`` has no low-load policy."""
    from agents.rl.checkpoints import (
        CONFIG_FILE,
        atomic_write,
        latest_checkpoint,
        read_summary,
        text_writer,
    )
    from agents.rl.config import config_text
    from agents.rl.train import train

    low = low_load_config(cfg)
    if low is None:
        return None
    run = Path(run)
    sub = run / LOW_LOAD_DIR
    atomic_write(run / CONFIG_FILE, text_writer(config_text(cfg)))
    if low_load_trained(run, cfg):
        log(f"low-load policy: already trained ({sub})")
        return read_summary(sub)
    resume = latest_checkpoint(sub, low.normalize.obs or low.normalize.reward) is not None
    log(f"low-load policy (loads below {cfg.low_load.below:g} N): {low.total_timesteps} "
        f"timesteps -> {sub}")
    summary = train(low, sub, resume=resume, log=log, extra_callbacks=extra_callbacks)
    log(f"low-load policy: done, {summary.get('num_timesteps')} timesteps -> {sub}")
    return summary
