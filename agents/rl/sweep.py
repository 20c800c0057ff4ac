"""piezo-sweep: many piezo-train runs (a grid, or an Optuna search) on Ray Tune.

    piezo-sweep SWEEP.yaml [--out DIR] [--set key=value ...] [--address auto|ray://host:port]
                [--resume] [--dry-run] [--num-cpus N]
    piezo-sweep SWEEP_DIR --resume

A sweep file::

    base: ../ppo_lift.yaml            # training config (relative to this file, else cwd)
    out: runs/sweeps/lift_grid        # the sweep directory (--out overrides it)
    set: {total_timesteps: 4000000}   # fixed overrides of every trial (optional)
    grid:                             # every combination is one trial ...
      seed: [0, 1, 2]
      ppo.learning_rate: [1.0e-4, 3.0e-4]
      # config: [../ppo_lift.yaml, ../ppo_waveform.yaml]   # several base configs
    # search:                         # ... or an Optuna search (instead of grid)
    #   space:
    #     ppo.learning_rate: {type: loguniform, low: 1.0e-5, high: 1.0e-3}
    #     ppo.n_epochs: {type: randint, low: 3, high: 11}      # high excluded
    #     ppo.ent_coef: {type: uniform, low: 0.0, high: 0.01}
    #     policy.activation_fn: {type: choice, values: [tanh, relu]}
    #   num_samples: 16
    #   metric: best_eval_speed_mm_s
    #   mode: max
    #   seed: 0                       # sampler seed
    resources: {cpus: 1, gpus: 0}     # per trial
    max_concurrent: null              # trials at once (null: as many as fit)
    max_failures: 0                   # retries of a failed trial (it resumes its run)
    evaluate: {loads: [0, 2, 4, 6], seeds: 1, model: best, baselines: true}

Each trial is an ordinary training run (:func:`agents.rl.train.train`) in its own run
directory ``<sweep dir>/<trial name>`` (config.yaml, checkpoints/, best/, eval/, logs/,
train_summary.json: ``piezo-eval`` and ``piezo-train --resume`` work on it), plus
``sweep_trial.json`` (its overrides), ``sweep_evals.csv`` (every periodic evaluation) and
``sweep_result.json`` (its row of the merged table). Every periodic evaluation is reported
to Tune: ``eval_speed_mm_s`` (mean rod speed along the task direction over the evaluation
episodes), ``eval_reward`` (mean evaluation episode reward), their best values so far
``best_eval_speed_mm_s`` / ``best_eval_reward``, ``timesteps`` and ``node_id``.

With ``evaluate``, each trial's model (``best`` by default) runs one deterministic episode
per load and seed at fixed loads (piezo-eval's rollout, domain randomisation off), and,
with ``baselines: true``, the sweep compares those speeds with the best engineered
open-loop drive at each load (:func:`agents.openloop.baselines.baseline_sweep`, cached).

The finished sweep writes ``sweep.csv``, ``sweep.json`` (rows, column meanings, best
trial) and ``sweep.png`` (the metric per trial; evaluation speed against timesteps).

Ray runs locally by default (``ray.init`` with every CPU, nothing to start); ``--address
auto`` (or ``ray://host:port``) joins a running cluster, whose nodes then need the sweep
directory on a shared filesystem at the same path. ``--resume`` continues an interrupted
sweep: finished trials are not rerun, unfinished ones continue from their latest
checkpoint (``piezo-train --resume``), and a search draws only the remaining samples.
A bad sweep file fails with ``error: ...`` (exit status 2) before Ray starts.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import itertools
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.rl.config import ConfigError, TrainConfig, all_keys, from_dict, parse_override

SWEEP_FILE = "sweep.yaml"
TRIAL_FILE = "sweep_trial.json"
EVALS_FILE = "sweep_evals.csv"
RESULT_FILE = "sweep_result.json"

TOP_KEYS = ("base", "out", "set", "grid", "search", "resources", "max_concurrent",
            "max_failures", "evaluate")
SEARCH_KEYS = ("space", "num_samples", "metric", "mode", "seed")
RESOURCE_KEYS = ("cpus", "gpus")
EVALUATE_KEYS = ("loads", "seeds", "model", "baselines", "budget")
DISTRIBUTIONS = {"uniform": ("low", "high"), "loguniform": ("low", "high"),
                 "randint": ("low", "high"), "choice": ("values",)}
METRICS = ("best_eval_speed_mm_s", "eval_speed_mm_s", "best_eval_reward", "eval_reward")
"""Metrics a search can optimise (every trial reports them at every evaluation)."""

COLUMNS = {
    "trial": "trial name (its run directory under the sweep directory)",
    "status": "finished, unfinished (interrupted, continue with --resume) or error",
    "config": "base training config of the trial",
    "seed": "training seed",
    "overrides": "the trial's config overrides (key=value; fixed 'set' ones included)",
    "timesteps": "timesteps trained (unfinished: of its latest checkpoint)",
    "wall_s": "training wall time, all segments [s]",
    "evaluations": "periodic evaluations done",
    "final_eval_speed_mm_s": "mean rod speed of the last periodic evaluation [mm/s]",
    "best_eval_speed_mm_s": "best mean rod speed of the periodic evaluations [mm/s]",
    "final_eval_reward": "mean episode reward of the last periodic evaluation",
    "best_eval_reward": "best mean episode reward of the periodic evaluations",
    "node_id": "Ray node that trained the trial (last segment)",
    "run_dir": "the trial's run directory",
    "speed_<L>_mm_s": "evaluate: policy speed at load L [N], mean over seeds [mm/s]",
    "baseline_<L>_mm_s": "evaluate with baselines: best engineered drive's speed at L [mm/s]",
    "ratio_<L>": "evaluate with baselines: speed_<L>_mm_s / baseline_<L>_mm_s",
    "mean_speed_mm_s": "evaluate: mean of speed_<L>_mm_s over the loads [mm/s]",
    "mean_ratio": "evaluate with baselines: mean of ratio_<L> over the loads",
}


class SweepError(ValueError):
    """A sweep file or sweep directory that cannot be used."""


# --------------------------------------------------------------------------- the sweep file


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

    def to_dict(self) -> dict:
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


def _nearest(key: str, candidates) -> str:
    m = difflib.get_close_matches(str(key), list(candidates), n=1, cutoff=0.5)
    return f"; did you mean '{m[0]}'?" if m else ""


def _check_keys(data: dict, allowed, where: str) -> None:
    if not isinstance(data, dict):
        raise SweepError(f"{where} must be a mapping, got {data!r}")
    for k in data:
        if k not in allowed:
            if where == "sweep file":
                raise SweepError(f"unknown key '{k}'{_nearest(k, allowed)}")
            full = [f"{where}.{a}" for a in allowed]
            raise SweepError(f"unknown key '{where}.{k}'{_nearest(f'{where}.{k}', full)}")


def _resolve_path(p, sweep_path: Path | None, key: str) -> str:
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


def _set_nested(data: dict, key: str, value) -> None:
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
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise SweepError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise SweepError(f"{path}: the top level must be a mapping of keys to values")
    return data


def build_config(config_path: str, overrides: dict, where: str = "",
                 data: dict | None = None) -> TrainConfig:
    """The validated training config of a trial: the base file (or its already read
    ``data``) with the overrides."""
    import copy

    data = copy.deepcopy(data) if data is not None else _read_yaml(Path(config_path),
                                                                    "config file")
    for k, v in overrides.items():
        _set_nested(data, k, v)
    try:
        return from_dict(data, where or f"{config_path} (with the sweep's overrides)")
    except ConfigError as e:
        raise SweepError(str(e)) from None


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "-".join(_fmt(x) for x in v)
    return str(v)


def trial_name(index: int, params: dict) -> str:
    parts = [f"{index:03d}"]
    for k, v in params.items():
        parts.append(_fmt(v) if k == "config" else f"{k.rsplit('.', 1)[-1]}{_fmt(v)}")
    return re.sub(r"[^A-Za-z0-9_.+=-]", "", "_".join(parts))[:120]


def _number(v, key: str, integer: bool = False):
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


def _check_distribution(key: str, dist, probe) -> dict:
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


def load_sweep(path, out=None, cli_set: list[str] | None = None) -> Sweep:
    """Read and validate a sweep file (or a sweep directory's saved ``sweep.yaml``);
    raises :class:`SweepError` naming the bad key. Ray is not imported."""
    path = Path(path)
    if path.is_dir():
        if out is None:
            out = path
        path = path / SWEEP_FILE
    raw = _read_yaml(path, "sweep file")
    return parse_sweep(raw, path, out=out, cli_set=cli_set)


def parse_sweep(raw: dict, path: Path | None = None, out=None,
                cli_set: list[str] | None = None) -> Sweep:
    """Validate sweep data (see the module docstring)."""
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


def _check_trial_config(cfg: TrainConfig) -> None:
    if cfg.eval.freq <= 0:
        raise SweepError("key 'eval.freq' must be > 0 in a sweep: trials report their "
                         "periodic evaluations")


def _check_evaluate(ev) -> dict | None:
    if ev is None or ev is False:
        return None
    if ev is True:
        ev = {}
    _check_keys(ev, EVALUATE_KEYS, "evaluate")
    out = {"loads": [0.0, 2.0, 4.0, 6.0], "seeds": 1, "model": "best", "baselines": True,
           "budget": "default"}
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
    return out


def _check_grid(grid, path) -> dict:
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


def grid_trials(sw: Sweep) -> list[Trial]:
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


def _check_search(search, sw: Sweep) -> dict:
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


# --------------------------------------------------------------------------- one trial


def _reporter():
    """Ray Tune's report function (``ray.tune.report`` on recent Ray, ``ray.train.report``
    on older ones)."""
    import inspect

    from ray import tune

    rep = getattr(tune, "report", None)
    if rep is not None:
        try:
            if "metrics" in inspect.signature(rep).parameters:
                return rep
        except (TypeError, ValueError):
            pass
    from ray import train as rt

    return rt.report


def _trial_context():
    from ray import tune

    get = getattr(tune, "get_context", None)
    if get is None:
        from ray import train as rt

        get = rt.get_context
    return get()


def _nanmax(xs) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return max(xs) if xs else float("nan")


def _eval_callback_class():
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class EvalReporter(BaseCallback):
        """Reports every periodic evaluation of train()'s EvalCallback: its mean episode
        reward, and the mean rod speed along the task direction (``reward_speed`` of the
        evaluation steps, gathered through the EvalCallback's per-step evaluation hook).
        Runs after the EvalCallback (train() appends extra callbacks at the end)."""

        def __init__(self, run: Path, report, extra: dict | None = None):
            super().__init__()
            self.run = Path(run)
            self.report = report
            self.extra = dict(extra or {})
            self._eval = None
            self._speeds: list[float] = []
            self.rows = _read_evals(self.run)

        def _on_training_start(self) -> None:
            cb = self.locals.get("callback")
            self._eval = _find(cb, EvalCallback)
            ev = self._eval
            if ev is None:
                return
            orig = getattr(ev, "_log_success_callback", None)
            if orig is None:  # pragma: no cover - older/newer SB3: no speed, reward only
                return
            speeds = self._speeds

            def hook(locals_, globals_):
                info = locals_.get("info") or {}
                v = info.get("reward_speed")
                if v is not None:
                    speeds.append(float(v))
                return orig(locals_, globals_)

            ev._log_success_callback = hook

        def _on_step(self) -> bool:
            ev = self._eval
            if ev is None or ev.eval_freq <= 0 or ev.n_calls % ev.eval_freq != 0:
                return True
            speed = float(np.mean(self._speeds)) if self._speeds else float("nan")
            self._speeds.clear()
            row = {"timesteps": int(self.num_timesteps),
                   "eval_reward": float(ev.last_mean_reward), "eval_speed_mm_s": speed,
                   "time": round(time.time(), 2)}
            self.rows.append(row)
            _append_eval(self.run, row)
            self.report(self.metrics())
            return True

        def metrics(self) -> dict:
            last = self.rows[-1] if self.rows else {}
            return {**self.extra,
                    "timesteps": int(last.get("timesteps", self.num_timesteps)),
                    "evaluations": len(self.rows),
                    "eval_speed_mm_s": last.get("eval_speed_mm_s", float("nan")),
                    "eval_reward": last.get("eval_reward", float("nan")),
                    "best_eval_speed_mm_s": _nanmax(r["eval_speed_mm_s"] for r in self.rows),
                    "best_eval_reward": _nanmax(r["eval_reward"] for r in self.rows)}

    return EvalReporter


def _find(cb, cls):
    if cb is None:
        return None
    if isinstance(cb, cls):
        return cb
    for c in getattr(cb, "callbacks", ()) or ():
        f = _find(c, cls)
        if f is not None:
            return f
    return None


def _read_evals(run: Path) -> list[dict]:
    p = Path(run) / EVALS_FILE
    if not p.is_file():
        return []
    with open(p) as f:
        return [{"timesteps": int(r["timesteps"]), "eval_reward": float(r["eval_reward"]),
                 "eval_speed_mm_s": float(r["eval_speed_mm_s"]), "time": float(r["time"])}
                for r in csv.DictReader(f)]


def _append_eval(run: Path, row: dict) -> None:
    p = Path(run) / EVALS_FILE
    new = not p.exists()
    with open(p, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def _trim_evals(run: Path, upto: int) -> None:
    """Drop the evaluations after timestep ``upto`` (those of a segment that was killed
    after its last checkpoint: the resumed run redoes them)."""
    rows = [r for r in _read_evals(run) if r["timesteps"] <= upto]
    p = Path(run) / EVALS_FILE
    if p.exists():
        p.unlink()
    for r in rows:
        _append_eval(run, r)


SWEEP_FILES = (TRIAL_FILE, EVALS_FILE, RESULT_FILE)


def _set_aside(run: Path, log=print) -> None:
    """A trial stopped before its first checkpoint restarts from scratch: the files of
    that attempt go to ``aborted-<k>/`` in its run directory (train() refuses to start a
    fresh run over them)."""
    left = [p for p in run.iterdir() if p.name not in SWEEP_FILES
            and not p.name.startswith("aborted-") and not p.name.endswith(".tmp")]
    if not left:
        return
    k = 1
    while (run / f"aborted-{k}").exists():
        k += 1
    dest = run / f"aborted-{k}"
    dest.mkdir()
    for p in left:
        p.rename(dest / p.name)
    log(f"{run.name}: no checkpoint to continue from; restarting (earlier files in {dest})")


def _summary(run: Path) -> dict | None:
    p = Path(run) / "train_summary.json"
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def trial_trained(run: Path) -> bool:
    """Whether the run trained its full timesteps (train_summary.json vs config.yaml)."""
    from agents.rl.train import read_run_config

    s = _summary(run)
    if s is None:
        return False
    try:
        cfg = read_run_config(run)
    except Exception:
        return False
    return int(s.get("num_timesteps", 0)) >= cfg.total_timesteps and \
        not (s.get("segments") or [{}])[-1].get("interrupted", False)


def trial_done(run: Path) -> bool:
    """Trained its full timesteps, and its result row written."""
    p = Path(run) / RESULT_FILE
    if not trial_trained(run) or not p.is_file():
        return False
    try:
        res = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return res.get("status") == "finished"


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_jsonable) + "\n")
    tmp.replace(path)


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(type(x).__name__)


def run_trial(trial: dict, sweep_dir, report=None, node_id: str | None = None,
              log=print) -> dict:
    """Train (or continue) one trial in ``sweep_dir/<name>``; returns its row of the
    merged table (also written to ``sweep_result.json``). ``report(metrics)`` is called
    at every periodic evaluation and once at the end."""
    from agents.rl.train import latest_checkpoint, read_run_config, train

    report = report or (lambda m: None)
    name = trial["name"]
    run = Path(sweep_dir) / name
    run.mkdir(parents=True, exist_ok=True)
    tf = run / TRIAL_FILE
    if tf.is_file():
        old = json.loads(tf.read_text())
        if old.get("overrides") != _plain(trial["overrides"]) or \
                Path(old.get("config", "")).name != Path(trial["config"]).name:
            raise SweepError(f"{run} holds a trial with other overrides ({old.get('overrides')})"
                             "; the sweep file changed: sweep into another directory")
    else:
        _write_json(tf, _plain(trial))
    resume = (run / "config.yaml").is_file() and latest_checkpoint(run) is not None
    if not resume:
        _set_aside(run, log)
    if resume:
        cfg = read_run_config(run)
    else:
        # the config as the driver read it: the file need not exist on this node
        cfg = build_config(trial["config"], trial["overrides"], f"trial {name}",
                           data=trial.get("config_data"))
    _trim_evals(run, latest_checkpoint(run)[2] if resume else 0)
    extra = {"trial": name, "node_id": node_id or ""}
    rep = _eval_callback_class()(run, report, extra)
    if not trial_trained(run):
        log(f"{name}: {'resuming' if resume else 'training'} -> {run}")
        train(cfg, run, resume=resume, log=log, extra_callbacks=[rep])
    else:
        log(f"{name}: already trained")
    summary = _summary(run) or {}
    metrics = rep.metrics()
    row = {"trial": name, "status": "finished", "config": Path(trial["config"]).stem,
           "seed": cfg.seed,
           "overrides": "; ".join(f"{k}={_fmt(v)}" for k, v in trial["overrides"].items()),
           "params": _plain(trial.get("params", {})),
           "timesteps": int(summary.get("num_timesteps", 0)),
           "wall_s": summary.get("wall_s"), "evaluations": metrics["evaluations"],
           "final_eval_speed_mm_s": metrics["eval_speed_mm_s"],
           "best_eval_speed_mm_s": metrics["best_eval_speed_mm_s"],
           "final_eval_reward": metrics["eval_reward"],
           "best_eval_reward": metrics["best_eval_reward"],
           "node_id": node_id or "", "run_dir": str(run),
           "direction": cfg.env_kwargs().get("direction", "lift")}
    _write_json(run / RESULT_FILE, row)
    report({**metrics, "finished": True, "row_json": json.dumps(row, default=_jsonable)})
    return row


def _plain(x):
    return json.loads(json.dumps(x, default=_jsonable))


EVAL_DIR = "sweep_eval"


def evaluate_run(run: Path, ev: dict, log=print) -> dict:
    """The evaluation columns of a finished trial (cached in ``<run>/sweep_eval/``).

    With ``baselines``: piezo-eval's :func:`agents.evaluation.evaluate.evaluate` on the
    run's model (``ev['model']``) in its training direction, against every open-loop
    baseline (cached by their settings); the ratio at each load is to the fastest of
    them. Without: the policy's rollouts only (:func:`rollout_policy`)."""
    from agents.evaluation.evaluate import resolve_run, rollout_policy
    from agents.rl.train import env_kwargs_of, load_model

    out = Path(run) / EVAL_DIR
    stamp = out / "sweep_evaluate.json"
    key = {**ev, "model_mtime": None}
    pr = resolve_run(run, ev["model"])
    key["model_mtime"] = pr.model_path.stat().st_mtime
    if stamp.is_file():
        try:
            old = json.loads(stamp.read_text())
            if old.get("key") == _plain(key):
                return old["columns"]
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    out.mkdir(parents=True, exist_ok=True)
    pr.model = load_model(pr.model_path, device="cpu")
    loads = ev["loads"]
    cols: dict[str, Any] = {}
    if ev["baselines"]:
        from agents.evaluation.evaluate import evaluate
        from agents.openloop import baselines as bl

        direction = env_kwargs_of(pr.cfg).get("direction", "lift")
        budget = bl.Budget.quick() if ev["budget"] == "quick" else bl.Budget()
        log(f"{run.name}: evaluating {pr.model_path.name} against the baselines at loads "
            f"{loads}")
        res = evaluate([pr], loads, [direction], ev["seeds"], out, budget=budget,
                       log=lambda *a: None, plots=False)
        rows = [r for r in res["rows"] if r["direction"] == direction]
        ratios = []
        for x in loads:
            at = [r for r in rows if abs(r["load_n"] - x) < 1e-9]
            sp = next(r["speed_mm_s"] for r in at if r["drive"] == pr.name)
            base = [(r["speed_mm_s"], r["drive"]) for r in at if r["drive"] in bl.BASELINES
                    and r["speed_mm_s"] is not None]
            b, name = max(base) if base else (float("nan"), "")
            k = f"{x:g}"
            cols[f"speed_{k}_mm_s"] = sp
            cols[f"baseline_{k}_mm_s"] = b
            cols[f"baseline_{k}_drive"] = name
            cols[f"ratio_{k}"] = sp / b if b and b > 0 else float("nan")
            ratios.append(cols[f"ratio_{k}"])
        cols["mean_ratio"] = float(np.nanmean(ratios)) if np.isfinite(ratios).any() \
            else float("nan")
    else:
        for x in loads:
            cols[f"speed_{x:g}_mm_s"] = float(rollout_policy(pr, x, ev["seeds"])
                                              ["speeds"].mean())
    cols["mean_speed_mm_s"] = float(np.mean([cols[f"speed_{x:g}_mm_s"] for x in loads]))
    _write_json(stamp, {"key": _plain(key), "columns": cols})
    return cols


def _trainable(config, static=None):
    """The Ray Tune function trainable: one trial (grid: config['trial']; search: the
    drawn config['params'])."""
    import ray

    static = static or {}
    ctx = _trial_context()
    if "trial" in config:
        trial = config["trial"]
    else:
        params = dict(config["params"])
        trial = {"name": f"search_{ctx.get_trial_id()}", "config": static["base"],
                 "config_data": static.get("base_data"),
                 "overrides": {**static["fixed"], **params}, "params": params}
    node = ray.get_runtime_context().get_node_id()
    run_trial(trial, static["sweep_dir"], report=_reporter(), node_id=node)


# --------------------------------------------------------------------------- the sweep


def existing_trials(sweep_dir: Path) -> list[dict]:
    """The trials (sweep_trial.json) in a sweep directory, oldest first."""
    out = []
    for p in sorted(Path(sweep_dir).glob(f"*/{TRIAL_FILE}"), key=lambda p: p.stat().st_mtime):
        try:
            out.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    return out


def plan(sw: Sweep, resume: bool) -> dict:
    """What a run of the sweep does: ``todo`` (fixed trials to run or continue), ``done``
    (trial names not rerun) and, for a search, ``samples`` (new draws) and the finished
    trials' params and metric values (``evaluated``)."""
    sweep_dir = sw.out
    have = {t["name"]: t for t in existing_trials(sweep_dir)} if sweep_dir.is_dir() else {}
    if have and not resume:
        raise SweepError(f"{sweep_dir} already holds a sweep; continue it with --resume or "
                         "give another --out")
    done = [n for n in have if trial_done(sweep_dir / n)]
    if sw.grid is not None:
        todo = [t.to_dict() for t in sw.trials if t.name not in done]
        return {"todo": todo, "done": [t.name for t in sw.trials if t.name in done],
                "samples": 0, "evaluated": []}
    todo = [t for n, t in have.items() if n not in done]
    evaluated = []
    for n in done:
        res = json.loads((sweep_dir / n / RESULT_FILE).read_text())
        m = res.get(_row_metric(sw.metric))
        if m is not None and math.isfinite(m):
            evaluated.append((have[n].get("params", {}), m))
    samples = max(0, sw.search["num_samples"] - len(have))
    return {"todo": todo, "done": done, "samples": samples, "evaluated": evaluated}


def _row_metric(metric: str) -> str:
    return {"eval_speed_mm_s": "final_eval_speed_mm_s",
            "eval_reward": "final_eval_reward"}.get(metric, metric)


def _tune_space(space: dict):
    from ray import tune

    out = {}
    for k, d in space.items():
        t = d["type"]
        if t == "choice":
            out[k] = tune.choice(d["values"])
        elif t == "uniform":
            out[k] = tune.uniform(d["low"], d["high"])
        elif t == "loguniform":
            out[k] = tune.loguniform(d["low"], d["high"])
        else:
            out[k] = tune.randint(d["low"], d["high"])
    return out


def _run_config(name: str, sw: Sweep):
    from ray import tune

    RunConfig = getattr(tune, "RunConfig", None)  # noqa: N806
    FailureConfig = getattr(tune, "FailureConfig", None)  # noqa: N806
    if RunConfig is None:  # pragma: no cover - older Ray
        from ray.train import FailureConfig, RunConfig
    return RunConfig(name=name, storage_path=str((sw.out / "tune").resolve()), verbose=0,
                     failure_config=FailureConfig(max_failures=sw.max_failures),
                     callbacks=[_progress_callback(print)])


def _progress_callback(log):
    """A Tune callback printing one line per reported evaluation and per ended trial."""
    from ray.tune import Callback

    class Progress(Callback):
        def on_trial_result(self, iteration, trials, trial, result, **info):
            if result.get("finished"):
                return
            log(f"[{result.get('trial', trial)}] {result.get('timesteps')} steps: "
                f"eval speed {result.get('eval_speed_mm_s', float('nan')):.3f} mm/s "
                f"(best {result.get('best_eval_speed_mm_s', float('nan')):.3f}), "
                f"reward {result.get('eval_reward', float('nan')):.2f}")

        def on_trial_complete(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            log(f"[{r.get('trial', trial)}] finished: {r.get('timesteps')} steps, best eval "
                f"speed {r.get('best_eval_speed_mm_s', float('nan')):.3f} mm/s")

        def on_trial_error(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            log(f"[{r.get('trial', trial)}] failed (see its error file under "
                f"{trial.local_path or trial})")

    return Progress()


def _fit(sw: Sweep, tuner_kwargs: dict, name: str, static: dict):
    from ray import tune

    trainable = tune.with_resources(
        tune.with_parameters(_trainable, static=static),
        {"cpu": sw.resources["cpus"], "gpu": sw.resources["gpus"]})
    tuner = tune.Tuner(trainable, run_config=_run_config(name, sw), **tuner_kwargs)
    return tuner.fit()


def init_ray(address: str | None = None, num_cpus: int | None = None,
             object_store_mb: int | None = None, log=print):
    """Connect to a cluster (``address``) or start a local Ray (every CPU by default)."""
    import ray

    if ray.is_initialized():
        return False
    # no usage statistics are sent anywhere unless asked for
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address:
        log(f"connecting to the Ray cluster at {address}")
        ray.init(address=address)
    else:
        kw = {"num_cpus": num_cpus or os.cpu_count(), "include_dashboard": False}
        if object_store_mb:
            kw["object_store_memory"] = int(object_store_mb) * 1024 * 1024
        ray.init(**kw)
    return True


def run_sweep(sw: Sweep, resume: bool = False, address: str | None = None,
              num_cpus: int | None = None, object_store_mb: int | None = 256,
              log=print) -> dict:
    """Run (or resume) a validated sweep; returns the merged result (sweep.json)."""
    p = plan(sw, resume)
    sw.out.mkdir(parents=True, exist_ok=True)
    (sw.out / SWEEP_FILE).write_text(yaml.safe_dump(resolved_sweep(sw), sort_keys=False))
    if p["done"]:
        log(f"not rerun (finished): {', '.join(p['done'])}")
    static = {"sweep_dir": str(sw.out.resolve()), "base": sw.base, "fixed": sw.fixed,
              "base_data": _read_yaml(Path(sw.base), "config file") if sw.base else None}
    for t in p["todo"]:
        t["config_data"] = _read_yaml(Path(t["config"]), "config file")
    interrupted = False
    errors: dict[str, str] = {}
    if p["todo"] or p["samples"]:
        import ray
        from ray import tune

        started = init_ray(address, num_cpus, object_store_mb, log=log)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        try:
            if p["todo"]:
                log(f"running {len(p['todo'])} trial(s)"
                    + (" (continuing unfinished ones)" if resume else ""))
                grid = _fit(sw, {
                    "param_space": {"trial": tune.grid_search(p["todo"])},
                    "tune_config": tune.TuneConfig(
                        metric=sw.metric, mode=sw.mode,
                        max_concurrent_trials=sw.max_concurrent, reuse_actors=True,
                        trial_dirname_creator=lambda t: t.config["trial"]["name"])},
                    f"grid-{stamp}", static)
                interrupted |= _interrupted(grid)
                errors.update(_errors(grid))
            if p["samples"] and not interrupted:
                from ray.tune.search.optuna import OptunaSearch

                pts = [{f"params/{k}": v for k, v in params.items()}
                       for params, _ in p["evaluated"]]
                algo = OptunaSearch(
                    metric=sw.metric, mode=sw.mode, seed=sw.search["seed"],
                    points_to_evaluate=pts or None,
                    evaluated_rewards=[m for _, m in p["evaluated"]] or None)
                log(f"searching: {p['samples']} new sample(s) with Optuna"
                    + (f" ({len(pts)} finished trial(s) told to the sampler)" if pts else ""))
                res = _fit(sw, {
                    "param_space": {"params": _tune_space(sw.search["space"])},
                    "tune_config": tune.TuneConfig(
                        metric=sw.metric, mode=sw.mode, search_alg=algo,
                        num_samples=p["samples"], reuse_actors=True,
                        max_concurrent_trials=sw.max_concurrent)},
                    f"search-{stamp}", static)
                interrupted |= _interrupted(res)
                errors.update(_errors(res))
        finally:
            if started:
                ray.shutdown()
    result = merge(sw, errors=errors, log=log)
    result["interrupted"] = interrupted
    return result


def _errors(results) -> dict[str, str]:
    """Trial name -> error message of the trials that failed."""
    out = {}
    for r in results:
        if r.error is None:
            continue
        cfg = getattr(r, "config", None) or {}
        name = (cfg.get("trial") or {}).get("name") or (r.metrics or {}).get("trial")
        if not name and (r.metrics or {}).get("trial_id"):
            name = f"search_{r.metrics['trial_id']}"
        msg = str(r.error).strip().splitlines()
        out[name or "?"] = msg[-1] if msg else type(r.error).__name__
    return out


def _interrupted(results) -> bool:
    """Whether Tune stopped before every trial ended (Ctrl-C)."""
    try:
        return any(not (r.metrics or {}).get("finished") for r in results
                   if r.error is None)
    except Exception:  # pragma: no cover
        return False


# --------------------------------------------------------------------------- merged table


def _trial_row(sweep_dir: Path, t: dict) -> dict:
    run = sweep_dir / t["name"]
    p = run / RESULT_FILE
    if p.is_file() and trial_done(run):
        return json.loads(p.read_text())
    from agents.rl.train import latest_checkpoint

    s = _summary(run) or {}
    evals = _read_evals(run)
    last = evals[-1] if evals else {}
    seed = t["overrides"].get("seed")
    steps = int(s.get("num_timesteps", 0))
    try:
        if seed is None and (run / "config.yaml").is_file():
            seed = yaml.safe_load((run / "config.yaml").read_text()).get("seed")
        ck = latest_checkpoint(run) if run.is_dir() else None
        steps = max(steps, ck[2] if ck else 0)
    except Exception:  # an unreadable run: the row says what is known
        pass
    return {"trial": t["name"], "status": "unfinished", "config": Path(t["config"]).stem,
            "seed": seed,
            "overrides": "; ".join(f"{k}={_fmt(v)}" for k, v in t["overrides"].items()),
            "params": t.get("params", {}), "timesteps": steps,
            "wall_s": s.get("wall_s"), "evaluations": len(evals),
            "final_eval_speed_mm_s": last.get("eval_speed_mm_s", float("nan")),
            "best_eval_speed_mm_s": _nanmax(r["eval_speed_mm_s"] for r in evals),
            "final_eval_reward": last.get("eval_reward", float("nan")),
            "best_eval_reward": _nanmax(r["eval_reward"] for r in evals),
            "node_id": "", "run_dir": str(run)}


def baseline_speeds(run: Path, loads, budget: str = "default", log=print) -> dict:
    """Best engineered open-loop drive's speed per load for the run's env (the baselines
    of piezo-eval, cached): {'<load>': (speed mm/s, drive name)}."""
    from piezo_env.task import PiezoLegsConfig

    from agents.openloop import baselines as bl
    from agents.rl.train import env_kwargs_of, read_run_config

    cfg = read_run_config(run)
    kw = env_kwargs_of(cfg)
    kw.update(randomize=False)
    kw.pop("load", None)
    ec = PiezoLegsConfig.from_kwargs(**kw)
    s = bl.SweepSettings(
        loads=tuple(loads), direction=ec.direction, load_range=tuple(ec.load_range),
        limits=ec.limits, duration=ec.episode_duration,
        waveform_samples=ec.waveform_samples, friction=ec.friction,
        dt=ec.dt if ec.action_mode != "waveform" else bl.DEFAULT_DT,
        budget=bl.Budget.quick() if budget == "quick" else bl.Budget())
    sweep = bl.baseline_sweep(ec.motor_params, s, log=log)
    out = {}
    for i, x in enumerate(loads):
        best = max(((sweep["baselines"][n][i]["speed_mm_s"], n) for n in bl.BASELINES),
                   key=lambda t: t[0])
        out[f"{x:g}"] = best
    return out


def merge(sw: Sweep, errors: dict | None = None, log=print) -> dict:
    """Collect every trial of the sweep directory (evaluated when the sweep asks for it)
    into sweep.csv, sweep.json and sweep.png."""
    sweep_dir = sw.out
    trials = {t["name"]: t for t in existing_trials(sweep_dir)}
    order = [t.name for t in sw.trials] if sw.grid is not None else list(trials)
    rows = [_trial_row(sweep_dir, trials[n]) for n in order if n in trials]
    for n in order:
        if n not in trials:
            t = next(t for t in sw.trials if t.name == n)
            rows.append({"trial": n, "status": "unfinished", "config": Path(t.config).stem,
                         "seed": t.overrides.get("seed"),
                         "overrides": "; ".join(f"{k}={_fmt(v)}"
                                                for k, v in t.overrides.items()),
                         "params": t.params, "timesteps": 0,
                         "run_dir": str(sweep_dir / n)})
    for r in rows:
        if r["status"] != "finished" and r["trial"] in (errors or {}):
            r["status"] = "error"
            r["error"] = errors[r["trial"]]
    ev = sw.evaluate
    if ev:
        for r in rows:
            if r.get("status") != "finished":
                continue
            e = evaluate_run(Path(r["run_dir"]), ev, log=log)
            r.update(e)
    for r in rows:
        for k, v in dict(r.get("params") or {}).items():
            r.setdefault(k, v)
    metric = _row_metric(sw.metric)
    fin = [r for r in rows if r.get("status") == "finished"
           and r.get(metric) is not None and math.isfinite(r[metric])]
    best = None
    if fin:
        best = (max if sw.mode == "max" else min)(fin, key=lambda r: r[metric])["trial"]
    result = {"sweep": str(sw.path.resolve()) if sw.path else None, "out": str(sweep_dir),
              "kind": "grid" if sw.grid is not None else "search",
              "metric": sw.metric, "mode": sw.mode, "best_trial": best,
              "trials": len(rows),
              "finished": sum(r.get("status") == "finished" for r in rows),
              "columns": COLUMNS, "rows": [_clean(r) for r in rows]}
    write_csv(sweep_dir / "sweep.csv", rows)
    _write_json(sweep_dir / "sweep.json", result)
    try:
        result["figure"] = str(plot(sweep_dir / "sweep.png", rows, sw.metric, sweep_dir))
    except Exception as e:  # the table matters more than the figure
        log(f"sweep.png not written: {type(e).__name__}: {e}")
    return result


def _clean(r: dict) -> dict:
    out = {}
    for k, v in r.items():
        if k in ("row_json",):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


CSV_FIRST = ["trial", "status", "config", "seed", "overrides", "timesteps", "wall_s",
             "evaluations", "final_eval_speed_mm_s", "best_eval_speed_mm_s",
             "final_eval_reward", "best_eval_reward"]


def write_csv(path: Path, rows: list[dict]) -> None:
    skip = {"params", "speeds_mm_s", "evaluate", "direction"}
    cols = list(CSV_FIRST)
    for r in rows:
        for k in r:
            if k not in cols and k not in skip and k not in ("node_id", "run_dir"):
                cols.append(k)
    cols += ["node_id", "run_dir"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def plot(path: Path, rows: list[dict], metric: str, sweep_dir: Path) -> Path:
    """sweep.png: the metric per trial (bars; hatched: unfinished), each trial's
    evaluation speed against timesteps and, when evaluated, its speed against the load
    with the best engineered drive's (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key = _row_metric(metric)
    loads = sorted({float(k[6:-5]) for r in rows for k in r
                    if k.startswith("speed_") and k.endswith("_mm_s") and k[6:-5] != "std"})
    fig, axes = plt.subplots(1, 3 if loads else 2, figsize=(17 if loads else 12, 4.5))
    a1, a2 = axes[0], axes[1]
    names = [r["trial"] for r in rows]
    vals = [r.get(key) if r.get(key) is not None else float("nan") for r in rows]
    bars = a1.bar(range(len(rows)), np.nan_to_num(np.asarray(vals, float)), color="C0")
    for b, r in zip(bars, rows, strict=True):
        if r.get("status") != "finished":
            b.set_hatch("//")
            b.set_alpha(0.5)
    a1.set_xticks(range(len(rows)), names, rotation=60, ha="right", fontsize=7)
    a1.set_ylabel(key.replace("_mm_s", " [mm/s]"))
    a1.set_title(f"{key} per trial")
    for r in rows:
        ev = _read_evals(sweep_dir / r["trial"])
        if ev:
            a2.plot([e["timesteps"] for e in ev], [e["eval_speed_mm_s"] for e in ev],
                    marker="o", ms=3, label=r["trial"])
    a2.set_xlabel("timesteps")
    a2.set_ylabel("evaluation speed [mm/s]")
    a2.set_title("periodic evaluations")
    if len(rows) <= 12:
        a2.legend(fontsize=7)
    if loads:
        a3 = axes[2]
        for r in rows:
            ys = [r.get(f"speed_{x:g}_mm_s") for x in loads]
            if any(y is not None for y in ys):
                a3.plot(loads, [np.nan if y is None else y for y in ys], marker="o", ms=3,
                        label=r["trial"])
        base = next((r for r in rows if r.get(f"baseline_{loads[0]:g}_mm_s") is not None),
                    None)
        if base is not None:
            a3.plot(loads, [base.get(f"baseline_{x:g}_mm_s", np.nan) for x in loads], "k--",
                    label="best engineered drive")
        a3.set_xlabel("load L0 [N]")
        a3.set_ylabel("speed [mm/s]")
        a3.set_title("evaluation at fixed loads")
        if len(rows) <= 12:
            a3.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_table(result: dict) -> str:
    cols = ["trial", "status", "timesteps", "best_eval_speed_mm_s", "final_eval_speed_mm_s"]
    if any("mean_ratio" in r for r in result["rows"]):
        cols += ["mean_speed_mm_s", "mean_ratio"]
    elif any("mean_speed_mm_s" in r for r in result["rows"]):
        cols += ["mean_speed_mm_s"]

    def f(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)

    table = [cols] + [[f(r.get(c)) for c in cols] for r in result["rows"]]
    w = [max(len(row[i]) for row in table) for i in range(len(cols))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(row)) for row in table]
    if result.get("best_trial"):
        lines.append(f"best ({result['mode']} {result['metric']}): {result['best_trial']}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- CLI


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="piezo-sweep", description="Sweep piezo-train runs (grid or Optuna search) on "
        "Ray Tune.", formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="The sweep file format is described in docs/sweeps.md.")
    ap.add_argument("sweep", help="sweep file (YAML), or a sweep directory with --resume")
    ap.add_argument("--out", help="sweep directory (default: the file's 'out')")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="fixed training config override of every trial")
    ap.add_argument("--address", help="Ray cluster to join: 'auto' (a cluster started with "
                    "'ray start' on this machine) or ray://host:port; default: local Ray")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    ap.add_argument("--num-cpus", type=int, help="CPUs of the local Ray (default: all)")
    ap.add_argument("--object-store-mb", type=int, default=256,
                    help="object store of the local Ray [MiB] (default 256)")
    ap.add_argument("--dry-run", action="store_true", help="validate and list the trials")
    a = ap.parse_args(argv)
    try:
        sw = load_sweep(a.sweep, out=a.out, cli_set=a.overrides)
        if a.dry_run:
            p = plan(sw, True)
            for t in p["todo"]:
                print(f"{t['name']}: {t['config']} "
                      + " ".join(f"{k}={_fmt(v)}" for k, v in t["overrides"].items()))
            for n in p["done"]:
                print(f"{n}: finished")
            if sw.search:
                print(f"search: {p['samples']} new sample(s) of "
                      + ", ".join(sw.search["space"]))
            return 0
        result = run_sweep(sw, resume=a.resume, address=a.address, num_cpus=a.num_cpus,
                           object_store_mb=a.object_store_mb)
    except (SweepError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted; continue with: piezo-sweep {a.sweep} --resume", file=sys.stderr)
        return 130
    print(format_table(result))
    print(f"-> {sw.out / 'sweep.csv'}, {sw.out / 'sweep.json'}, {sw.out / 'sweep.png'}")
    if result.get("interrupted") or result["finished"] < result["trials"]:
        print(f"{result['trials'] - result['finished']} trial(s) unfinished; continue with: "
              f"piezo-sweep {a.sweep} --resume", file=sys.stderr)
        return 130 if result.get("interrupted") else 1
    return 0


if __name__ == "__main__":
    # run the importable module's main, so that Ray pickles the trainable by reference
    from agents.rl.sweep import main as _main

    sys.exit(_main())
