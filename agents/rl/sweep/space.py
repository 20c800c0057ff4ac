"""The swept values of a sweep file: the grid (every combination of the listed values is
one trial, named after them) and the search space (a distribution per config key, drawn
by Optuna), checked by building the configs they can produce."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.rl.sweep.checks import (
    SweepError,
    _check_keys,
    _check_override_key,
    _check_trial_config,
    _fmt,
    _resolve_path,
    build_config,
)

if TYPE_CHECKING:
    from agents.rl.sweep.spec import Sweep

__all__ = ["DISTRIBUTIONS", "METRICS", "SEARCH_KEYS", "trial_name"]

SEARCH_KEYS = ("space", "num_samples", "metric", "mode", "seed")
DISTRIBUTIONS = {"uniform": ("low", "high"), "loguniform": ("low", "high"),
                 "randint": ("low", "high"), "choice": ("values",)}
METRICS = ("best_eval_speed_mm_s", "eval_speed_mm_s", "best_eval_reward", "eval_reward")
"""Metrics a search can optimise (every trial reports them at every evaluation)."""


def trial_name(index: int, params: dict[str, Any]) -> str:
    """The trial's name (its run directory): its index and swept values, file-name safe."""
    parts = [f"{index:03d}"]
    for k, v in params.items():
        parts.append(_fmt(v) if k == "config" else f"{k.rsplit('.', 1)[-1]}{_fmt(v)}")
    return re.sub(r"[^A-Za-z0-9_.+=-]", "", "_".join(parts))[:120]


def _number(v: Any, key: str, integer: bool = False) -> int | float:
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            pass
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SweepError(f"search.space.{key}: expected a number, got {v!r}")
    if integer:
        if float(v) != int(v):
            raise SweepError(f"search.space.{key}: randint bounds must be integers, got {v!r}")
        return int(v)
    return float(v)


def _check_distribution(key: str, dist: Any, probe: Callable[[list], None]) -> dict:
    """A checked distribution {type, ...}; ``probe(values)`` builds configs from values
    the distribution can draw, so that type errors surface here."""
    where = f"search.space.{key}"
    if not isinstance(dist, dict) or "type" not in dist:
        raise SweepError(f"{where}: expected a distribution {{type: uniform|loguniform|"
                         f"choice|randint, ...}}, got {dist!r}")
    kind = dist["type"]
    if kind not in DISTRIBUTIONS:
        raise SweepError(f"{where}: unknown distribution type {kind!r}; expected one of "
                         + ", ".join(DISTRIBUTIONS))
    need = DISTRIBUTIONS[kind]
    for k in dist:
        if k != "type" and k not in need:
            raise SweepError(f"{where}: unknown key '{k}' for type {kind} (it takes "
                             + ", ".join(need) + ")")
    for k in need:
        if k not in dist:
            raise SweepError(f"{where}: type {kind} needs '{k}'")
    out = {"type": kind}
    if kind == "choice":
        vals = dist["values"]
        if not isinstance(vals, list) or not vals:
            raise SweepError(f"{where}: 'values' must be a non-empty list, got {vals!r}")
        out["values"] = vals
        probe(vals)
        return out
    lo = _number(dist["low"], key, integer=kind == "randint")
    hi = _number(dist["high"], key, integer=kind == "randint")
    if not lo < hi:
        raise SweepError(f"{where}: needs low < high, got low={lo!r}, high={hi!r}")
    if kind == "loguniform" and lo <= 0:
        raise SweepError(f"{where}: loguniform needs low > 0, got {lo!r}")
    out.update(low=lo, high=hi)
    if kind == "uniform":
        probe([lo, 0.5 * (lo + hi), hi])
    elif kind == "loguniform":
        probe([lo, math.sqrt(lo * hi), hi])
    else:
        probe([lo, hi - 1])
    return out


def _check_grid(grid: Any, path: Path | None) -> dict:
    if not isinstance(grid, dict):
        raise SweepError(f"key 'grid' must be a mapping of keys to lists of values, got "
                         f"{grid!r}")
    if not grid:
        raise SweepError("key 'grid' is empty: give at least one key with a list of values")
    out = {}
    for k, vals in grid.items():
        where = f"grid.{k}"
        if not isinstance(vals, list):
            raise SweepError(f"key '{where}' must be a list of values, got {vals!r}")
        if not vals:
            raise SweepError(f"key '{where}' is an empty list: the grid would have no trial")
        if k == "config":
            vals = [_resolve_path(v, path, f"{where}[{i}]") for i, v in enumerate(vals)]
        else:
            _check_override_key(k, "grid")
        out[k] = vals
    return out


def _check_search(search: Any, sw: Sweep) -> dict:
    if not isinstance(search, dict):
        raise SweepError(f"key 'search' must be a mapping, got {search!r}")
    _check_keys(search, SEARCH_KEYS, "search")
    space = search.get("space")
    if not isinstance(space, dict) or not space:
        raise SweepError("key 'search.space' must be a non-empty mapping of config keys to "
                         "distributions")
    n = search.get("num_samples", 8)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SweepError(f"key 'search.num_samples' must be an integer >= 1, got {n!r}")
    metric = search.get("metric", "best_eval_speed_mm_s")
    if metric not in METRICS:
        raise SweepError(f"key 'search.metric' = {metric!r} is not reported; expected one "
                         "of " + ", ".join(METRICS))
    mode = search.get("mode", "max")
    if mode not in ("max", "min"):
        raise SweepError(f"key 'search.mode' must be max or min, got {mode!r}")
    seed = search.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise SweepError(f"key 'search.seed' must be an integer, got {seed!r}")
    base_cfg = build_config(sw.base, sw.fixed)
    _check_trial_config(base_cfg)
    checked = {}
    for k, dist in space.items():
        if k == "config":
            raise SweepError("search.space.config: a search draws config keys; sweep several "
                             "base configs with a grid")
        _check_override_key(k, "search.space")

        def probe(values, k=k):
            for v in values:
                build_config(sw.base, {**sw.fixed, k: v}, f"search.space.{k} (value {v!r})")

        checked[k] = _check_distribution(k, dist, probe)
    return {"space": checked, "num_samples": n, "metric": metric, "mode": mode, "seed": seed}
