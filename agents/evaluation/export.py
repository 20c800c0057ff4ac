"""Export a learned drive as a waveform table and replay it open-loop on the physics core.

The policy runs in the env; what the motor saw is the driver's output, the four channel
voltages at every physics step (the env ramps them linearly between its control points).
From the steady part of the episode one cycle is cut:

* waveform mode: the last drive cycle (``steps_per_cycle`` physics steps at the cycle's
  frequency), rebuilt exactly as the env plays it (table, channel lags, slew limit);
* channels mode: the period of the output (found by least mismatch between the signal
  and its shifted copy over the second half of the episode; the drive clock's period is
  among the candidates). A closed-loop policy is often only quasi-periodic: every whole
  period of the second half (and their mean) is a candidate, and the one whose open-loop
  replay comes nearest the policy's speed is exported (the spread of the candidates'
  replay speeds is reported too).

CSV (``waveform.csv``), one steady cycle per load, columns::

    direction, load_n, time_s, A_upper_v, A_lower_v, B_upper_v, B_lower_v

time runs from 0 to the cycle's period; the last row of a cycle (time = period) repeats
its first, closing it. :func:`replay` plays such a cycle periodically and open-loop with
:func:`piezo_env.physics.simulate` (``electrodes=``) at the env's physics step, through
the driver's slew limit (the closing wrap of a cut cycle may be steeper than the driver
allows), and measures the speed over the same window as the evaluation (second half of
the episode).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from piezo_env.physics import CHANNELS, PeriodicDrive, channels_to_electrodes, simulate
from piezo_env.physics.driver import rate_limit
from piezo_env.physics.friction import DEFAULT_FRICTION

__all__ = ["CSV_COLUMNS", "Cycle", "waveform_cycle_voltages", "cycle_from_waveform",
    "find_period", "channel_cycle_candidates", "dominant_harmonic", "cycle_from_channels",
    "select_cycle", "driver_output", "write_csv", "read_csv", "Replay", "replay"]

CSV_COLUMNS = ("direction", "load_n", "time_s") + tuple(f"{c}_v" for c in CHANNELS)


@dataclass
class Cycle:
    """One steady cycle of the four channel voltages."""

    direction: str
    load: float
    time: np.ndarray
    """(n + 1,) from 0 to the period [s]."""
    volts: np.ndarray
    """(n + 1, 4) [V]; the last row equals the first."""
    dt: float
    """Physics step the policy ran at [s] (the replay uses it)."""
    mismatch_v: float = 0.0
    """RMS difference between this cycle and the one before it [V] (0: exactly periodic)."""
    cycles: int = 1
    """Drive cycles in this period (more than 1 when the output repeats only every few)."""

    @property
    def period(self) -> float:
        return float(self.time[-1])

    @property
    def frequency(self) -> float:
        """1 / period [Hz]."""
        return 1.0 / self.period

    @property
    def drive_frequency(self) -> float:
        """Drive cycles per second [Hz]."""
        return self.cycles / self.period

    def voltages_at(self, t) -> np.ndarray:
        """Channel voltages (..., 4) at times t, the cycle repeated."""
        ph = np.mod(np.asarray(t, float), self.period)
        return np.stack([np.interp(ph, self.time, self.volts[:, c]) for c in range(4)], -1)


# --------------------------------------------------------------------------- trajectories


def waveform_cycle_voltages(config, action: np.ndarray, u_start: np.ndarray):
    """The env's voltages over one waveform-mode cycle: (times (S+1,), volts (S+1, 4), dt)
    from the action a (K+1,) in [-1, 1] and the outputs at the cycle start (4,), played by
    the config's driver (:class:`piezo_env.physics.driver.CyclePlayer`) as the env does."""
    player = config.player()
    a = np.clip(np.asarray(action, float), -1.0, 1.0)[None]
    volts, level, _ = player.play(a, np.asarray(u_start, float)[None].copy())
    dt = float(player.step_durations[level[0]])
    return np.arange(player.steps_per_cycle + 1) * dt, volts[:, 0], dt


def cycle_from_waveform(config, load: float, t, v, dts, actions, max_cycles: int = 8) -> Cycle:
    """Cut the steady period from a waveform-mode episode (applied voltages at every
    physics step, t (S+1,), v (S+1, 4), dts (S,), and the actions (N, K+1)): the smallest
    number m of drive cycles after which the actions repeat (least RMS difference over
    the second half of the episode), and the last m cycles' voltages."""
    spc = config.steps_per_cycle
    a = np.clip(np.asarray(actions, float), -1, 1)
    n = len(a)
    half = n // 2
    errs = []
    for m in range(1, min(max_cycles, max(1, n - half)) + 1):
        d = a[half:] - a[half - m:n - m] if half >= m else a[m:] - a[:-m]
        errs.append(float(np.sqrt(np.mean(d**2))) if len(d) else np.inf)
    errs = np.array(errs)
    # the shortest period within 0.01 (0.12 V on a 24 V range) of the best: a policy
    # that chatters from cycle to cycle is exported over its quasi-period
    m = int(np.flatnonzero(errs <= errs.min() + 0.01)[0]) + 1
    m = min(m, n)
    seg = slice(len(t) - m * spc - 1, len(t))
    tt = t[seg] - t[seg][0]
    vv = v[seg].copy()
    step = float(np.min(dts[-m * spc:]))
    if not np.allclose(dts[-m * spc:], step, rtol=1e-9):  # mixed frequencies: resample
        grid = np.append(np.arange(0.0, tt[-1] - 1e-15, step), tt[-1])
        vv = np.stack([np.interp(grid, tt, vv[:, c]) for c in range(4)], -1)
        tt = grid
    mismatch = 0.0
    if len(t) >= 2 * m * spc + 1:
        prev = v[len(t) - 2 * m * spc - 1:len(t) - m * spc]
        mismatch = float(np.sqrt(np.mean((prev - v[seg]) ** 2))) if len(prev) == len(
            v[seg]) else 0.0
    return Cycle(config.direction, float(load), tt, vv, step, mismatch, m)


def find_period(t: np.ndarray, v: np.ndarray, p_min: float, p_max: float,
                extra: tuple = ()) -> tuple[float, float]:
    """Period of a sampled multichannel signal v (T, C) at uniform times t over its last
    half: the shift P minimising the RMS of v(t) - v(t - P). Returns (P, rms mismatch [V])."""
    dt = t[1] - t[0]
    n = len(t)
    w = t >= t[0] + 0.5 * (t[-1] - t[0])
    p_max = min(p_max, 0.5 * (t[-1] - t[0]))
    cands = np.arange(max(p_min, 2 * dt), p_max, dt / 4.0)
    cands = np.concatenate([cands, [p for p in extra if p_min <= p <= p_max]])

    def mismatch(p):
        ts = t[w] - p
        ok = ts >= t[0]
        if ok.sum() < n // 8:
            return np.inf
        shifted = np.stack([np.interp(ts[ok], t, v[:, c]) for c in range(v.shape[1])], -1)
        return float(np.sqrt(np.mean((v[w][ok] - shifted) ** 2)))

    errs = np.array([mismatch(p) for p in cands])
    # the fundamental: the smallest shift within 5 % (+0.05 V) of the best mismatch
    best = errs.min()
    good = np.flatnonzero(errs <= best * 1.05 + 0.05)
    # local minimum around the first good candidate
    j = good[0]
    while j + 1 < len(errs) and errs[j + 1] < errs[j]:
        j += 1
    return float(cands[j]), float(errs[j])


def channel_cycle_candidates(config, load: float, t: np.ndarray, u: np.ndarray) -> list[Cycle]:
    """Candidate steady cycles from channels-mode outputs u (T+1, 4) at the control points
    t (T+1,) (the env ramps linearly in between): the output's period P is found, then
    every whole period of the second half of the episode (the last first) and their
    phase-folded mean are candidates."""
    p_min = 1.0 / config.max_frequency * 0.9
    p_max = 1.0 / max(config.min_frequency, 200.0)
    period, err = find_period(t, u, p_min, p_max, extra=(1.0 / config.clock_frequency,))
    t_end = t[-1]
    tt = np.arange(0.0, period + 1e-15, config.dt)
    if tt[-1] < period - 1e-12:
        tt = np.append(tt, period)
    else:
        tt[-1] = period
    out = []
    j = 1
    while t_end - j * period >= 0.5 * t_end - 1e-12 or j == 1:
        start = t_end - j * period
        vv = np.stack([np.interp(start + tt, t, u[:, c]) for c in range(4)], -1)
        vv[-1] = vv[0]  # closed: the replay's driver slew-limits the wrap
        out.append(Cycle(config.direction, float(load), tt, vv, config.dt, err))
        j += 1
    if len(out) > 1:
        mean = np.mean([c.volts for c in out], axis=0)
        out.append(Cycle(config.direction, float(load), tt, mean, config.dt, err))
    for c in out:
        c.cycles = dominant_harmonic(c.volts)
    return out


def dominant_harmonic(volts: np.ndarray) -> int:
    """Index of the strongest harmonic of one period of the four channels (1: the period
    is one drive cycle; k: it holds k cycles)."""
    v = np.asarray(volts)[:-1]
    spec = np.abs(np.fft.rfft(v - v.mean(axis=0), axis=0)) ** 2
    return int(np.argmax(spec[1:].sum(axis=1)) + 1) if len(spec) > 1 else 1


def cycle_from_channels(config, load: float, t: np.ndarray, u: np.ndarray) -> Cycle:
    """The last whole period of channels-mode outputs (see channel_cycle_candidates)."""
    return channel_cycle_candidates(config, load, t, u)[0]


def select_cycle(candidates: list[Cycle], target_speed: float, params, duration: float,
                 slew_rate: float, friction: str = DEFAULT_FRICTION) -> tuple[Cycle, np.ndarray]:
    """The candidate whose open-loop replay comes nearest ``target_speed`` [mm/s] (the
    policy's): a closed-loop policy that is only quasi-periodic holds many slightly
    different cycles. All candidates replay in one batched physics run (the model and
    step :func:`simulate` uses). Returns (the cycle, every candidate's replay speed)."""
    if len(candidates) == 1:
        return candidates[0], np.array([np.nan])
    from agents.openloop.baselines import run_batch

    c0 = candidates[0]
    n = int(round(duration / c0.dt))
    t = np.arange(n + 1) * c0.dt
    volts = np.stack([driver_output(c, t, slew_rate) for c in candidates], axis=1)
    res = run_batch(params, volts, [c0.load] * len(candidates), c0.direction,
                    0.5 * n * c0.dt, dt=c0.dt, friction=friction)
    speeds = res.speed * 1e3
    return candidates[int(np.argmin(np.abs(speeds - target_speed)))], speeds


def driver_output(cycle: Cycle, t: np.ndarray, slew_rate: float) -> np.ndarray:
    """The cycle repeated at times t, through the driver's slew limit (from its first
    value), (T, 4) [V]."""
    v = cycle.voltages_at(t)
    step = slew_rate * float(t[1] - t[0]) * (1 + 1e-9)
    return rate_limit(v, step)


# --------------------------------------------------------------------------- CSV


def write_csv(path, cycles: list[Cycle]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for c in cycles:
            for tk, vk in zip(c.time, c.volts, strict=True):
                w.writerow([c.direction, f"{c.load:g}", f"{tk:.9e}",
                            *(f"{x:.6f}" for x in vk)])
    return path


def read_csv(path, dt: dict | float | None = None) -> list[Cycle]:
    """Cycles of a waveform CSV; ``dt``: physics step per (direction, load) or one value
    (default: the CSV's own time step)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"waveform file {path} does not exist")
    rows: dict[tuple, list] = {}
    with path.open(newline="") as f:
        r = csv.DictReader(f)
        missing = set(CSV_COLUMNS) - set(r.fieldnames or ())
        if missing:
            raise ValueError(f"waveform file {path} lacks the columns {sorted(missing)}")
        for row in r:
            key = (row["direction"], float(row["load_n"]))
            rows.setdefault(key, []).append([float(row[c]) for c in CSV_COLUMNS[2:]])
    out = []
    for (d, load), data in rows.items():
        a = np.array(data)
        step = float(np.min(np.diff(a[:, 0])))
        if isinstance(dt, dict):
            step = dt.get((d, load), step)
        elif dt is not None:
            step = float(dt)
        out.append(Cycle(d, load, a[:, 0], a[:, 1:], step,
                         cycles=dominant_harmonic(a[:, 1:])))
    return out


# --------------------------------------------------------------------------- replay


@dataclass
class Replay:
    speed_mm_s: float
    electrical_power_w: float
    peak_current_a: float
    t: np.ndarray
    tip: np.ndarray
    """(T, 4, 2) tip (axial, transverse) of the four legs [m]."""
    volts: np.ndarray
    """(T, 4) channel voltages of the replay [V]."""


def replay(cycle: Cycle, params, duration: float, friction: str = DEFAULT_FRICTION,
           measure_from: float = 0.5, slew_rate: float | None = None) -> Replay:
    """Play the cycle periodically, open loop, with the physics core's simulate
    (electrodes=) at the cycle's physics step, through the driver's slew limit when
    ``slew_rate`` [V/s] is given; speed along the task direction over the last
    ``1 - measure_from`` of the run."""
    dt = cycle.dt
    n = int(round(duration / dt))
    t_all = np.arange(n + 1) * dt
    v_all = cycle.voltages_at(t_all) if slew_rate is None else driver_output(
        cycle, t_all, slew_rate)
    e_all = channels_to_electrodes(v_all)

    def electrodes(t):
        k = int(round(t / dt))
        return e_all[k][None, :]

    drive = PeriodicDrive(frequency=cycle.frequency, direction=cycle.direction)
    res = simulate(params, drive, load=[cycle.load], duration=n * dt, dt=dt,
                   direction=cycle.direction, friction=friction, electrodes=electrodes)
    t = res.t
    x = res.rod_x[:, 0]
    t0 = measure_from * t[-1]
    x0 = np.interp(t0, t, x)
    sign = 1.0 if cycle.direction == "lift" else -1.0
    speed = sign * (x[-1] - x0) / (t[-1] - t0)
    w = t > t0
    p_el = float(res.electrical_power[w, 0].mean())
    cur = res.current[w, 0] @ _channel_sum()
    return Replay(speed * 1e3, p_el, float(np.abs(cur).max()), t, res.tip[:, 0],
                  v_all[1:])


def _channel_sum() -> np.ndarray:
    m = np.zeros((8, 4))
    m[np.arange(8), [0, 1, 2, 3, 0, 1, 2, 3]] = 1.0
    return m
