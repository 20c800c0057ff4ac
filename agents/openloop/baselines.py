"""Engineered open-loop drives, run on the batched physics core under the env's driver limits.

``python -m agents.openloop.baselines [--loads 0:7:8] [--direction both] [--quick]``

The baselines (:mod:`agents.openloop.registry`: paper trapezoid, sinusoid, tuned
trapezoid, optimised waveform over the whole load range and per load) are built for every
load of a sweep, then evaluated at the env's episode settings in one batched run
(:mod:`agents.openloop.batch`). Many candidate drives are evaluated as many motors of one
batched physics run; several scipy optimisers (one per load) run in lock-step threads, so
their objective calls are gathered into one batched run per round
(:mod:`agents.openloop.optimise`). Results are cached as JSON, keyed by everything they
depend on.

Speed is measured as the env's evaluation measures it: the mean rod speed along the task
direction over the last whole cycles within the second half of the episode.

Modules: :mod:`~agents.openloop.specs` (drive specs and parametrisations),
:mod:`~agents.openloop.batch` (batched runs and their measurements),
:mod:`~agents.openloop.optimise` (the lock-step optimiser),
:mod:`~agents.openloop.tuning` (the drives' optimisation and final choice),
:mod:`~agents.openloop.registry` (the baselines), this one (settings, sweep, cache, CLI).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from piezo_env.physics import DEFAULT_DT, MotorParams
from piezo_env.physics.driver import DriverLimits
from piezo_env.physics.friction import DEFAULT_FRICTION

from .batch import BatchResult, evaluate_specs, metrics_rows, periodic_window, run_batch
from .registry import BASELINES, LABELS, REGISTRY, SweepContext
from .specs import PAPER, SINUSOID, DriveSpec, drive_voltages, sampled_table, trapezoid_spec

__all__ = [
    "BASELINES", "LABELS", "REGISTRY", "PAPER", "SINUSOID", "DEFAULT_DT", "CACHE_VERSION",
    "BatchResult", "Budget", "DriveSpec", "DriverLimits", "SweepSettings",
    "baseline_sweep", "baseline_sweeps", "cache_dir", "compute_sweep", "drive_voltages",
    "metrics_rows", "periodic_window", "run_batch", "sampled_table", "trapezoid_spec",
]

CACHE_VERSION = 6
"""Bump when the meaning of a cached result changes."""

_evaluate_specs = evaluate_specs
"""The batched evaluation of drive specs under sweep settings (see :mod:`.batch`)."""


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Budget:
    """Optimisation budget (differential evolution, then Nelder-Mead)."""

    opt_duration: float = 0.01
    """Simulated time per candidate during optimisation [s]."""
    opt_measure_from: float = 0.6
    """Window start during optimisation, as a fraction of opt_duration."""
    trap_popsize: int = 10
    trap_maxiter: int = 12
    trap_nm_iter: int = 40
    table_popsize: int = 5
    table_maxiter: int = 20
    table_nm_iter: int = 60
    range_loads: int = 5
    """Loads across the training range in the whole-range objective."""
    min_frequency: float = 400.0
    """Lowest cycle frequency the optimisers try [Hz] (slower drives are far from the
    optimum at every load)."""
    seed: int = 0

    @classmethod
    def quick(cls) -> Budget:
        """A tiny budget for tests."""
        return cls(opt_duration=0.004, trap_popsize=4, trap_maxiter=2, trap_nm_iter=5,
                   table_popsize=2, table_maxiter=2, table_nm_iter=5, range_loads=2)


@dataclass
class SweepSettings:
    """Everything a baseline sweep depends on (the cache key)."""

    loads: tuple
    direction: str
    load_range: tuple = (0.0, 6.0)
    limits: DriverLimits = field(default_factory=DriverLimits)
    duration: float = 0.02
    """Evaluation run [s] (the env's episode duration)."""
    measure_from: float = 0.5
    """Evaluation window start as a fraction of the run."""
    waveform_samples: int = 16
    friction: str = DEFAULT_FRICTION
    dt: float = DEFAULT_DT
    budget: Budget = field(default_factory=Budget)

    def key(self, params: MotorParams) -> str:
        blob = json.dumps({
            "v": CACHE_VERSION,
            "params": {f.name: getattr(params, f.name) for f in dataclasses.fields(params)
                       if f.name not in ("provenance",)},
            "settings": dataclasses.asdict(self),
        }, sort_keys=True, default=float)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- the sweep


def compute_sweep(params: MotorParams, s: SweepSettings, log=print) -> dict:
    """Build and evaluate every baseline of :data:`REGISTRY` at every load of ``s`` (one
    direction)."""
    t0 = time.time()
    ctx = SweepContext(params, s, log)
    loads = ctx.loads
    lim = s.limits
    log(f"baselines ({s.direction}): loads {loads}")
    specs = {name: ctx.get(name) for name in BASELINES}
    # final evaluation of everything at the env's episode settings, in one batch
    flat = [(name, i) for name in BASELINES for i in range(len(loads))]
    res = evaluate_specs(params, [specs[n][i] for n, i in flat],
                         np.array([loads[i] for _, i in flat]), s,
                         duration=s.duration, measure_from=s.measure_from)
    slew = lim.slew_rate(params)
    rows = metrics_rows(res, [loads[i] for _, i in flat], lim, slew)
    out = {"direction": s.direction, "loads": loads, "settings": _jsonable(s),
           "slew_rate_v_per_s": slew, "baselines": {}}
    for j, (name, i) in enumerate(flat):
        row = rows[j]
        row["drive"] = specs[name][i].to_dict()
        out["baselines"].setdefault(name, []).append(row)
    out["optimisation"] = {**ctx.optimisation, "range_loads": ctx.range_loads}
    out["seconds"] = time.time() - t0
    log(f"baselines ({s.direction}) done in {out['seconds']:.1f} s")
    return out


def _jsonable(s: SweepSettings) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(s), default=float))


def cache_dir() -> Path:
    return Path(os.environ.get("PIEZO_BASELINE_CACHE", "runs/baseline_cache"))


def baseline_sweep(params: MotorParams, s: SweepSettings, *, cache: bool = True,
                   log=print) -> dict:
    """:func:`compute_sweep`, cached as JSON under :func:`cache_dir` by its settings."""
    path = cache_dir() / f"{s.direction}-{s.key(params)}.json"
    if cache and path.exists():
        try:
            data = json.loads(path.read_text())
            log(f"baselines ({s.direction}): cached {path}")
            return data
        except (OSError, json.JSONDecodeError):
            log(f"baselines: ignoring unreadable cache {path}")
    data = compute_sweep(params, s, log=log)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(path)
    return data


def _sweep_worker(args):
    params, s = args
    return baseline_sweep(params, s, log=print)


def baseline_sweeps(params: MotorParams, settings: list[SweepSettings], *, cache=True,
                    log=print, processes: int | None = None) -> list[dict]:
    """Several sweeps (e.g. lift and lower), in parallel processes when not cached."""
    todo = [i for i, s in enumerate(settings)
            if not (cache and (cache_dir() / f"{s.direction}-{s.key(params)}.json").exists())]
    nproc = processes if processes is not None else min(len(todo), os.cpu_count() or 1)
    if len(todo) > 1 and nproc > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(nproc, mp_context=mp.get_context("spawn")) as ex:
            list(ex.map(_sweep_worker, [(params, settings[i]) for i in todo]))
    return [baseline_sweep(params, s, cache=cache, log=log) for s in settings]


def main(argv=None):
    """python -m agents.openloop.baselines [--loads 0:7:8] [--direction both] [--quick]"""
    import argparse

    from piezo_env.physics.params import calibrated_params

    ap = argparse.ArgumentParser(description="Optimise and evaluate the open-loop baselines")
    ap.add_argument("--loads", default="0:7:8")
    ap.add_argument("--direction", default="both", choices=["lift", "lower", "both"])
    ap.add_argument("--quick", action="store_true", help="tiny optimisation budget")
    ap.add_argument("--no-cache", action="store_true")
    a = ap.parse_args(argv)
    lo, hi, n = a.loads.split(":")
    loads = tuple(np.linspace(float(lo), float(hi), int(n)).tolist())
    dirs = ["lift", "lower"] if a.direction == "both" else [a.direction]
    budget = Budget.quick() if a.quick else Budget()
    settings = [SweepSettings(loads=loads, direction=d, budget=budget) for d in dirs]
    for data in baseline_sweeps(calibrated_params(), settings, cache=not a.no_cache):
        print(f"\n{data['direction']}: speed [mm/s] at loads {data['loads']}")
        for name, rows in data["baselines"].items():
            print(f"  {name:16s}", " ".join(f"{r['speed_mm_s']:6.2f}" for r in rows))


if __name__ == "__main__":
    main()
