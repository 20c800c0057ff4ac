"""A first training stage on other settings (``start`` in a training config).

A curriculum of two stages in one run directory: the first ``start.timesteps`` steps train
on the config with the ``start.set`` overrides applied, then the run continues to
``total_timesteps`` on the config's own settings. The second stage is a resume of the
first (:func:`agents.rl.train.train` with ``resume=True``): the model, its optimiser
state and the VecNormalize statistics carry over, the step count and the learning-rate
and clip schedules run over the whole run, and the second stage's envs draw new episodes
(seed + 1000, as every resumed segment does). So a run with ``start`` is, bit for bit, the
two commands ``piezo-train --config C --set K=V ... --set total_timesteps=T`` and
``piezo-train --resume DIR`` with C's own settings.

The run directory records the whole config (``start`` included) from the first step on,
so ``piezo-train --resume DIR`` of a run stopped in either stage continues where it
stopped. Each stage keeps its own best model: an evaluation of the first stage (on its own
load range, say) is not comparable with the second's, so the first evaluation of the
second stage replaces the first stage's best model, and only the second stage's best is
left at the end (best/best.json marks the stage of its best).

Example, the lowering experiment of docs/sweeps.md ("Lowering: a first stage on the light
loads") on top of ``configs/ppo_lower.yaml``: the lowering drive first learns the light
loads alone, where every seed finds the faster of its two 0 N cycles, and then all loads::

    total_timesteps: 18000000
    start:
      timesteps: 6000000
      set: {env.load_range: [0.0, 1.0], ppo.gamma_by_load: [[0.0, 0.99]],
            ppo.lr_schedule: constant, ppo.learning_rate: 1.5e-4}
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["FIXED_IN_STAGE", "derived_config", "stage_config", "train_staged"]

FIXED_IN_STAGE = ("seed", "total_timesteps", "env_id", "start")
"""Keys (and key prefixes) that ``start.set`` cannot change, besides those a resume
cannot change (``agents.rl.config.FIXED_ON_RESUME``)."""


def stage_config(cfg, where: str = "<config>"):
    """The first stage's config of ``cfg`` (its ``start.set`` applied, ``total_timesteps``
    = ``start.timesteps``, no start of its own), or None when ``cfg`` has no first stage.
    ConfigError naming ``start.*`` for a first stage that cannot be run."""
    from agents.rl.config import FIXED_ON_RESUME, ConfigError

    st = cfg.start
    if st.timesteps == 0 and not st.set:
        return None
    if not 0 < st.timesteps < cfg.total_timesteps:
        raise ConfigError(f"{where}: key 'start.timesteps' = {st.timesteps!r} is out of "
                          f"range: it must be an integer in [1, total_timesteps = "
                          f"{cfg.total_timesteps}) when start.set is given (0: no first "
                          "stage)")
    if not st.set:
        raise ConfigError(f"{where}: key 'start.set' is empty: a first stage needs at least "
                          "one setting to change (or start.timesteps: 0 for none)")
    return derived_config(cfg, "start", st.set, st.timesteps,
                          (*FIXED_IN_STAGE, *FIXED_ON_RESUME), "in the first stage", where)


def derived_config(cfg, section: str, settings: dict, timesteps: int, fixed: Sequence[str],
                   what: str, where: str = "<config>"):
    """``cfg`` with ``settings`` (``<section>.set``: dotted keys or nested section mappings)
    applied, ``total_timesteps`` = ``timesteps`` and neither a first stage nor a low-load
    policy of its own: the config of a first stage or of a low-load policy. ConfigError
    naming ``<section>.set.<key>`` for a key among ``fixed`` (or below one of them), and
    whatever :func:`agents.rl.config.from_dict` refuses in the result."""
    from agents.rl.config import ConfigError, from_dict, set_dotted

    flat = _dotted(settings)
    for k in flat:
        hit = [f for f in fixed if k == f or k.startswith(f + ".")]
        if hit:
            raise ConfigError(f"{where}: key '{section}.set.{k}' cannot be changed {what} "
                              f"({hit[0]} is the same for both); it must be none of "
                              + ", ".join(fixed))
    data = cfg.to_dict()
    data["start"] = {}
    data["low_load"] = {}
    for key, value in flat.items():
        set_dotted(data, key, value)
    data["total_timesteps"] = timesteps
    return from_dict(data, f"{where}: {section}.set")


SECTIONS = ("env", "ppo", "policy", "normalize", "eval", "residual")
"""Top-level keys whose mapping ``start.set`` may also give nested ({ppo: {gamma: 0.99}}
for ppo.gamma, as ``--set start.set.ppo.gamma=0.99`` writes it)."""


def _dotted(settings: dict) -> dict:
    """``start.set`` with nested section mappings flattened to dotted keys."""
    out = {}
    for key, value in settings.items():
        k = str(key)
        if k in SECTIONS and isinstance(value, dict):
            out.update({f"{k}.{sub}": v for sub, v in value.items()})
        else:
            out[k] = value
    return out


def _check_spaces(first, cfg, key: str = "start.set", what: str = "the first stage's"
                  ) -> None:
    """ConfigError (before any training) when ``first``'s env (the first stage's, or the
    low-load policy's) and the config's differ in their observation or action space: the
    second stage could not load the first's model, the load could not pick a policy."""
    from agents.rl.build import make_vec_env
    from agents.rl.config import ConfigError

    a, b = (make_vec_env(c, 1, c.seed) for c in (first, cfg))
    try:
        for name in ("observation_space", "action_space"):
            if getattr(a, name) != getattr(b, name):
                raise ConfigError(f"{key}: {what} env has the {name} "
                                  f"{getattr(a, name)}, the config's {getattr(b, name)}; both "
                                  "must have the same spaces")
    finally:
        a.close()
        b.close()


def train_staged(cfg, run: Path, resume: bool = False, log: Callable[..., Any] = print,
                 extra_callbacks: Sequence[Any] = (),
                 low_load_callbacks: Sequence[Any] = ()) -> dict:
    """Train (or continue) ``run`` as :func:`agents.rl.train.train` does, through the
    first stage of ``cfg.start`` when it has one, then its low-load policy
    (:mod:`agents.rl.low_load`) when it has one; returns the run's own final summary.
    ``extra_callbacks`` go to the run's own training (a sweep's evaluation reports are
    the run's, not its low-load policy's), ``low_load_callbacks`` to the low-load
    policy's."""
    from agents.rl.checkpoints import (
        latest_checkpoint,
        read_run_config,
        read_summary,
        summary_complete,
    )
    from agents.rl.low_load import low_load_config, train_low_load
    from agents.rl.train import check_resume_changes, train

    first = stage_config(cfg)
    low = low_load_config(cfg)
    if low is not None:
        _check_spaces(low, cfg, "low_load.set", "the low-load policy's")
    done = read_summary(Path(run)) if resume and low is not None else None
    if summary_complete(done, cfg.total_timesteps):
        check_resume_changes(read_run_config(Path(run)), cfg)
        log(f"the run's own policy is trained ({done['num_timesteps']} timesteps)")
        summary = done
    elif first is None:
        summary = train(cfg, run, resume=resume, log=log, extra_callbacks=extra_callbacks)
    else:
        _check_spaces(first, cfg)
        newest = latest_checkpoint(Path(run), cfg.normalize.obs or cfg.normalize.reward) \
            if resume else None
        if newest is None or newest[2] < cfg.start.timesteps:
            log(f"first stage: {cfg.start.timesteps} timesteps with "
                + ", ".join(f"{k}={v!r}" for k, v in _dotted(cfg.start.set).items()))
            train(first, run, resume=resume, log=log, extra_callbacks=extra_callbacks,
                  stage="start", record=cfg)
            log(f"second stage: the config's own settings up to {cfg.total_timesteps} "
                "timesteps")
        summary = train(cfg, run, resume=True, log=log, extra_callbacks=extra_callbacks,
                        stage="main")
    if low is not None:
        train_low_load(cfg, run, log=log, extra_callbacks=low_load_callbacks)
    return summary
