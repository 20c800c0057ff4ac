"""Engineered open-loop drives, run on the batched physics core under the env's driver limits.

Baselines (every one limited exactly like the env: voltages clipped to
[voltage_min, voltage_max], slew |dV/dt| <= current_limit / channel_capacitance applied as a
rate limiter on the sampled channel voltages, cycle frequency <= max_frequency):

* ``paper``: the paper's trapezoid, 24 V, 925 Hz, 90 deg between the stacks, quarter ramps.
* ``sinusoid``: the same drive with a raised-cosine shape (0-24 V, 925 Hz, 90 deg).
* ``tuned``: the trapezoid with frequency, ramp fraction and stack phase shift optimised per
  load (scipy differential evolution, then Nelder-Mead). The ramp is kept at or above the
  slew limit's minimum (24 V f / slew <= ramp fraction), so the trapezoid is never clipped.
* ``optimised_range``: one open-loop waveform table (``waveform_samples`` samples from a
  clipped Fourier series of three harmonics) plus frequency and phase shift, optimised for
  the mean speed over the whole training load range.
* ``optimised``: the same, optimised per load (started from the range optimum and from the
  tuned trapezoid's Fourier fit; the final choice per load also considers every load's
  optimum, the range optimum and the tuned trapezoids sampled as tables, so it is at
  least as good as each of them at that load; a trapezoid with plateaus shorter than a
  table sample is not exactly a 16-sample table, so the tuned trapezoid can stay a few
  hundredths of a mm/s ahead).

Many candidate drives are evaluated as many motors of one batched physics run: the
voltages are precomputed per motor and stepped through the same :class:`MotorTables` that
:func:`piezo_env.physics.simulate` uses. Several scipy optimisers (one per load and
direction) run in lock-step threads, so their objective calls are gathered into one
batched run per round. Results are cached as JSON, keyed by everything they depend on.

Speed is measured as the env's evaluation measures it: the mean rod speed along the task
direction over the last whole cycles within the second half of the episode.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.optimize

from piezo_env.physics import (
    DEFAULT_DT,
    MotorParams,
    Sinusoid,
    Trapezoid,
    WaveformTable,
    channels_to_electrodes,
    electrodes_to_channels,
    motor_tables,
    rollout,
)
from piezo_env.physics.driver import DriverLimits, sample_drives

CACHE_VERSION = 6
"""Bump when the meaning of a cached result changes."""
CHUNK = 512
"""Motors per batched physics run (the step is fastest per motor around this size)."""
BASELINES = ("paper", "sinusoid", "tuned", "optimised_range", "optimised")
"""Baseline names, in table order."""
LABELS = {
    "paper": "paper trapezoid",
    "sinusoid": "sinusoid",
    "tuned": "tuned trapezoid",
    "optimised_range": "optimised waveform (whole range)",
    "optimised": "optimised waveform (per load)",
}


# --------------------------------------------------------------------------- drive specs


@dataclass(frozen=True)
class DriveSpec:
    """A serialisable open-loop drive: a unit shape on the four channels with phase shifts."""

    kind: str
    """'trapezoid', 'sinusoid' or 'table'."""
    frequency: float
    """Cycle frequency [Hz]."""
    phase_shift_deg: float = 90.0
    """Lag of the lower stack behind the upper [deg] (reversed when lowering)."""
    pair_shift_deg: float = 180.0
    """Lag of pair B behind pair A [deg]."""
    ramp_fraction: float = 0.25
    """Trapezoid ramps, fraction of a cycle."""
    samples: tuple = ()
    """Table voltages [V] of one cycle (kind 'table')."""

    def to_drive(self, direction: str, limits: DriverLimits):
        """The physics-core drive object."""
        common = dict(frequency=self.frequency, phase_shift_deg=self.phase_shift_deg,
                      pair_shift_deg=self.pair_shift_deg, direction=direction)
        if self.kind == "trapezoid":
            return Trapezoid(**common, amplitude=limits.span, offset=limits.voltage_min,
                             ramp_fraction=self.ramp_fraction)
        if self.kind == "sinusoid":
            return Sinusoid(**common, amplitude=limits.span, offset=limits.voltage_min)
        if self.kind == "table":
            return WaveformTable(**common, samples=np.asarray(self.samples, float))
        raise ValueError(f"unknown drive kind {self.kind!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["samples"] = [float(x) for x in self.samples]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DriveSpec:
        d = dict(d)
        d["samples"] = tuple(d.get("samples", ()))
        return cls(**d)


PAPER = DriveSpec("trapezoid", 925.0, 90.0, 180.0, 0.25)
SINUSOID = DriveSpec("sinusoid", 925.0, 90.0, 180.0)


def drive_voltages(specs, direction: str, limits: DriverLimits, params: MotorParams,
                   n_steps: int, dt: float = DEFAULT_DT) -> np.ndarray:
    """Channel voltages (n_steps + 1, M, 4) [V] at t = k dt of M drives through the driver
    (clipped, slew-limited, from 0 V as the env starts)."""
    return sample_drives([s.to_drive(direction, limits) for s in specs], limits, params,
                         n_steps, dt)


# --------------------------------------------------------------------------- batched runs


@dataclass
class BatchResult:
    """Per-motor measurements of a batched run (all (M,) unless noted)."""

    speed: np.ndarray
    """Mean rod speed along the task direction over the window [m/s]."""
    electrical_power: np.ndarray
    """Mean electrical input power over the window [W]."""
    mechanical_power: np.ndarray
    """Mean L0 * (upward rod velocity) over the window [W]."""
    peak_current: np.ndarray
    """Peak |channel current| over the window [A] (two electrodes per channel)."""
    peak_slew: np.ndarray
    """Peak |dV/dt| of the applied channel voltages over the window [V/s]."""
    t: np.ndarray | None = None
    """Record times (T,) [s] when recorded."""
    rod_x: np.ndarray | None = None
    """Rod position (T, M) [m] when recorded."""
    tip: np.ndarray | None = None
    """Tip (axial, transverse) of every leg (T, M, 4, 2) [m] when recorded."""


def run_batch(params: MotorParams, voltages: np.ndarray, loads, direction: str,
              window_start, *, dt: float = DEFAULT_DT, friction: str = "slip",
              record: bool = False) -> BatchResult:
    """Run M motors under precomputed channel voltages (T+1, M, 4) with the physics core's
    model and step (the same as :func:`simulate`). Measurement per motor over
    [window_start_i, T dt]."""
    n1, m, _ = voltages.shape
    n_steps = n1 - 1
    loads = np.broadcast_to(np.asarray(loads, float), (m,))
    t_end = n_steps * dt
    w0 = np.broadcast_to(np.asarray(window_start, float), (m,))
    if np.any(w0 < 0) or np.any(w0 >= t_end):
        raise ValueError("the measurement window must lie inside the run")
    parts = []
    for lo in range(0, m, CHUNK):
        sl = slice(lo, min(m, lo + CHUNK))
        parts.append(_run_chunk(params, voltages[:, sl], loads[sl], direction, w0[sl], dt,
                                friction, record))
    cat = {k: (np.concatenate([getattr(p, k) for p in parts], axis=-1 if k == "rod_x" else 0)
               if getattr(parts[0], k) is not None else None)
           for k in ("speed", "electrical_power", "mechanical_power", "peak_current",
                     "peak_slew")}
    res = BatchResult(**cat)
    if record:
        res.t = parts[0].t
        res.rod_x = np.concatenate([p.rod_x for p in parts], axis=1)
        res.tip = np.concatenate([p.tip for p in parts], axis=1)
    return res


def _run_chunk(params, volts, loads, direction, w0, dt, friction, record, backend=None):
    tables = motor_tables(params, float(dt), friction)
    n1, m, _ = volts.shape
    cond = tables.conditions(m, loads, direction)
    state = tables.initial_state(m)
    fields = ("rod_x", "electrical_power", "mechanical_power", "current")
    res = rollout(tables, state, channels_to_electrodes(volts), cond, backend=backend,
                  record_every=1, fields=fields + (("tip",) if record else ()))
    r = res.records
    t = np.arange(n1) * dt
    k0 = np.floor(w0 / dt + 1e-9).astype(int)  # window starts inside step k0 -> k0+1
    frac = w0 / dt - k0
    sign = 1.0 if direction == "lift" else -1.0
    # weight of each step (k-1 -> k, row k-1 of the records) inside the window, partial
    # for the first
    steps = np.arange(n1 - 1)[:, None]
    wgt = np.where(steps > k0, 1.0, np.where(steps == k0, 1.0 - frac, 0.0))  # (T, M)
    x = np.concatenate([np.zeros((1, m)), r["rod_x"]])  # (T+1, M), x(0) = 0
    cols = np.arange(m)
    x_start = x[k0, cols] + frac * (x[k0 + 1, cols] - x[k0, cols])
    ich = np.abs(electrodes_to_channels(r["current"])).max(axis=2)  # (T, M)
    peak_i = np.where(wgt > 0, ich, 0.0).max(axis=0)
    span = t[-1] - w0
    steps_in = span / dt
    dv = np.abs(np.diff(volts, axis=0)) / dt  # (T, M, 4)
    peak_slew = (dv.max(axis=2) * (steps >= k0[None, :])).max(axis=0)
    res = BatchResult(
        speed=sign * (res.state.rod_x - x_start) / span,
        electrical_power=(wgt * r["electrical_power"]).sum(axis=0) / steps_in,
        mechanical_power=(wgt * r["mechanical_power"]).sum(axis=0) / steps_in,
        peak_current=peak_i,
        peak_slew=peak_slew,
    )
    if record:
        tips = np.concatenate([np.zeros((1, m, 4, 2)), r["tip"]])
        res.t, res.rod_x, res.tip = t, x, tips
    return res


def periodic_window(frequency, duration: float, measure_from: float = 0.5) -> np.ndarray:
    """Start of the last whole cycles inside [measure_from * duration, duration]."""
    f = np.asarray(frequency, float)
    n = np.floor((1.0 - measure_from) * duration * f + 1e-9)
    start = duration - np.maximum(n, 1.0) / f
    # a cycle longer than the window: measure over the window itself
    return np.where(n >= 1, start, measure_from * duration)


def metrics_rows(res: BatchResult, loads, limits: DriverLimits, slew_rate: float) -> list[dict]:
    """Per-motor result rows. current_limit_use: peak C |dV/dt| / current_limit of the
    applied voltages (the quantity the driver limits, <= 1); peak_current_a: the peak
    channel current the physics reports (it includes the motional current)."""
    rows = []
    for i, load in enumerate(np.broadcast_to(np.asarray(loads, float), res.speed.shape)):
        p_el = float(res.electrical_power[i])
        p_m = float(res.mechanical_power[i])
        rows.append({
            "load_n": float(load),
            "speed_mm_s": float(res.speed[i] * 1e3),
            "electrical_power_w": p_el,
            "mechanical_power_w": p_m,
            "efficiency": p_m / p_el if p_el > 0 else float("nan"),
            "current_limit_use": float(res.peak_slew[i] / slew_rate),
            "peak_current_a": float(res.peak_current[i]),
        })
    return rows


# --------------------------------------------------------------------------- lock-step optimisers


class Lockstep:
    """Run several scipy optimisers in threads; gather their objective calls into batches.

    ``batch_fn({job: X (S, n)}) -> {job: values (S,)}`` evaluates every pending request at
    once. Each job is a callable taking ``(obj_vec, obj_scalar)`` and returning a result.
    """

    def __init__(self, batch_fn):
        self.batch_fn = batch_fn
        self.rounds = 0
        self.evaluations = 0

    def run(self, jobs: list) -> list:
        n = len(jobs)
        cond = threading.Condition()
        pending: dict[int, np.ndarray] = {}
        results: dict[int, np.ndarray] = {}
        done: set[int] = set()
        outputs: list = [None] * n
        errors: list = []

        def ask(i, X):
            with cond:
                pending[i] = X
                cond.notify_all()
                while i not in results:
                    cond.wait()
                val = results.pop(i)
            if val is None:
                raise RuntimeError("batched evaluation failed")
            return val

        def worker(i):
            def obj_vec(x):  # scipy's vectorised form: x (n, S) -> (S,)
                return ask(i, np.atleast_2d(np.asarray(x, float).T))

            def obj_scalar(x):
                return float(ask(i, np.asarray(x, float)[None, :])[0])

            try:
                outputs[i] = jobs[i](obj_vec, obj_scalar)
            except BaseException as e:  # noqa: BLE001 - re-raised in the main thread
                errors.append(e)
            finally:
                with cond:
                    done.add(i)
                    cond.notify_all()

        threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(n)]
        for th in threads:
            th.start()
        while True:
            with cond:
                while len(pending) + len(done) < n:
                    cond.wait()
                if not pending:
                    break
                batch = dict(pending)
                pending.clear()
            try:
                vals = self.batch_fn(batch)
            except BaseException as e:  # stop every optimiser: each ask() raises
                errors.append(e)
                vals = {i: None for i in batch}
            self.rounds += 1
            self.evaluations += sum(len(X) for X in batch.values())
            with cond:
                results.update(vals)
                cond.notify_all()
        for th in threads:
            th.join()
        if errors:
            raise errors[0]
        return outputs


# --------------------------------------------------------------------------- parametrisations


HARMONICS = 3


def trapezoid_spec(x, limits: DriverLimits, params: MotorParams) -> DriveSpec:
    """x = (frequency [Hz], u in [0, 1], phase [deg]); the ramp fraction runs from the slew
    limit's minimum (u = 0) to 0.5 (u = 1)."""
    f, u, ph = float(x[0]), float(np.clip(x[1], 0, 1)), float(x[2])
    r_min = min(0.5, limits.span * f / limits.slew_rate(params) * (1 + 1e-6))
    r_min = max(r_min, 0.02)
    return DriveSpec("trapezoid", f, ph, 180.0, min(0.5, r_min + u * (0.5 - r_min)))


def trapezoid_x(spec: DriveSpec, limits: DriverLimits, params: MotorParams) -> np.ndarray:
    r_min = min(0.5, limits.span * spec.frequency / limits.slew_rate(params) * (1 + 1e-6))
    r_min = max(r_min, 0.02)
    u = 0.0 if r_min >= 0.5 else (spec.ramp_fraction - r_min) / (0.5 - r_min)
    return np.array([spec.frequency, float(np.clip(u, 0, 1)), spec.phase_shift_deg])


def trapezoid_bounds(limits: DriverLimits, f_min: float):
    return [(f_min, limits.max_frequency), (0.0, 1.0), (0.0, 180.0)]


def fourier_table(coef, k: int, limits: DriverLimits) -> np.ndarray:
    """Table of k samples: clip(c0 + a1 cos + sum_{n>=2} (a_n cos + b_n sin), range)."""
    c0, a1 = coef[0], coef[1]
    ph = 2 * np.pi * np.arange(k) / k
    v = c0 + a1 * np.cos(ph)
    rest = coef[2:]
    for n in range(2, HARMONICS + 1):
        a, b = rest[2 * (n - 2)], rest[2 * (n - 2) + 1]
        v = v + a * np.cos(n * ph) + b * np.sin(n * ph)
    return np.clip(v, limits.voltage_min, limits.voltage_max)


def table_spec(x, limits: DriverLimits, k: int) -> DriveSpec:
    """x = (frequency, phase, c0, a1, a2, b2, a3, b3) -> a table drive."""
    return DriveSpec("table", float(x[0]), float(x[1]), 180.0, 0.25,
                     tuple(float(v) for v in fourier_table(x[2:], k, limits)))


def table_bounds(limits: DriverLimits, f_min: float):
    s = limits.span
    c = [(limits.voltage_min - 0.5 * s, limits.voltage_max + 0.5 * s), (0.0, 1.5 * s)]
    for n in range(2, HARMONICS + 1):
        c += [(-s / n, s / n)] * 2
    return [(f_min, limits.max_frequency), (0.0, 180.0)] + c


def fit_table_x(spec: DriveSpec, direction: str, limits: DriverLimits, k: int) -> np.ndarray:
    """Least-squares Fourier parameters approximating a drive's unit shape (for a start)."""
    drv = spec.to_drive(direction, limits)
    # a table's phase is arbitrary: shift the shape so its fundamental is a cosine
    phi = np.arange(256) / 256
    v = np.clip(drv.voltage(phi), limits.voltage_min, limits.voltage_max)
    c1 = np.exp(-2j * np.pi * phi) @ v
    shift = np.angle(c1) / (2 * np.pi)
    v = np.clip(drv.voltage(np.mod(phi + shift, 1.0)), limits.voltage_min, limits.voltage_max)
    cols = [np.ones_like(phi), np.cos(2 * np.pi * phi)]
    for n in range(2, HARMONICS + 1):
        cols += [np.cos(2 * np.pi * n * phi), np.sin(2 * np.pi * n * phi)]
    coef, *_ = np.linalg.lstsq(np.stack(cols, 1), v, rcond=None)
    x = np.concatenate([[spec.frequency, spec.phase_shift_deg], coef])
    b = np.array(table_bounds(limits, 1.0))
    return np.clip(x, b[:, 0], b[:, 1])


# --------------------------------------------------------------------------- the sweep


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
    friction: str = "slip"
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


def _evaluate_specs(params, specs, loads, s: SweepSettings, *, duration, measure_from,
                    record=False) -> BatchResult:
    n_steps = int(round(duration / s.dt))
    volts = drive_voltages(specs, s.direction, s.limits, params, n_steps, s.dt)
    w0 = periodic_window([sp.frequency for sp in specs], n_steps * s.dt, measure_from)
    return run_batch(params, volts, loads, s.direction, w0, dt=s.dt, friction=s.friction,
                     record=record)


def _optimise(params, s: SweepSettings, kind: str, problems: list[dict], log) -> list[dict]:
    """Optimise one parametrisation for several problems in lock-step.

    Each problem: {'loads': [...], 'x0': [start points]}. Returns per problem
    {'x': best x, 'value': mean speed [mm/s] at the optimisation settings}."""
    b = s.budget
    k = s.waveform_samples
    if kind == "trapezoid":
        bounds = trapezoid_bounds(s.limits, b.min_frequency)

        def to_spec(x):
            return trapezoid_spec(x, s.limits, params)

        popsize, maxiter, nm_iter = b.trap_popsize, b.trap_maxiter, b.trap_nm_iter
    else:
        bounds = table_bounds(s.limits, b.min_frequency)

        def to_spec(x):
            return table_spec(x, s.limits, k)

        popsize, maxiter, nm_iter = b.table_popsize, b.table_maxiter, b.table_nm_iter
    lo = np.array([bb[0] for bb in bounds])
    hi = np.array([bb[1] for bb in bounds])

    def batch_fn(batch):
        specs, loads, owner = [], [], []
        for i, X in batch.items():
            for j, x in enumerate(X):
                x = np.clip(x, lo, hi)
                for load in problems[i]["loads"]:
                    specs.append(to_spec(x))
                    loads.append(load)
                    owner.append((i, j))
        res = _evaluate_specs(params, specs, np.array(loads), s, duration=b.opt_duration,
                              measure_from=b.opt_measure_from)
        out = {i: np.zeros(len(X)) for i, X in batch.items()}
        cnt = {i: np.zeros(len(X)) for i, X in batch.items()}
        for (i, j), v in zip(owner, res.speed * 1e3, strict=True):
            out[i][j] += v
            cnt[i][j] += 1
        return {i: -(out[i] / cnt[i]) for i in out}  # minimise minus the mean speed

    rng = np.random.default_rng(b.seed)

    def job_for(p):
        # each problem's own generator, drawn here in problem order: the jobs run in
        # threads, whose order of drawing from a shared generator would vary run to run
        prng = np.random.default_rng(rng.integers(2**31))

        def job(obj_vec, obj_scalar):
            n = len(bounds)
            pop = max(5, popsize * n)
            init = _qmc_init(prng, pop, lo, hi)
            starts = [np.clip(np.asarray(x0, float), lo, hi) for x0 in p.get("x0", [])]
            for j, x0 in enumerate(starts[:pop]):
                init[j] = x0
            de = scipy.optimize.differential_evolution(
                obj_vec, bounds, init=init, maxiter=maxiter, polish=False, tol=0.0,
                vectorized=True, updating="deferred", seed=int(prng.integers(2**31)),
                mutation=(0.5, 1.0), recombination=0.7)
            nm = scipy.optimize.minimize(
                obj_scalar, de.x, method="Nelder-Mead", bounds=bounds,
                options={"maxiter": nm_iter, "xatol": 1e-3, "fatol": 1e-3,
                         "initial_simplex": _simplex(de.x, lo, hi)})
            best = nm if nm.fun <= de.fun else de
            return {"x": np.clip(best.x, lo, hi).tolist(), "value": float(-best.fun)}
        return job

    t0 = time.time()
    ls = Lockstep(batch_fn)
    out = ls.run([job_for(p) for p in problems])
    log(f"  {kind}: {len(problems)} problem(s), {ls.rounds} rounds, "
        f"{ls.evaluations} candidates, {time.time() - t0:.1f} s")
    return out


def _simplex(x, lo, hi, frac=0.05):
    n = len(x)
    sim = np.tile(x, (n + 1, 1))
    for i in range(n):
        d = frac * (hi[i] - lo[i])
        sim[i + 1, i] = x[i] + d if x[i] + d <= hi[i] else x[i] - d
    return sim


def _qmc_init(rng, n, lo, hi):
    """Latin hypercube start population."""
    d = len(lo)
    u = (rng.permuted(np.tile(np.arange(n), (d, 1)), axis=1).T + rng.random((n, d))) / n
    return lo + u * (hi - lo)



def compute_sweep(params: MotorParams, s: SweepSettings, log=print) -> dict:
    """Optimise and evaluate every baseline at every load of ``s`` (one direction)."""
    t0 = time.time()
    loads = [float(x) for x in s.loads]
    lim = s.limits
    log(f"baselines ({s.direction}): loads {loads}")
    # tuned trapezoid per load
    x_paper = trapezoid_x(PAPER, lim, params)
    tuned = _optimise(params, s, "trapezoid",
                      [{"loads": [L], "x0": [x_paper]} for L in loads], log)
    tuned_specs = [trapezoid_spec(r["x"], lim, params) for r in tuned]
    # optimised table over the whole range (started from the tuned trapezoids' fits)
    rl = np.linspace(s.load_range[0], s.load_range[1], s.budget.range_loads).tolist()
    k = s.waveform_samples
    starts = [fit_table_x(sp, s.direction, lim, k) for sp in tuned_specs]
    mid = int(np.argmin(np.abs(np.array(loads) - np.mean(s.load_range))))
    rng_res = _optimise(params, s, "table",
                        [{"loads": rl, "x0": [starts[mid]] + starts[:3]}], log)[0]
    # optimised table per load (started from the range optimum and the tuned fit)
    per = _optimise(params, s, "table",
                    [{"loads": [L], "x0": [rng_res["x"], starts[i]]}
                     for i, L in enumerate(loads)], log)
    range_spec = table_spec(rng_res["x"], lim, k)
    # the optimisers' runs are short: pick per load the best of every load's optimum (and
    # the starts) at the full evaluation settings, so a load never gets a worse drive
    # than one found for its neighbour or than its own start
    tuned_specs = _select(params, s, loads, tuned_specs + [PAPER])
    sampled = [sampled_table(sp, lim, k) for sp in tuned_specs]  # tuned trapezoids as tables
    range_spec = _select_range(params, s, rl, [range_spec] + sampled)
    per_specs = _select(params, s, loads, [table_spec(r["x"], lim, k) for r in per]
                        + [range_spec] + [table_spec(x, lim, k) for x in starts] + sampled)
    specs = {
        "paper": [PAPER] * len(loads),
        "sinusoid": [SINUSOID] * len(loads),
        "tuned": tuned_specs,
        "optimised_range": [range_spec] * len(loads),
        "optimised": per_specs,
    }
    # final evaluation of everything at the env's episode settings, in one batch
    flat = [(name, i) for name in BASELINES for i in range(len(loads))]
    res = _evaluate_specs(params, [specs[n][i] for n, i in flat],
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
    out["optimisation"] = {"tuned": tuned, "optimised_range": rng_res, "optimised": per,
                           "range_loads": rl}
    out["seconds"] = time.time() - t0
    log(f"baselines ({s.direction}) done in {out['seconds']:.1f} s")
    return out


def _select(params, s: SweepSettings, loads, candidates: list[DriveSpec]) -> list[DriveSpec]:
    """Per load, the fastest of ``candidates`` at the evaluation settings."""
    uniq = list({json.dumps(c.to_dict(), sort_keys=True): c for c in candidates}.values())
    flat = [(i, c) for i in range(len(loads)) for c in range(len(uniq))]
    res = _evaluate_specs(params, [uniq[c] for _, c in flat],
                          np.array([loads[i] for i, _ in flat]), s,
                          duration=s.duration, measure_from=s.measure_from)
    sp = res.speed.reshape(len(loads), len(uniq))
    return [uniq[int(np.argmax(sp[i]))] for i in range(len(loads))]


def _select_range(params, s: SweepSettings, range_loads, candidates) -> DriveSpec:
    """The candidate with the highest mean speed over the range's loads."""
    flat = [(i, c) for i in range(len(range_loads)) for c in range(len(candidates))]
    res = _evaluate_specs(params, [candidates[c] for _, c in flat],
                          np.array([range_loads[i] for i, _ in flat]), s,
                          duration=s.duration, measure_from=s.measure_from)
    sp = res.speed.reshape(len(range_loads), len(candidates)).mean(axis=0)
    return candidates[int(np.argmax(sp))]


def sampled_table(spec: DriveSpec, limits: DriverLimits, k: int) -> DriveSpec:
    """A drive's unit shape sampled at the table's k phases, as a table drive."""
    drv = spec.to_drive("lift", limits)
    v = np.clip(drv.voltage(np.arange(k) / k), limits.voltage_min, limits.voltage_max)
    return DriveSpec("table", spec.frequency, spec.phase_shift_deg, spec.pair_shift_deg,
                     0.25, tuple(float(x) for x in v))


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
