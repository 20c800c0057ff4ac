"""One resolver from a training config to the environment it trains on.

A :class:`~agents.rl.config.TrainConfig`, the path of a YAML training config or a run
directory (its ``config.yaml``) resolve to the same thing: the env keyword arguments, made
of the registration defaults of the config's ``env_id`` (``piezo_env.ENV_IDS``, e.g.
PiezoLegsWaveform-v0's ``action_mode`` and ``episode_duration``), then the config's
``env`` mapping, then any per-call overrides, merged once here, and the validated env
config built from them::

    from agents.rl.resolve import env_config, env_kwargs, train_config

    env_kwargs("runs/quick")                    # dict for make_sb3_vec_env(**kw)
    env_config("configs/ppo_quick.yaml", load=4.0, randomize=False).dt

Every CLI (piezo-train, piezo-eval, the analysis) and the training benchmark use these
functions, so a run is evaluated on exactly the env it was trained on. The module also
holds the small checks of output folders that the CLIs share.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from agents.rl.config import CONFIG_FILE, ConfigError, TrainConfig, load_config

# the env's typed config: imported here only (every other module asks this one)
from piezo_env.config import LOAD_MAX, PiezoLegsConfig

__all__ = ["LOAD_MAX", "PiezoLegsConfig", "Resolved", "config_path", "env_config",
           "env_kwargs", "registration_kwargs", "resolve", "train_config",
           "check_output_dir"]


def registration_kwargs(env_id: str) -> dict:
    """The keyword arguments ``env_id`` is registered with (a copy)."""
    import piezo_env

    if env_id not in piezo_env.ENV_IDS:
        raise ConfigError(f"env_id {env_id!r} is not registered: expected one of "
                          f"{', '.join(piezo_env.ENV_IDS)}")
    return dict(piezo_env.ENV_IDS[env_id]["kwargs"])


def config_path(source) -> Path:
    """The YAML file of ``source``: the file itself or ``<run dir>/config.yaml``."""
    p = Path(source)
    if p.is_dir():
        cp = p / CONFIG_FILE
        if not cp.is_file():
            raise ConfigError(f"{p} is not a training run directory: {cp} does not exist")
        return cp
    return p


def train_config(source, overrides: list[str] | None = None) -> TrainConfig:
    """The validated :class:`TrainConfig` of a TrainConfig, a YAML file or a run directory
    (``overrides``: ``--set`` style ``key=value`` strings, for a path)."""
    if isinstance(source, TrainConfig):
        if overrides:
            from agents.rl.config import apply_overrides, from_dict

            return from_dict(apply_overrides(source.to_dict(), overrides),
                             "<config> (with --set overrides)")
        return source
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(f"source = {source!r} is invalid: it must be a TrainConfig, a YAML "
                        "config path or a run directory")
    return load_config(config_path(source), overrides)


def env_kwargs(source, **overrides: Any) -> dict:
    """Env keyword arguments of ``source`` (TrainConfig, YAML path or run directory): the
    registration defaults of its env_id, then its ``env`` mapping, then ``overrides``
    (``load=None`` drops a fixed load). Validated; ``load_range`` as a tuple."""
    cfg = train_config(source)
    kw = {**registration_kwargs(cfg.env_id), **cfg.env, **overrides}
    if isinstance(kw.get("load_range"), list):
        kw["load_range"] = tuple(kw["load_range"])
    if kw.get("load", 0) is None:
        del kw["load"]
    _build(kw)
    return kw


def env_config(source, **overrides: Any) -> PiezoLegsConfig:
    """The validated env config of ``source`` (see :func:`env_kwargs`)."""
    return _build(env_kwargs(source, **overrides))


def _build(kw: dict) -> PiezoLegsConfig:
    try:
        return PiezoLegsConfig.from_kwargs(**kw)
    except TypeError as e:
        raise TypeError(f"env: {e}") from None


class Resolved:
    """A training config with its env: ``train`` (TrainConfig), ``env_kwargs`` (dict)
    and ``env`` (PiezoLegsConfig)."""

    def __init__(self, train: TrainConfig, kwargs: dict):
        self.train = train
        self.env_kwargs = kwargs
        self.env = _build(kwargs)

    def __eq__(self, other) -> bool:
        return isinstance(other, Resolved) and (self.train, self.env_kwargs) == (
            other.train, other.env_kwargs)

    def __repr__(self) -> str:
        return f"Resolved(env_id={self.train.env_id!r}, env_kwargs={self.env_kwargs!r})"


def resolve(source, overrides: list[str] | None = None, **env_overrides: Any) -> Resolved:
    """TrainConfig, YAML path or run directory -> :class:`Resolved`."""
    cfg = train_config(source, overrides)
    return Resolved(cfg, env_kwargs(cfg, **env_overrides))


# --------------------------------------------------------------------------- output folders


def check_output_dir(path, what: str = "--out") -> Path:
    """Raise ConfigError unless ``path`` is, or can be created as, a writable folder: no
    part of it is a regular file and its nearest existing folder is writable."""
    p = Path(path)
    probe = p
    while not probe.exists():
        if probe.is_symlink():  # a dangling link
            raise ConfigError(f"{what} {p}: {probe} is a broken symbolic link")
        parent = probe.parent
        if parent == probe:
            break
        probe = parent
    if probe.exists() and not probe.is_dir():
        if probe == p:
            raise ConfigError(f"{what} {p} is a file, not a folder")
        raise ConfigError(f"{what} {p}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        where = "" if probe == p else f" ({probe} is read-only)"
        raise ConfigError(f"{what} {p} is not writable{where}: choose a writable folder")
    return p
