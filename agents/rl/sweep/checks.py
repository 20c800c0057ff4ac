"""Shared checks of the sweep file: the error type, key and path checks, and the
validated training config of a trial (its base config with the overrides)."""

from __future__ import annotations

import copy
import difflib
from collections.abc import Collection, Iterable
from pathlib import Path
from typing import Any

import yaml

from agents.rl.config import ConfigError, TrainConfig, all_keys, from_dict, read_yaml

__all__ = ["SweepError", "build_config"]


class SweepError(ValueError):
    """A sweep file or sweep directory that cannot be used."""


def _nearest(key: str, candidates: Iterable[str]) -> str:
    m = difflib.get_close_matches(str(key), list(candidates), n=1, cutoff=0.5)
    return f"; did you mean '{m[0]}'?" if m else ""


def _check_keys(data: Any, allowed: Collection[str], where: str) -> None:
    if not isinstance(data, dict):
        raise SweepError(f"{where} must be a mapping, got {data!r}")
    for k in data:
        if k not in allowed:
            if where == "sweep file":
                raise SweepError(f"unknown key '{k}'{_nearest(k, allowed)}")
            full = [f"{where}.{a}" for a in allowed]
            raise SweepError(f"unknown key '{where}.{k}'{_nearest(f'{where}.{k}', full)}")


def _resolve_path(p: Any, sweep_path: Path | None, key: str) -> str:
    """A config path relative to the sweep file (first) or the working directory."""
    if not isinstance(p, str) or not p:
        raise SweepError(f"key '{key}' must be a config file path, got {p!r}")
    cands = [Path(p)] if Path(p).is_absolute() else \
        ([sweep_path.parent / p] if sweep_path else []) + [Path.cwd() / p]
    for c in cands:
        if c.is_file():
            return str(c.resolve())
    raise SweepError(f"key '{key}': config file {p} does not exist (looked in "
                     + ", ".join(str(c.parent) for c in cands) + ")")


def _check_override_key(key: str, where: str) -> None:
    keys = all_keys()
    if key not in keys:
        raise SweepError(f"{where}: unknown override key '{key}'{_nearest(key, keys)}")


def _set_nested(data: dict, key: str, value: Any) -> None:
    node = data
    parts = key.split(".")
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


def _read_yaml(path: Path, what: str) -> dict:
    if not path.is_file():
        raise SweepError(f"{what} {path} does not exist")
    try:
        data = read_yaml(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise SweepError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise SweepError(f"{path}: the top level must be a mapping of keys to values")
    return data


def build_config(config_path: str, overrides: dict[str, Any], where: str = "",
                 data: dict | None = None) -> TrainConfig:
    """The validated training config of a trial: the base file (or its already read
    ``data``) with the overrides."""
    data = copy.deepcopy(data) if data is not None else _read_yaml(Path(config_path),
                                                                    "config file")
    for k, v in overrides.items():
        _set_nested(data, k, v)
    try:
        return from_dict(data, where or f"{config_path} (with the sweep's overrides)")
    except ConfigError as e:
        raise SweepError(str(e)) from None


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "-".join(_fmt(x) for x in v)
    return str(v)


def _check_trial_config(cfg: TrainConfig) -> None:
    if cfg.eval.freq <= 0:
        raise SweepError("key 'eval.freq' must be > 0 in a sweep: trials report their "
                         "periodic evaluations")
