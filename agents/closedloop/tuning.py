"""Tuning the PMD loops with scipy, in batches through the vector env, and the stored gains.

:func:`tune_pmd` optimises a controller's gains and limits for one task over a set of
tuning cases (loads x moves for the position task, loads x reference profiles for the
tracking task; not the held-out evaluation set). Every objective call is *one* batched run:
one sub-env per (gain set, case) in one vector env, so the whole population of a
vectorised differential evolution, or a single Nelder-Mead point, costs one episode of
lockstep physics. The search runs over log-scaled parameters within the bounds of a
:class:`Space`; the best point is never worse than the start (the untuned gains): if the
search finds nothing better, the start is returned.

Objective (lower is better):

* position: per case, cost = min(settle time, T) + T x min(1, log10(final error /
  tolerance) / 2) when the final error is outside the tolerance + ``overshoot_weight`` x
  overshoot [s], T the episode; then the median over the moves of each load, and the mean
  over the loads;
* tracking: the mean over the cases of the RMS speed error over the windows after each
  change [m/s] (+ ``ripple_weight`` x the velocity ripple).

The tuned gains live in ``configs/closedloop/<task>.yaml`` with what they were tuned on
(:func:`save_tuned`, :func:`load_tuned`); :func:`baseline` builds the stored controllers
that the evaluation uses by default.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .evaluate import TASK_IDS, move_cases, run_cases, track_cases
from .pmd import PMDController, PMDGains, PMDSpeedController, PMDSpeedGains

__all__ = [
    "CONFIG_DIR",
    "TUNING_MOVES",
    "TUNING_LOADS",
    "TUNING_PROFILES",
    "Space",
    "V_MAX_TOP",
    "POSITION_SPACE",
    "TRACKING_SPACE",
    "TuneResult",
    "tuning_cases",
    "objective",
    "tune_pmd",
    "save_tuned",
    "load_tuned",
    "load_gains",
    "baseline",
]

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "closedloop"
"""Where the tuned settings are stored (one YAML file per task)."""

TUNING_MOVES = (3e-6, 30e-6, 150e-6)
"""Move sizes the position loop is tuned on [m], each lifting and lowering."""
TUNING_LOADS = (0.0, 2.0, 4.0, 6.0)
"""Hanging weights the loops are tuned over [N]."""
TUNING_PROFILES = (
    ((2e-3, 0.5e-3, -1e-3, -4e-3), (False, True, True, False), "T1"),
    ((-1.5e-3, 1e-3, 3e-3, -0.3e-3), (True, False, False, True), "T2"),
)
"""Reference profiles the speed loop is tuned on (levels [m/s], ramps, name)."""


@dataclass(frozen=True)
class Space:
    """The searched parameters: name -> (low, high) bounds, searched in log10 where both
    bounds are > 0 and ``log`` lists the name; the other fields of the gains stay at
    their start values."""

    bounds: Mapping[str, tuple[float, float]]
    log: tuple[str, ...] = ()

    def to_unit(self, gains) -> np.ndarray:
        """The searched coordinates of ``gains`` (clipped into the bounds)."""
        out = []
        for k, (lo, hi) in self.bounds.items():
            v = float(np.clip(getattr(gains, k), lo, hi))
            out.append(math.log10(v) if k in self.log else v)
        return np.array(out)

    def search_bounds(self) -> list[tuple[float, float]]:
        return [(math.log10(lo), math.log10(hi)) if k in self.log else (lo, hi)
                for k, (lo, hi) in self.bounds.items()]

    def values(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Coordinates x (D,) or (D, S) -> parameter values (scalars or (S,))."""
        x = np.asarray(x, float)
        return {k: (10.0 ** x[j] if k in self.log else x[j])
                for j, k in enumerate(self.bounds)}


V_MAX_TOP = 9.0e-3
"""Upper bound of the searched speed limits [m/s]: the rate of the motor's top speed,
action 0.98 = 0.941 of the driver's largest rate (docs/drive_modes.md, "Near the cap"),
at the nominal 0.47 nm per microstep is 9.06 mm/s. Above that rate the slew-limited gait
collapses (1.2 mm/s at the largest rate unloaded, 0 when lifting), so a loop whose limit
lets it command the largest rate stalls on large errors."""

POSITION_SPACE = Space(
    bounds={"kp": (300.0, 8000.0), "ki": (1e4, 1e7), "kd": (0.0, 1.0), "a_max": (0.3, 1e3),
            "v_fine": (1e-5, 5e-3), "fine_window": (1e-8, 5e-6),
            "integral_zone": (3e-7, 5e-5), "v_max": (1e-3, V_MAX_TOP)},
    log=("kp", "ki", "a_max", "v_fine", "fine_window", "integral_zone", "v_max"),
)
"""The target-mode search: gains and limits (log-scaled but kd), the speed limit up to
:data:`V_MAX_TOP`."""
TRACKING_SPACE = Space(
    bounds={"kp": (0.01, 5.0), "ki": (1.0, 2e4), "ff": (0.3, 2.0), "v_max": (1e-3, V_MAX_TOP)},
    log=("kp", "ki", "v_max"),
)
"""The speed-mode search: PI gains, the feed-forward scale and the command's speed
limit."""


def tuning_cases(task: str, loads: Sequence[float] = TUNING_LOADS, moves=TUNING_MOVES,
                 profiles=TUNING_PROFILES) -> list:
    """The tuning cases of ``task``: moves x both signs x loads, or profiles x loads."""
    if task == "position":
        return move_cases(moves, loads)
    if task == "tracking":
        return track_cases(profiles, loads)
    raise ValueError(f"task must be 'position' or 'tracking', got {task!r}")


def _position_cost(rows, tolerance: float, duration: float, overshoot_weight: float):
    settle = np.array([r["settle_time_s"] for r in rows], float)
    final = np.array([r["final_error_m"] for r in rows], float)
    over = np.array([r["overshoot_m"] for r in rows], float)
    cost = np.minimum(np.where(np.isfinite(settle), settle, duration), duration)
    with np.errstate(divide="ignore", invalid="ignore"):
        miss = np.clip(np.log10(np.maximum(final, 1e-300) / tolerance) / 2.0, 0.0, 1.0)
    miss = np.where(np.isfinite(final), miss, 1.0)
    return cost + duration * miss + overshoot_weight * np.nan_to_num(over, nan=1.0)


def objective(task: str, rows: Sequence[dict], cases: Sequence, *, tolerance: float = 1e-8,
              duration: float = 0.08, overshoot_weight: float = 1e3,
              ripple_weight: float = 0.0) -> float:
    """The tuning objective of one gain set from its rows on ``cases`` (see the module)."""
    if task == "position":
        cost = _position_cost(rows, tolerance, duration, overshoot_weight)
        loads = np.array([c.load for c in cases])
        return float(np.mean([np.median(cost[loads == ld]) for ld in np.unique(loads)]))
    rms = np.array([r["rms_error_after_change_mps"] for r in rows], float)
    rip = np.array([r["velocity_ripple_mps"] for r in rows], float)
    big = 1.0  # 1 m/s: a gain set that produced no sample at all
    cost = np.nan_to_num(rms, nan=big, posinf=big) + ripple_weight * np.nan_to_num(
        rip, nan=big, posinf=big)
    return float(np.mean(cost))


@dataclass
class TuneResult:
    """The outcome of :func:`tune_pmd`."""

    task: str
    gains: object
    objective: float
    start_gains: object
    start_objective: float
    evaluations: int
    batches: int
    seconds: float
    method: str
    settings: dict = field(default_factory=dict)
    history: list = field(default_factory=list)
    """(batch, best objective so far) after every batched run."""


def _env_settings(task: str, env_id: str | None, env_kwargs: Mapping | None):
    import gymnasium as gym

    import piezo_env  # noqa: F401

    env_id = env_id or TASK_IDS[task]
    spec = gym.spec(env_id)
    kw = {**spec.kwargs, **dict(env_kwargs or {})}
    from piezo_env.config import make_config

    cfg = make_config(None, **kw)
    return env_id, cfg


def tune_pmd(task: str = "position", loads: Sequence[float] = TUNING_LOADS, *,
             cases: Sequence | None = None, start=None, space: Space | None = None,
             method: str = "de", budget: int = 20, popsize: int = 5, seed: int = 0,
             env_id: str | None = None, env_kwargs: Mapping | None = None,
             overshoot_weight: float = 1e3, ripple_weight: float = 0.0,
             verbose: bool = False) -> TuneResult:
    """Tune the PMD loop of ``task`` ('position': :class:`PMDController`, 'tracking':
    :class:`PMDSpeedController`) over ``cases`` (default :func:`tuning_cases` over
    ``loads``), starting from ``start`` (default: the dataclass defaults).

    ``method``: 'de' (scipy's differential evolution, vectorised: each generation's whole
    population is one batched run; ``budget`` = generations, ``popsize`` x parameters
    members) or 'nelder-mead' (``budget`` = objective calls, one batched run each).
    """
    from scipy import optimize

    if task not in ("position", "tracking"):
        raise ValueError(f"task must be 'position' or 'tracking', got {task!r}")
    env_id, cfg = _env_settings(task, env_id, env_kwargs)
    cases = list(tuning_cases(task, loads) if cases is None else cases)
    space = space or (POSITION_SPACE if task == "position" else TRACKING_SPACE)
    Gains = PMDGains if task == "position" else PMDSpeedGains
    Ctl = PMDController if task == "position" else PMDSpeedController
    start = Gains() if start is None else start
    from piezo_env.tasks import TASKS

    tol = getattr(TASKS[cfg.task].make_options(cfg.task_options), "tolerance", 1e-8)
    duration = cfg.episode_duration
    n_cases = len(cases)
    env_kw = dict(env_kwargs or {})
    state = {"batches": 0, "evals": 0, "best": math.inf, "history": []}

    def run(points: list[dict]) -> np.ndarray:
        """Objective of every point (name -> value) in one batched run."""
        s = len(points)
        fields = {k: np.repeat([float(p[k]) for p in points], n_cases) for k in points[0]}
        gains = start.replace(**fields)
        res = run_cases(Ctl(gains), env_id, cases * s, env_kwargs=env_kw, seed=seed)
        out = np.array([objective(task, res.rows[j * n_cases:(j + 1) * n_cases], cases,
                                  tolerance=tol, duration=duration,
                                  overshoot_weight=overshoot_weight,
                                  ripple_weight=ripple_weight) for j in range(s)])
        state["batches"] += 1
        state["evals"] += s
        state["best"] = min(state["best"], float(np.min(out)))
        state["history"].append((state["batches"], state["best"]))
        if verbose:
            print(f"batch {state['batches']}: {s} point(s), best {state['best']:.6g}",
                  flush=True)
        return out

    t0 = time.perf_counter()
    x0 = space.to_unit(start)
    start_obj = float(run([{k: float(getattr(start, k)) for k in space.bounds}])[0])
    bounds = space.search_bounds()
    if method == "de":
        def f(x):  # x: (D, S) -> (S,)
            vals = space.values(x)
            s = np.atleast_1d(next(iter(vals.values()))).size
            pts = [{k: float(np.atleast_1d(v)[j]) for k, v in vals.items()} for j in range(s)]
            return run(pts)

        res = optimize.differential_evolution(
            f, bounds, maxiter=max(1, int(budget)), popsize=max(1, int(popsize)), seed=seed,
            x0=x0, vectorized=True, updating="deferred", polish=False, tol=0.0)
        x_best, f_best = res.x, float(res.fun)
    elif method == "nelder-mead":
        lo = np.array([b[0] for b in bounds])
        hi = np.array([b[1] for b in bounds])

        def f(x):
            x = np.clip(x, lo, hi)
            return float(run([{k: float(v) for k, v in space.values(x).items()}])[0])

        res = optimize.minimize(f, x0, method="Nelder-Mead", bounds=bounds,
                                options={"maxfev": max(1, int(budget)), "xatol": 1e-3,
                                         "fatol": 0.0})
        x_best, f_best = np.clip(res.x, lo, hi), float(res.fun)
    else:
        raise ValueError(f"method must be 'de' or 'nelder-mead', got {method!r}")
    if f_best < start_obj:
        best = start.replace(**{k: float(v) for k, v in space.values(x_best).items()})
    else:
        best, f_best = start, start_obj
    settings = {"env_id": env_id, "env_kwargs": env_kw, "friction": cfg.friction,
                "microstep_table": cfg.microstep_table, "episode_duration": duration,
                "tolerance": tol, "cases": [c.as_row()["case"] for c in cases],
                "loads": sorted({float(c.load) for c in cases}), "seed": seed,
                "method": method, "budget": budget, "popsize": popsize,
                "overshoot_weight": overshoot_weight, "ripple_weight": ripple_weight,
                "space": {k: list(v) for k, v in space.bounds.items()}}
    return TuneResult(task, best, f_best, start, start_obj, state["evals"], state["batches"],
                      time.perf_counter() - t0, method, settings, state["history"])


# --- stored settings ---
def _path(task: str, path=None) -> Path:
    return Path(path) if path is not None else CONFIG_DIR / f"{task}.yaml"


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def save_tuned(result: TuneResult, path=None, extra: Mapping | None = None) -> Path:
    """Write a tuning result to ``configs/closedloop/<task>.yaml`` (or ``path``), keeping
    the other sections of an existing file (e.g. the jog heuristic's settings)."""
    import yaml

    p = _path(result.task, path)
    data = load_tuned(result.task, p) if p.exists() else {}
    data.update({
        "task": result.task,
        "controller": "PMDController" if result.task == "position" else "PMDSpeedController",
        "gains": dataclasses.asdict(result.gains),
        "objective": result.objective,
        "untuned_gains": dataclasses.asdict(result.start_gains),
        "untuned_objective": result.start_objective,
        "tuned_on": {**result.settings, "evaluations": result.evaluations,
                     "batches": result.batches, "seconds": round(result.seconds, 1)},
    })
    if extra:
        data.update(extra)
    from agents.rl.checkpoints import atomic_write

    p.parent.mkdir(parents=True, exist_ok=True)
    head = (f"# Closed-loop baseline of the {result.task} task (agents.closedloop), tuned by\n"
            "# agents.closedloop.tuning.tune_pmd; the evaluation's default controller.\n")
    text = (head + yaml.safe_dump(_plain(data), sort_keys=False)).encode()
    atomic_write(p, lambda f: f.write(text))  # the file is the old one or the new, whole
    return p


def load_tuned(task: str, path=None) -> dict:
    """The stored settings of ``task`` (the YAML file as a dict)."""
    import yaml

    p = _path(task, path)
    if not p.exists():
        raise FileNotFoundError(f"no tuned settings for task {task!r} at {p}")
    return yaml.safe_load(p.read_text()) or {}


def load_gains(task: str = "position", path=None):
    """The stored tuned gains of ``task``: PMDGains (position) or PMDSpeedGains."""
    data = load_tuned(task, path)
    Gains = PMDGains if task == "position" else PMDSpeedGains
    names = {f.name for f in dataclasses.fields(Gains)}
    return Gains(**{k: v for k, v in data["gains"].items() if k in names})


def baseline(task: str = "position", kind: str = "pmd", path=None):
    """The stored baseline controller of ``task``: a kind of
    :data:`agents.closedloop.baselines.BASELINES` ('pmd': the tuned PMD loop; for the
    position task also 'jog', :class:`~agents.closedloop.heuristics.JogMicrostep`, and
    'above', the load-aware :class:`~agents.closedloop.approach.FromAbove`), with its
    stored settings. Bind it to an env (``.bind(env)``) or hand it to
    :func:`~agents.closedloop.evaluate.run_cases`."""
    from .baselines import make

    return make(task, kind, path=path)


def main(argv=None) -> int:
    """``python -m agents.closedloop.tuning --task position --budget 25 --save``."""
    import argparse

    ap = argparse.ArgumentParser(description="Tune a PMD loop over the tuning cases and "
                                 "store the gains in configs/closedloop/<task>.yaml.")
    ap.add_argument("--task", choices=("position", "tracking"), default="position")
    ap.add_argument("--method", choices=("de", "nelder-mead"), default="de")
    ap.add_argument("--budget", type=int, default=25,
                    help="DE generations or Nelder-Mead objective calls")
    ap.add_argument("--popsize", type=int, default=5, help="DE members per parameter")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", action="store_true", help="write configs/closedloop/<task>.yaml")
    a = ap.parse_args(argv)
    r = tune_pmd(a.task, method=a.method, budget=a.budget, popsize=a.popsize, seed=a.seed,
                 verbose=True)
    print(f"untuned objective {r.start_objective:.6g}, tuned {r.objective:.6g} "
          f"({r.evaluations} gain sets in {r.batches} batches, {r.seconds:.0f} s)")
    print(r.gains)
    if a.save:
        print("saved", save_tuned(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
