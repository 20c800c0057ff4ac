"""The sweep file: its validated form (:class:`Sweep`, its :class:`Trial` s), reading
and checking it (:func:`load_sweep`, :func:`parse_sweep`: a bad key fails with
:class:`SweepError` naming it, before Ray starts), the names of the sweep's files, and
the sweep as saved in its directory."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.rl.config import ConfigError, parse_override
from agents.rl.sweep.checks import (
    SweepError,
    _check_keys,
    _check_override_key,
    _check_trial_config,
    _read_yaml,
    _resolve_path,
    build_config,
)
from agents.rl.sweep.space import _check_grid, _check_search, trial_name

__all__ = ["EVALS_FILE", "EVALUATE_KEYS", "RESOURCE_KEYS", "RESULT_FILE", "SWEEP_FILE",
           "TOP_KEYS", "TRIAL_FILE", "Sweep", "Trial", "grid_trials", "load_sweep",
           "parse_sweep", "resolved_sweep"]

SWEEP_FILE = "sweep.yaml"
TRIAL_FILE = "sweep_trial.json"
EVALS_FILE = "sweep_evals.csv"
RESULT_FILE = "sweep_result.json"

TOP_KEYS = ("base", "out", "set", "grid", "search", "resources", "max_concurrent",
            "max_failures", "evaluate")

RESOURCE_KEYS = ("cpus", "gpus")
EVALUATE_KEYS = ("loads", "seeds", "model", "baselines", "budget", "stall")


@dataclass
class Trial:
    """One training run of the sweep."""

    name: str
    config: str
    """Absolute path of its base training config."""
    overrides: dict[str, Any]
    """Dotted key -> value, applied on top of the base config (fixed ones included)."""
    params: dict[str, Any] = field(default_factory=dict)
    """The swept values (grid or search keys; 'config' as the file's stem)."""

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "config": self.config, "overrides": self.overrides,
                "params": self.params}


@dataclass
class Sweep:
    """A validated sweep file."""

    path: Path | None
    base: str
    out: Path
    fixed: dict[str, Any]
    grid: dict[str, list] | None
    search: dict | None
    resources: dict
    max_concurrent: int | None
    max_failures: int
    evaluate: dict | None
    trials: list[Trial] = field(default_factory=list)
    """Grid: every trial. Search: none (Optuna draws them)."""
    raw: dict = field(default_factory=dict)

    @property
    def metric(self) -> str:
        return (self.search or {}).get("metric", "best_eval_speed_mm_s")

    @property
    def mode(self) -> str:
        return (self.search or {}).get("mode", "max")


def load_sweep(path: str | Path, out: str | Path | None = None,
               cli_set: list[str] | None = None) -> Sweep:
    """Read and validate a sweep file (or a sweep directory's saved ``sweep.yaml``);
    raises :class:`SweepError` naming the bad key. Ray is not imported."""
    path = Path(path)
    if path.is_dir():
        if out is None:
            out = path
        path = path / SWEEP_FILE
    raw = _read_yaml(path, "sweep file")
    return parse_sweep(raw, path, out=out, cli_set=cli_set)


def parse_sweep(raw: dict, path: Path | None = None, out: str | Path | None = None,
                cli_set: list[str] | None = None) -> Sweep:
    """Validate sweep data (the format: the :mod:`agents.rl.sweep` docstring)."""
    _check_keys(raw, TOP_KEYS, "sweep file")
    if "grid" in raw and "search" in raw:
        raise SweepError("keys 'grid' and 'search' exclude each other: give one of them")
    if "grid" not in raw and "search" not in raw:
        raise SweepError("the sweep file needs a 'grid' or a 'search'")
    grid_cfgs = (raw.get("grid") or {}).get("config") if isinstance(raw.get("grid"),
                                                                    dict) else None
    if "base" not in raw and not grid_cfgs:
        raise SweepError("key 'base' is missing: the training config of the trials")
    base = _resolve_path(raw["base"], path, "base") if "base" in raw else None
    # --- fixed overrides
    fixed = raw.get("set") or {}
    if not isinstance(fixed, dict):
        raise SweepError(f"key 'set' must be a mapping of config keys to values, got {fixed!r}")
    fixed = dict(fixed)
    for item in cli_set or []:
        try:
            k, v = parse_override(item)
        except ConfigError as e:
            raise SweepError(str(e)) from None
        fixed[k] = v
    for k in fixed:
        _check_override_key(k, "set")
    # --- out
    o = out if out is not None else raw.get("out")
    if o is None:
        o = Path("runs") / "sweeps" / (path.stem if path else "sweep")
    if not isinstance(o, (str, Path)) or not str(o):
        raise SweepError(f"key 'out' must be a directory path, got {o!r}")
    # --- resources and the rest
    res = raw.get("resources") or {}
    _check_keys(res, RESOURCE_KEYS, "resources")
    resources = {"cpus": 1.0, "gpus": 0.0}
    for k, v in res.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise SweepError(f"key 'resources.{k}' must be a number >= 0, got {v!r}")
        resources[k] = float(v)
    mc = raw.get("max_concurrent")
    if mc is not None and (isinstance(mc, bool) or not isinstance(mc, int) or mc < 1):
        raise SweepError(f"key 'max_concurrent' must be an integer >= 1 or null, got {mc!r}")
    mf = raw.get("max_failures", 0)
    if isinstance(mf, bool) or not isinstance(mf, int) or mf < -1:
        raise SweepError(f"key 'max_failures' must be an integer >= -1, got {mf!r}")
    evaluate = _check_evaluate(raw.get("evaluate"))
    sw = Sweep(path=path, base=base, out=Path(o), fixed=fixed, grid=None, search=None,
               resources=resources, max_concurrent=mc, max_failures=mf, evaluate=evaluate,
               raw=raw)
    if "grid" in raw:
        sw.grid = _check_grid(raw["grid"], path)
        sw.trials = grid_trials(sw)
        for t in sw.trials:
            _check_trial_config(build_config(t.config, t.overrides,
                                             f"trial {t.name} ({Path(t.config).name})"))
    else:
        sw.search = _check_search(raw["search"], sw)
    return sw


def _check_evaluate(ev: Any) -> dict | None:
    if ev is None or ev is False:
        return None
    if ev is True:
        ev = {}
    _check_keys(ev, EVALUATE_KEYS, "evaluate")
    out = {"loads": [0.0, 2.0, 4.0, 6.0], "seeds": 1, "model": "best", "baselines": True,
           "budget": "default", "stall": False}
    out.update(ev)
    loads = out["loads"]
    if not isinstance(loads, list) or not loads or any(
            isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0 for x in loads):
        raise SweepError(f"key 'evaluate.loads' must be a non-empty list of loads >= 0 [N], "
                         f"got {loads!r}")
    out["loads"] = [float(x) for x in loads]
    if isinstance(out["seeds"], bool) or not isinstance(out["seeds"], int) or out["seeds"] < 1:
        raise SweepError(f"key 'evaluate.seeds' must be an integer >= 1, got {out['seeds']!r}")
    if out["model"] not in ("best", "final", "latest"):
        raise SweepError(f"key 'evaluate.model' must be best, final or latest, got "
                         f"{out['model']!r}")
    if not isinstance(out["baselines"], bool):
        raise SweepError(f"key 'evaluate.baselines' must be true or false, got "
                         f"{out['baselines']!r}")
    if out["budget"] not in ("default", "quick"):
        raise SweepError(f"key 'evaluate.budget' must be default or quick, got "
                         f"{out['budget']!r}")
    if not isinstance(out["stall"], bool) or (out["stall"] and not out["baselines"]):
        raise SweepError(f"key 'evaluate.stall' must be true or false (true needs "
                         f"baselines: true), got {out['stall']!r}")
    return out


def grid_trials(sw: Sweep) -> list[Trial]:
    """The trials of a grid sweep: one per combination of the grid's values."""
    keys = list(sw.grid)
    trials = []
    for i, combo in enumerate(itertools.product(*(sw.grid[k] for k in keys))):
        params = dict(zip(keys, combo, strict=True))
        config = params.pop("config", sw.base)
        overrides = {**sw.fixed, **params}
        shown = dict(params)
        if "config" in sw.grid:
            shown = {"config": Path(config).stem, **shown}
        trials.append(Trial(trial_name(i, shown), config, overrides, shown))
    return trials


def resolved_sweep(sw: Sweep) -> dict:
    """The sweep as saved in the sweep directory (absolute config paths)."""
    raw = dict(sw.raw)
    if sw.base:
        raw["base"] = sw.base
    if sw.grid and "config" in sw.grid:
        raw["grid"] = {**raw["grid"], "config": sw.grid["config"]}
    raw["set"] = sw.fixed
    raw["out"] = str(sw.out)
    return raw


def _row_metric(metric: str) -> str:
    return {"eval_speed_mm_s": "final_eval_speed_mm_s",
            "eval_reward": "final_eval_reward"}.get(metric, metric)
