"""Batched evaluation of closed-loop controllers and learned policies on the position and
tracking tasks (the figures that compare them are in :mod:`agents.closedloop.plots`).

A *case* fixes what the task would draw: :class:`MoveCase` (target displacement and
hanging weight) for ``PiezoLegsPosition-v0``, :class:`TrackCase` (the reference's segment
levels and ramps, the starting weight and its step) for ``PiezoLegsSpeed-v0``. A list of
cases runs as one vector env of one sub-env per case (:func:`run_cases`): each case is
written into its sub-env after the reset, every sub-env is stepped in lockstep for one
episode, and the task's end-of-episode metrics are read from the step info of the last
step. A controller of this package, an SB3-style model (anything with ``predict``) or a
plain callable obs (N, D) -> actions (N, 1) can be evaluated, so baselines and learned
policies are measured identically.

:data:`HELD_OUT_MOVES` x both signs x :data:`HELD_OUT_LOADS` is the fixed held-out set of
the position task (lifting = positive moves, lowering = negative moves);
:data:`HELD_OUT_PROFILES` x the loads that of the tracking task. The tuning cases
(:mod:`agents.closedloop.tuning`) are different ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .pmd import _Batched, env_core

__all__ = [
    "HELD_OUT_MOVES",
    "HELD_OUT_LOADS",
    "HELD_OUT_PROFILES",
    "POSITION_METRICS",
    "TRACKING_METRICS",
    "MoveCase",
    "TrackCase",
    "EvalResult",
    "held_out_cases",
    "move_cases",
    "track_cases",
    "track_draws",
    "as_policy",
    "observation_names",
    "run_cases",
    "evaluate_controller",
    "summarize",
    "format_rows",
]

HELD_OUT_MOVES = (1e-6, 10e-6, 100e-6, 200e-6)
"""Move sizes of the held-out position set [m]; each is run lifting (+) and lowering (-)."""
HELD_OUT_LOADS = (0.0, 2.0, 4.0, 6.0)
"""Hanging weights of the held-out sets [N]."""

POSITION_METRICS = ("settle_time_s", "overshoot_m", "final_error_m", "hold_rms_error_m",
                    "electrical_energy_j")
"""The position task's end-of-episode metrics (step info keys)."""
TRACKING_METRICS = ("rms_error_after_change_mps", "velocity_ripple_mps",
                    "electrical_energy_j")
"""The tracking task's end-of-episode metrics (step info keys)."""

TASK_IDS = {"position": "PiezoLegsPosition-v0", "tracking": "PiezoLegsSpeed-v0"}
"""The registered env of each closed-loop task."""


@dataclass(frozen=True)
class MoveCase:
    """One move of the position task: the rod goes from 0 to ``move`` [m] (> 0 lifts the
    weight, < 0 lowers it) under the hanging weight ``load`` [N]."""

    move: float
    load: float

    @property
    def label(self) -> str:
        way = "lift" if self.move > 0 else "lower"
        return f"{way} {abs(self.move) * 1e6:g} um, {self.load:g} N"

    def as_row(self) -> dict:
        return {"case": self.label, "move_m": self.move, "load_n": self.load,
                "direction": "lift" if self.move > 0 else "lower"}


@dataclass(frozen=True)
class TrackCase:
    """One episode of the tracking task: segment levels [m/s] and whether each segment is
    entered by a ramp (the task's ``segments`` of equal length), the starting weight
    ``load`` [N] and the weight steps: (fraction of the episode, new weight [N]) each (as
    many as the task's ``load_steps``)."""

    levels: tuple[float, ...]
    ramps: tuple[bool, ...]
    load: float
    load_steps: tuple[tuple[float, float], ...] = ()
    name: str = ""

    def __post_init__(self):
        if len(self.levels) != len(self.ramps):
            raise ValueError("levels and ramps must have one entry per segment")

    @property
    def label(self) -> str:
        return f"{self.name or 'profile'}, {self.load:g} N"

    def as_row(self) -> dict:
        return {"case": self.label, "profile": self.name, "load_n": self.load,
                "load_to_n": self.load_steps[0][1] if self.load_steps else self.load}

    def draws(self, episode_steps: int, segments: int, load_steps: int) -> dict[str, float]:
        """The task's per-episode draws that give this case."""
        if len(self.levels) != segments or len(self.load_steps) != load_steps:
            raise ValueError(f"{self.label}: the case has {len(self.levels)} segments and "
                             f"{len(self.load_steps)} load steps, the task {segments} and "
                             f"{load_steps}")
        out: dict[str, float] = {}
        for k, (v, r) in enumerate(zip(self.levels, self.ramps, strict=True)):
            out[f"level_{k}"] = float(v)
            out[f"ramp_{k}"] = float(bool(r))
        for j, (frac, to) in enumerate(self.load_steps):
            out[f"load_step_{j}"] = float(max(1, round(frac * episode_steps)))
            out[f"load_to_{j}"] = float(to)
        return out


HELD_OUT_PROFILES = (
    ((1e-3, 3e-3, -2e-3, 0.2e-3), (False, True, False, True), "A"),
    ((-3e-3, -0.5e-3, 2e-3, 4e-3), (True, False, True, False), "B"),
)
"""Reference profiles of the held-out tracking set: (levels [m/s], ramps, name); the
weight steps at 60 % of the episode from L to 6 N - L."""


def move_cases(moves: Sequence[float], loads: Sequence[float],
               both_signs: bool = True) -> list[MoveCase]:
    """Every move (and its negative, with ``both_signs``) under every load, loads outer."""
    ms = [m for x in moves for m in ((x, -x) if both_signs else (x,))]
    return [MoveCase(float(m), float(ld)) for ld in loads for m in ms]


def track_cases(profiles, loads: Sequence[float], step_at: float = 0.6,
                load_max: float = 6.0) -> list[TrackCase]:
    """Every profile (levels, ramps, name) under every starting load L, the weight stepping
    at ``step_at`` of the episode to load_max - L (0 N for L above load_max)."""
    return [TrackCase(tuple(lv), tuple(rp), float(ld),
                      ((step_at, max(0.0, load_max - float(ld))),), nm)
            for ld in loads for lv, rp, nm in profiles]


def held_out_cases(task: str = "position") -> list:
    """The fixed held-out set of ``task`` ('position' or 'tracking')."""
    if task == "position":
        return move_cases(HELD_OUT_MOVES, HELD_OUT_LOADS)
    if task == "tracking":
        return track_cases(HELD_OUT_PROFILES, HELD_OUT_LOADS)
    raise ValueError(f"task must be 'position' or 'tracking', got {task!r}")


@dataclass
class EvalResult:
    """Rows (one dict per case) and, when recorded, the traces (name -> (T, N) arrays;
    't' (T,) [s])."""

    cases: list
    rows: list[dict]
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    env_id: str = ""

    def column(self, key: str) -> np.ndarray:
        return np.array([r[key] for r in self.rows], float)


def as_policy(controller) -> Callable[[np.ndarray], np.ndarray]:
    """obs (N, D) -> actions (N, A) of a controller of this package, an object with an
    SB3-style ``predict`` or a callable."""
    if isinstance(controller, _Batched):
        return controller.act
    predict = getattr(controller, "predict", None)
    if callable(predict):
        return lambda obs: predict(obs, deterministic=True)[0]
    if callable(controller):
        return controller
    raise TypeError(f"cannot evaluate {type(controller).__name__}: give a controller, an "
                    "object with predict(obs, deterministic=True) or a callable")


def track_draws(task, cases) -> dict[str, np.ndarray]:
    """The tracking task's per-episode draws (name -> (len(cases),)) that give ``cases``."""
    o = task.options
    per = [c.draws(task.episode_steps, o.segments, o.load_steps) for c in cases]
    return {k: np.array([d[k] for d in per]) for k in per[0]}


def _apply_cases(core, cases) -> None:
    """Write the cases into the sub-envs just reset (loads, targets or references)."""
    task = core.task
    idx = np.arange(core.num_envs)
    if task.name == "position":
        if not all(isinstance(c, MoveCase) for c in cases):
            raise TypeError("the position task runs MoveCase cases")
        core.set_load(idx, np.array([c.load for c in cases]))
        moves = np.array([c.move for c in cases])
        if np.any(np.abs(moves) >= core.config.travel):
            raise ValueError("a move must lie within the travel")
        task.state(core).reset(idx, moves)
    elif task.name == "tracking":
        if not all(isinstance(c, TrackCase) for c in cases):
            raise TypeError("the tracking task runs TrackCase cases")
        core.set_load(idx, np.array([c.load for c in cases]))
        st = task.state(core)
        st.reset(idx, track_draws(task, cases), core.x_meas[idx])
        st.energy[idx] = 0.0
    else:
        raise ValueError(f"no cases for task {task.name!r}: the closed-loop evaluation runs "
                         "the 'position' and 'tracking' tasks")


def _metric_keys(task_name: str) -> tuple[str, ...]:
    return POSITION_METRICS if task_name == "position" else TRACKING_METRICS


def observation_names(env_id: str, env_kwargs: Mapping | None = None) -> tuple[str, ...]:
    """The observation entries of ``env_id`` built with ``env_kwargs`` (for
    :meth:`~agents.closedloop.pmd._Batched.reads`: can a controller run on that env?)."""
    import gymnasium as gym

    import piezo_env  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        return tuple(env.unwrapped.core.task.observation_names)
    finally:
        env.close()


def run_cases(controller, env_id: str, cases: Sequence, *, env_kwargs: Mapping | None = None,
              seed: int = 0, record: bool = False, env=None, dither=0.0,
              dither_seed: int = 0) -> EvalResult:
    """Run every case for one episode as one sub-env of one vector env of ``env_id``
    (``env_kwargs`` go to ``gym.make_vec``; or pass a vector env of len(cases) sub-envs as
    ``env``) under ``controller`` and return the end-of-episode metrics per case; with
    ``record`` also the traces (true rod position, action, and the task's error or
    reference and speed estimate). Position rows also hold ``settled`` (a finite settle
    time and the final error within the tolerance) and ``in_band_last_quarter`` (the
    fraction of the episode's last quarter spent within the tolerance).

    ``dither`` (scalar or one value per case, in action units, [0, 0.1]) adds uniform noise
    in +/- dither to every action, drawn from ``dither_seed``, then clips to the action
    space; a case with dither 0 gets its actions unchanged, bit for bit
    (:func:`agents.closedloop.replicas.run_replicas` uses it)."""
    import gymnasium as gym

    import piezo_env  # noqa: F401  (registers the ids)

    cases = list(cases)
    if not cases:
        raise ValueError("no cases to run")
    amp = np.broadcast_to(np.asarray(dither, float), (len(cases),)).copy()
    if not np.all(np.isfinite(amp) & (amp >= 0.0) & (amp <= 0.1)):
        raise ValueError(f"dither = {dither!r} is invalid: it must be in [0, 0.1] action "
                         "units (a scalar or one value per case)")
    noisy = amp > 0.0
    rng = np.random.default_rng(dither_seed)
    own = env is None
    if own:
        env = gym.make_vec(env_id, num_envs=len(cases), **dict(env_kwargs or {}))
    try:
        core = env_core(env)
        if core.num_envs != len(cases):
            raise ValueError(f"the env has {core.num_envs} sub-envs for {len(cases)} cases")
        env.reset(seed=seed)
        _apply_cases(core, cases)
        obs = core.observe()
        if isinstance(controller, _Batched):
            controller.bind(env)  # names, period, rate map; every env's state reset
        policy = as_policy(controller)
        dithered = bool(noisy.any())
        a_low, a_high = env.single_action_space.low, env.single_action_space.high
        keys = _metric_keys(core.task.name)
        n, steps = core.num_envs, core.episode_steps
        final = {k: np.full(n, np.nan) for k in keys}
        done = np.zeros(n, bool)
        terminated = np.zeros(n, bool)
        tol = getattr(core.task.options, "tolerance", None)
        inside = np.zeros(n)  # steps in the tolerance band over the last quarter
        quarter = steps - steps // 4
        tr: dict[str, list] = {}
        for _ in range(steps):
            a = np.asarray(policy(obs), float).reshape(n, -1)
            if dithered:
                u = rng.uniform(-1.0, 1.0, a.shape) * amp[:, None]
                a = np.where(noisy[:, None], np.clip(a + u, a_low, a_high), a)
            obs, _, term, trunc, info = env.step(a)
            if record:
                rec = {"t": core.t.copy(), "position_m": core.state.rod_x.copy(),
                       "action": a[:, 0].copy(), "load_n": core.cond.load.copy()}
                for k in ("error_m", "reference_mps", "speed_estimate_mps", "rod_speed_mps"):
                    if k in info:
                        rec[k] = np.asarray(info[k], float).copy()
                for k, v in rec.items():
                    tr.setdefault(k, []).append(np.where(done, np.nan, v))
            if tol is not None and core.steps.max() > quarter:
                inside += (np.abs(np.asarray(info["error_m"])) <= tol) & ~done
            end = (np.asarray(term) | np.asarray(trunc)) & ~done
            if end.any():
                for k in keys:
                    final[k][end] = np.asarray(info[k], float)[end]
                terminated |= np.asarray(term) & end
                done |= end
            if done.all():
                break
        trace = {k: np.asarray(v) for k, v in tr.items()}
        if "t" in trace:
            trace["t"] = np.nanmax(trace["t"], axis=1)
    finally:
        if own:
            env.close()
    rows = []
    for i, c in enumerate(cases):
        row = {**c.as_row(), **{k: float(final[k][i]) for k in keys},
               "terminated": bool(terminated[i])}
        if core.task.name == "position":
            tol = core.task.options.tolerance
            row["settled"] = bool(math.isfinite(row["settle_time_s"])
                                  and row["final_error_m"] <= tol)
            row["in_band_last_quarter"] = float(inside[i] / max(1, steps // 4))
        rows.append(row)
    return EvalResult(cases, rows, trace, env_id)


def evaluate_controller(controller=None, env_id: str | None = None,
                        cases: Sequence | None = None, **kwargs) -> list[dict]:
    """The end-of-episode metrics of ``controller`` (a controller of this package, an
    SB3-style model or a callable policy; None: the task's stored tuned PMD baseline,
    :func:`agents.closedloop.tuning.baseline`) on ``cases`` (default: the held-out set of
    the env's task) of ``env_id`` (default: the position task's id), one row per case.
    Keywords as :func:`run_cases`."""
    env_id = env_id or TASK_IDS["position"]
    task = next((t for t, i in TASK_IDS.items() if i == env_id), None)
    if cases is None:
        if task is None:
            raise ValueError(f"no held-out set for {env_id!r}: give the cases")
        cases = held_out_cases(task)
    if controller is None:
        if task is None:
            raise ValueError(f"no stored baseline for {env_id!r}: give a controller")
        from .tuning import baseline

        controller = baseline(task)
    return run_cases(controller, env_id, cases, **kwargs).rows


def summarize(rows: Sequence[dict], by: Sequence[str] = ("direction", "load_n")) -> list[dict]:
    """Rows grouped by ``by``: the median and worst of each metric, and (position) the
    fraction settled."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in by), []).append(r)
    out = []
    for key, rs in groups.items():
        s: dict[str, Any] = dict(zip(by, key, strict=True))
        s["cases"] = len(rs)
        for m in (*POSITION_METRICS, *TRACKING_METRICS):
            if m in rs[0]:
                v = np.array([r[m] for r in rs], float)
                s[m + "_median"] = float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan
                s[m + "_max"] = float(np.nanmax(v)) if np.isfinite(v).any() else math.nan
        if "settled" in rs[0]:
            s["settled_fraction"] = float(np.mean([r["settled"] for r in rs]))
        out.append(s)
    return out


def format_rows(rows: Sequence[dict]) -> str:
    """A markdown table of per-case rows (times in ms, lengths in nm, speeds in mm/s)."""
    if not rows:
        return ""
    if "settle_time_s" in rows[0]:
        head = "| case | settle [ms] | overshoot [nm] | final error [nm] | hold RMS [nm] | " \
               "energy [mJ] |"
        lines = [head, "|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(
                f"| {r['case']} | {r['settle_time_s'] * 1e3:.2f} | {r['overshoot_m'] * 1e9:.1f} "
                f"| {r['final_error_m'] * 1e9:.2f} | {r['hold_rms_error_m'] * 1e9:.2f} | "
                f"{r['electrical_energy_j'] * 1e3:.2f} |")
    else:
        head = "| case | RMS error after changes [mm/s] | ripple [mm/s] | energy [mJ] |"
        lines = [head, "|---|---|---|---|"]
        for r in rows:
            lines.append(
                f"| {r['case']} | {r['rms_error_after_change_mps'] * 1e3:.3f} | "
                f"{r['velocity_ripple_mps'] * 1e3:.3f} | {r['electrical_energy_j'] * 1e3:.2f} |")
    return "\n".join(lines)
