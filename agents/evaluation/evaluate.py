"""piezo-eval: the trained policy against every baseline over a load sweep.

    piezo-eval RUN_DIR [RUN_DIR ...] [--loads 0:7:8] [--direction lift|lower|both]
               [--seeds N] [--out DIR] [--model best|final|latest]

Each policy (deterministic, its VecNormalize statistics applied) runs one episode of its
own env per load and seed, with the load fixed and domain randomisation off (the nominal
motor the baselines run on); a policy is evaluated in the direction it was trained for.
Every baseline (:mod:`agents.openloop.baselines`) runs on the batched physics under the same
driver limits. Speeds are means over the second half of the episode. The learned drive is
exported (``waveform.csv``, :mod:`agents.evaluation.export`) and replayed open loop.

Writes to ``--out`` (default ``RUN_DIR/eval``, or ``runs/eval`` without a run):
``results.csv``, ``results.json`` (rows, column meanings, per-drive summary),
``waveform.csv`` (one steady cycle per load of the policy; ``waveform_<run>.csv`` per
policy when several runs are evaluated) and the figures
``speed_vs_load.png``, ``tip_trajectories.png``, ``channel_voltages.png`` and
``training_curve.png`` (see :mod:`agents.evaluation.plots`); prints the comparison table.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.evaluation import export
from agents.openloop import baselines as bl
from agents.rl import resolve
from agents.rl.config import ConfigError, TrainConfig
from agents.rl.train import (
    TrainError,
    latest_checkpoint,
    load_model,
    load_vecnormalize,
    read_run_config,
)

MAX_LOADS = 1000
"""Most loads a --loads sweep may hold."""
MAX_SEEDS = 1000
"""Most evaluation seeds per load."""

COLUMNS = {
    "drive": "drive name: 'ppo' (or 'ppo:<run>' for several runs) or a baseline: paper, "
             "sinusoid, tuned, optimised_range, optimised",
    "label": "readable drive name",
    "direction": "'lift' (weight moved up) or 'lower' (moved down)",
    "load_n": "hanging weight L0 [N]",
    "seeds": "evaluation episodes averaged (policy: one per seed; open-loop baselines on "
             "the deterministic nominal motor: 1)",
    "speed_mm_s": "rod speed along the task direction, mean over the second half of the "
                  "episode, mean over seeds [mm/s]",
    "speed_std_mm_s": "standard deviation of speed_mm_s over seeds [mm/s]",
    "speed_min_mm_s": "lowest speed over seeds [mm/s]",
    "speed_max_mm_s": "highest speed over seeds [mm/s]",
    "electrical_power_w": "electrical input power, mean over the same window [W]",
    "mechanical_power_w": "L0 times the upward rod speed [W] (negative when lowering)",
    "efficiency": "mechanical_power_w / electrical_power_w when lifting (NaN when lowering)",
    "current_limit_use": "peak channel capacitance * |dV/dt| / current_limit of the applied "
                         "voltages over the window (1: the driver's slew limit is reached)",
    "peak_current_a": "peak |channel current| from the physics over the window [A] "
                      "(policy: of its exported cycle replayed; includes the motional part)",
    "frequency_hz": "drive cycle frequency [Hz] (policy: of its exported cycle)",
    "replay_speed_mm_s": "policy only: speed of its exported cycle replayed open loop on the "
                         "physics core [mm/s]",
    "replay_error_pct": "policy only: 100 * (replay - policy) / |policy| [%]",
    "export_cycles": "policy only: drive cycles in the exported period (1 unless the "
                     "policy's output repeats only every few cycles)",
    "export_mismatch_v": "policy only: RMS difference [V] between the exported period and "
                         "the one before it (0: the policy's output is exactly periodic)",
    "export_candidates": "policy only: candidate cycles cut from a quasi-periodic "
                         "output (0: the output is periodic, one cycle)",
    "replay_spread_mm_s": "policy only: range of the candidate cycles' replay speeds "
                          "[mm/s]; the exported one replays nearest the policy's speed",
    "stall_load_n": "per drive and direction: load at which the lifting speed reaches 0 "
                    "(linear interpolation over the sweep; extrapolated from the two "
                    "heaviest loads when still lifting there); NaN when lowering",
    "stall_extrapolated": "true when stall_load_n lies beyond the sweep",
}
POLICY_INFO_KEYS = ("rod_speed_mps", "electrical_power_w", "time_s")


class EvalError(RuntimeError):
    pass


class LoadsError(EvalError, ValueError):
    """A --loads value outside the allowed format or range."""


# --------------------------------------------------------------------------- policies


@dataclass
class PolicyRun:
    """A trained run to evaluate."""

    name: str
    run: Path
    cfg: TrainConfig
    model_path: Path
    norm_path: Path | None
    model: object = None
    env_config: object = None
    extra: dict = field(default_factory=dict)


def resolve_run(run, which: str = "best", name: str = "ppo") -> PolicyRun:
    """The model and VecNormalize files of a run directory."""
    run = Path(run)
    if not run.is_dir():
        raise EvalError(f"{run} is not a training run directory (no such folder)")
    cfg = read_run_config(run)
    if which not in ("best", "final", "latest"):
        p = Path(which)
        if not p.is_file():
            raise EvalError(f"--model {which}: no such model file (expected best, final, "
                            "latest or the path of a model .zip)")
        norm = p.with_name("vecnormalize.pkl")
        return PolicyRun(name, run, cfg, p, norm if norm.exists() else None)
    cands = []
    if which == "best":
        cands.append((run / "best" / "best_model.zip", run / "best" / "vecnormalize.pkl"))
    if which in ("best", "final"):
        cands.append((run / "final_model.zip", run / "final_vecnormalize.pkl"))
    for m, n in cands:
        if m.exists():
            return PolicyRun(name, run, cfg, m, n if n.exists() else None)
    last = latest_checkpoint(run)
    if last is None:
        raise EvalError(f"{run} holds no model: no best/best_model.zip, final_model.zip or "
                        "checkpoint")
    return PolicyRun(name, run, cfg, last[0], last[1])


def applied_voltages(config, actions: np.ndarray):
    """The driver's output at every physics step of an episode, rebuilt from the actions
    by the config's driver (:mod:`piezo_env.physics.driver`), as the env plays them.
    Returns (t (S+1,), volts (S+1, 4), dt (S,))."""
    c = config
    if c.action_mode not in ("channels", "waveform"):
        raise EvalError(f"action_mode {c.action_mode!r} is not supported by the evaluation")
    player = c.player()
    a = np.clip(np.asarray(actions, float), -1.0, 1.0)
    u = np.zeros((1, 4))
    vs, dts = [u[0].copy()], []
    for ak in a:  # one env step at a time, as the env plays them
        if c.action_mode == "waveform":
            volts, level, _ = player.play(ak[None], u)
            dts += [float(player.step_durations[level[0]])] * player.steps_per_cycle
        else:
            volts, _, _ = player.play(ak[None], u)
            dts += [c.dt] * player.substeps
        vs += list(volts[1:, 0])
        u = volts[-1]
    dts = np.array(dts)
    return np.concatenate([[0.0], np.cumsum(dts)]), np.array(vs), dts


def rollout_policy(pr: PolicyRun, load: float, n_seeds: int, seed: int = 12345) -> dict:
    """One deterministic episode per seed at a fixed load. Returns per-seed metrics and
    the applied voltages of seed 0."""
    from piezo_env.sb3 import make_sb3_vec_env

    kw = resolve.env_kwargs(pr.cfg, load=float(load), randomize=False)
    venv = make_sb3_vec_env(n_seeds, seed=seed, info_keys=POLICY_INFO_KEYS, **kw)
    env = venv
    if pr.norm_path is not None:
        env = load_vecnormalize(pr.norm_path, venv)
        env.training = False
        env.norm_reward = False
    elif pr.cfg.normalize.obs:
        raise EvalError(f"{pr.model_path}: the VecNormalize statistics the policy needs are "
                        "missing")
    config = venv.config
    obs = env.reset()
    n = n_seeds
    alive = np.ones(n, bool)
    acts = [[] for _ in range(n)]
    recs = [[] for _ in range(n)]  # (t_end, v, p)
    while alive.any():
        action, _ = pr.model.predict(obs, deterministic=True)
        obs, _, dones, infos = env.step(action)
        for i in np.flatnonzero(alive):
            acts[i].append(np.clip(action[i], -1, 1))
            inf = infos[i]
            recs[i].append((inf["time_s"], inf["rod_speed_mps"], inf["electrical_power_w"]))
            if dones[i]:
                alive[i] = False
    sign = 1.0 if config.direction == "lift" else -1.0
    speeds, powers, slews = [], [], []
    for i in range(n):
        r = np.array(recs[i])
        t_end = r[:, 0]
        t_start = np.concatenate([[0.0], t_end[:-1]])
        w = t_start >= 0.5 * t_end[-1] - 1e-12
        d = t_end[w] - t_start[w]
        speeds.append(sign * (r[w, 1] * d).sum() / d.sum() * 1e3)
        powers.append((r[w, 2] * d).sum() / d.sum())
        tt, vv, dts = applied_voltages(config, np.array(acts[i]))
        ws = tt[:-1] >= 0.5 * tt[-1] - 1e-12
        slew = np.abs(np.diff(vv, axis=0)).max(axis=1) / dts
        slews.append(float(slew[ws].max() / config.slew_rate))
        if i == 0:
            first = (tt, vv, dts, np.array(acts[0]))
    venv.close()
    tt, vv, dts, a0 = first
    if config.action_mode == "waveform":
        cands = [export.cycle_from_waveform(config, load, tt, vv, dts, a0)]
    else:
        k = config.substeps
        cands = export.channel_cycle_candidates(config, load, tt[::k], vv[::k])
    cyc, cand_speeds = export.select_cycle(cands, float(speeds[0]), config.motor_params,
                                           config.episode_duration, config.slew_rate,
                                           config.friction)
    return {"speeds": np.array(speeds), "powers": np.array(powers),
            "current_limit_use": float(np.max(slews)), "cycle": cyc, "config": config,
            "candidate_speeds": cand_speeds}


# --------------------------------------------------------------------------- sweep


def parse_loads(text: str) -> list[float]:
    """'0:7:8' (start:stop:count, inclusive) or '0,2,4': finite loads in [0, LOAD_MAX] N,
    at most MAX_LOADS of them. LoadsError (a ValueError) naming the format and range."""
    lmax = resolve.LOAD_MAX
    fmt = (f"expected start:stop:count (count an integer in [1, {MAX_LOADS}]) or a comma "
           f"list, e.g. 0:7:8 or 0,2,4, of loads in [0, {lmax:g}] N")

    def bad(why: str) -> LoadsError:
        return LoadsError(f"--loads {text!r}: {why}; {fmt}")

    def number(x: str) -> float:
        try:
            v = float(x)
        except ValueError:
            raise bad(f"{x.strip()!r} is not a number") from None
        if not math.isfinite(v) or not 0.0 <= v <= lmax:
            raise bad(f"load {x.strip()} N is outside [0, {lmax:g}] N")
        return v

    if not isinstance(text, str) or not text.strip():
        raise bad("no loads given")
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise bad("a range needs exactly three fields")
        lo, hi = number(parts[0]), number(parts[1])
        try:
            n = int(parts[2])
        except ValueError:
            raise bad(f"count {parts[2].strip()!r} is not an integer") from None
        if not 1 <= n <= MAX_LOADS:
            raise bad(f"count {n} is outside [1, {MAX_LOADS}]")
        return [float(x) for x in np.linspace(lo, hi, n)]
    items = [x for x in text.split(",") if x.strip()]
    if not items:
        raise bad("no loads given")
    if len(items) > MAX_LOADS:
        raise bad(f"{len(items)} loads, more than {MAX_LOADS}")
    return [number(x) for x in items]


def stall_load(loads, speeds) -> tuple[float, bool]:
    """First zero crossing of speed(load) by linear interpolation; beyond the sweep,
    linear extrapolation from the two heaviest loads (flag True)."""
    x = np.asarray(loads, float)
    y = np.asarray(speeds, float)
    o = np.argsort(x)
    x, y = x[o], y[o]
    if y[0] <= 0:
        return float(x[0]), False
    for i in range(1, len(x)):
        if y[i] <= 0:
            return float(x[i - 1] + y[i - 1] * (x[i] - x[i - 1]) / (y[i - 1] - y[i])), False
    if len(x) < 2 or y[-1] >= y[-2]:
        return float("inf"), True
    return float(x[-1] + y[-1] * (x[-1] - x[-2]) / (y[-2] - y[-1])), True


def _nan(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def evaluate(runs: list[PolicyRun], loads, directions, n_seeds: int, out: Path,
             budget: bl.Budget | None = None, log=print, plots: bool = True) -> dict:
    """Evaluate policies and baselines; write results and figures to ``out``."""
    t0 = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base_cfg = runs[0].cfg if runs else TrainConfig()
    rows: list[dict] = []
    details: dict = {}
    cycles: dict[str, list[export.Cycle]] = {}
    budget = budget or bl.Budget()
    # --- baselines (cached), both directions in parallel processes
    settings = []
    env_cfgs = {}
    for d in directions:
        ec = resolve.env_config(base_cfg, direction=d, randomize=False, load=None)
        env_cfgs[d] = ec
        settings.append(bl.SweepSettings(
            loads=tuple(loads), direction=d, load_range=tuple(ec.load_range),
            limits=ec.limits, duration=ec.episode_duration,
            waveform_samples=ec.waveform_samples, friction=ec.friction,
            dt=ec.dt if ec.action_mode != "waveform" else bl.DEFAULT_DT, budget=budget))
    params = env_cfgs[directions[0]].motor_params
    sweeps = dict(zip(directions, bl.baseline_sweeps(params, settings, log=log), strict=True))
    for d in directions:
        for name in bl.BASELINES:
            for r in sweeps[d]["baselines"][name]:
                rows.append({"drive": name, "label": bl.LABELS[name], "direction": d,
                             "load_n": r["load_n"], "seeds": 1,
                             "speed_mm_s": r["speed_mm_s"], "speed_std_mm_s": 0.0,
                             "speed_min_mm_s": r["speed_mm_s"],
                             "speed_max_mm_s": r["speed_mm_s"],
                             "electrical_power_w": r["electrical_power_w"],
                             "mechanical_power_w": r["mechanical_power_w"],
                             "efficiency": r["efficiency"] if d == "lift" else float("nan"),
                             "current_limit_use": r["current_limit_use"],
                             "peak_current_a": r["peak_current_a"],
                             "frequency_hz": r["drive"]["frequency"],
                             "replay_speed_mm_s": float("nan"),
                             "replay_error_pct": float("nan")})
        details[d] = _baseline_details(params, settings[directions.index(d)], sweeps[d], loads)
    # --- policies
    for pr in runs:
        d = resolve.env_config(pr.cfg).direction
        if d not in directions:
            log(f"{pr.name}: trained for {d!r}, not among the evaluated directions; skipped")
            continue
        if pr.model is None:
            pr.model = load_model(pr.model_path, device="cpu")
        log(f"{pr.name}: {pr.model_path} ({d}, {n_seeds} seed(s), loads {loads})")
        for load in loads:
            ro = rollout_policy(pr, load, n_seeds)
            c = ro["config"]
            cyc = ro["cycle"]
            rep = export.replay(cyc, c.motor_params, c.episode_duration, c.friction,
                                slew_rate=c.slew_rate)
            cs = ro["candidate_speeds"]
            sp = ro["speeds"]
            mean = float(sp.mean())
            p_el = float(ro["powers"].mean())
            p_m = load * (mean if d == "lift" else -mean) * 1e-3
            rows.append({"drive": pr.name, "label": f"PPO ({pr.run.name})", "direction": d,
                         "load_n": float(load), "seeds": int(len(sp)), "speed_mm_s": mean,
                         "speed_std_mm_s": float(sp.std()), "speed_min_mm_s": float(sp.min()),
                         "speed_max_mm_s": float(sp.max()), "electrical_power_w": p_el,
                         "mechanical_power_w": p_m,
                         "efficiency": p_m / p_el if d == "lift" and p_el > 0 else float("nan"),
                         "current_limit_use": ro["current_limit_use"],
                         "peak_current_a": rep.peak_current_a,
                         "frequency_hz": cyc.drive_frequency,
                         "replay_speed_mm_s": rep.speed_mm_s,
                         "replay_error_pct": 100.0 * (rep.speed_mm_s - mean) / max(abs(mean),
                                                                                    1e-9),
                         "export_cycles": cyc.cycles, "export_mismatch_v": cyc.mismatch_v,
                         "export_candidates": int(np.isfinite(cs).sum()),
                         "replay_spread_mm_s": float(np.nanmax(cs) - np.nanmin(cs))
                         if np.isfinite(cs).any() else 0.0})
            cycles.setdefault(pr.name, []).append(cyc)
            if load == _plot_load(loads, pr.cfg):
                details[d][pr.name] = _detail_from_replay(cyc, rep, f"PPO ({pr.run.name})")
    # --- stall loads
    summary: dict = {}
    for d in directions:
        for drive in dict.fromkeys(r["drive"] for r in rows if r["direction"] == d):
            rs = [r for r in rows if r["direction"] == d and r["drive"] == drive]
            if d == "lift":
                s, ext = stall_load([r["load_n"] for r in rs], [r["speed_mm_s"] for r in rs])
            else:
                s, ext = float("nan"), False
            for r in rs:
                r["stall_load_n"] = s
                r["stall_extrapolated"] = ext
            summary.setdefault(d, {})[drive] = {
                "label": rs[0]["label"], "stall_load_n": _nan(s), "stall_extrapolated": ext,
                "speed_mm_s": {f"{r['load_n']:g}": r["speed_mm_s"] for r in rs},
                "mean_speed_mm_s": float(np.mean([r["speed_mm_s"] for r in rs])),
            }
    # --- files
    write_results_csv(out / "results.csv", rows)
    # one CSV per policy: waveform.csv, or waveform_<run>.csv when several are evaluated
    waves = {name: str(export.write_csv(out / ("waveform.csv" if len(cycles) == 1 else
                                              f"waveform_{name.split(':', 1)[-1]}.csv"), cs))
             for name, cs in cycles.items()}
    figures = []
    if plots:
        from agents.evaluation import plots as pl

        figures = pl.all_figures(out, rows, details, runs, sweeps)
    result = {
        "runs": [{"name": p.name, "run": str(p.run), "model": str(p.model_path),
                  "vecnormalize": str(p.norm_path) if p.norm_path else None} for p in runs],
        "loads": list(loads), "directions": list(directions), "seeds": n_seeds,
        "columns": COLUMNS,
        "rows": [{k: _nan(v) for k, v in r.items()} for r in rows],
        "summary": summary,
        "baseline_drives": {d: {n: [r["drive"] for r in sweeps[d]["baselines"][n]]
                                for n in bl.BASELINES} for d in directions},
        "driver_limits": {d: sweeps[d]["settings"]["limits"] for d in directions},
        "slew_rate_v_per_s": sweeps[directions[0]]["slew_rate_v_per_s"],
        "waveform_csv": waves,
        "figures": [str(f) for f in figures],
        "seconds": round(time.time() - t0, 1),
    }
    (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def _plot_load(loads, cfg: TrainConfig | None = None) -> float:
    """The sweep load shown in the per-drive figures: nearest 2 N."""
    return float(min(loads, key=lambda x: abs(x - 2.0)))


def _baseline_details(params, s: bl.SweepSettings, sweep: dict, loads) -> dict:
    """Last-cycle voltages and leg-1 tip path of each baseline at the plot load."""
    load = _plot_load(loads)
    i = list(sweep["loads"]).index(load)
    names = [n for n in ("paper", "sinusoid", "tuned", "optimised") if n in sweep["baselines"]]
    specs = [bl.DriveSpec.from_dict(sweep["baselines"][n][i]["drive"]) for n in names]
    n_steps = int(round(s.duration / s.dt))
    volts = bl.drive_voltages(specs, s.direction, s.limits, params, n_steps, s.dt)
    w0 = bl.periodic_window([sp.frequency for sp in specs], n_steps * s.dt, s.measure_from)
    res = bl.run_batch(params, volts, [load] * len(specs), s.direction, w0, dt=s.dt,
                       friction=s.friction, record=True)
    out = {}
    for j, (n, sp) in enumerate(zip(names, specs, strict=True)):
        period = 1.0 / sp.frequency
        sel = res.t >= res.t[-1] - period - 1e-12
        out[n] = {"label": bl.LABELS[n], "load": load, "frequency": sp.frequency,
                  "t": res.t[sel] - res.t[sel][0], "volts": volts[sel, j],
                  "tip": res.tip[sel, j, 0]}
    return out


def _detail_from_replay(cyc: export.Cycle, rep: export.Replay, label: str) -> dict:
    sel = rep.t >= rep.t[-1] - cyc.period - 1e-12
    return {"label": label, "load": cyc.load, "frequency": cyc.drive_frequency,
            "t": cyc.time, "volts": cyc.volts,
            "tip": rep.tip[sel][:, 0], "tip_t": rep.t[sel] - rep.t[sel][0]}


def write_results_csv(path: Path, rows: list[dict]) -> None:
    cols = list(COLUMNS)
    with Path(path).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


# --------------------------------------------------------------------------- table


def format_table(result: dict) -> str:
    """The comparison table: speed [mm/s] per load and drive, stall load, power."""
    rows = result["rows"]
    lines = []
    for d in result["directions"]:
        rs = [r for r in rows if r["direction"] == d]
        drives = list(dict.fromkeys(r["drive"] for r in rs))
        loads = sorted({r["load_n"] for r in rs})
        short = {"paper": "paper", "sinusoid": "sine", "tuned": "tuned",
                 "optimised_range": "opt-range", "optimised": "opt-load"}
        heads = []
        for dr in drives:
            heads.append(short.get(dr, dr))
            if dr not in short:
                heads.append("replay")
        width = max(9, *(len(h) + 1 for h in heads))
        lines.append(f"\n{d}: rod speed [mm/s] along the task direction "
                     "(policy: mean +/- std over seeds)")
        lines.append(f"{'L0 [N]':>7} " + "".join(f"{h:>{width}}" for h in heads))
        by = {(r["drive"], r["load_n"]): r for r in rs}
        for L in loads:
            cells = []
            for dr in drives:
                r = by.get((dr, L))
                if r is None:
                    cells.append("-")
                    continue
                if dr in short:
                    cells.append(f"{r['speed_mm_s']:.2f}")
                else:
                    sd = r["speed_std_mm_s"] or 0.0
                    cells.append(f"{r['speed_mm_s']:.2f}" + (f"+-{sd:.2f}" if sd > 5e-3 else ""))
                    rp = r.get("replay_speed_mm_s")
                    cells.append("-" if rp is None else f"{rp:.2f}")
            lines.append(f"{L:7.2f} " + "".join(f"{c:>{width}}" for c in cells))
        if d == "lift":
            cells = []
            for dr in drives:
                s = result["summary"][d][dr]
                v = s["stall_load_n"]
                cells.append("inf" if v is None else f"{v:.2f}" + ("*" if s[
                    "stall_extrapolated"] else ""))
                if dr not in short:
                    cells.append("")
            lines.append(f"{'stall':>7} " + "".join(f"{c:>{width}}" for c in cells))
        cells = []
        for dr in drives:
            ps = [r["electrical_power_w"] for r in rs if r["drive"] == dr]
            cells.append(f"{1e3 * np.mean(ps):.0f}")
            if dr not in short:
                cells.append("")
        lines.append(f"{'P [mW]':>7} " + "".join(f"{c:>{width}}" for c in cells))
    lines.append("stall: load [N] where lifting stops (* extrapolated beyond the sweep); "
                 "P: mean electrical power over the sweep; replay: the exported cycle played "
                 "open loop")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="piezo-eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", metavar="RUN_DIR", help="training run directories")
    ap.add_argument("--loads", default="0:7:8",
                    help="start:stop:count (count <= 1000) or a comma list, loads in [0, 50] N")
    ap.add_argument("--direction", choices=["lift", "lower", "both"], default=None,
                    help="default: the runs' directions (lift without a run)")
    ap.add_argument("--seeds", type=int, default=3, help="evaluation seeds per load")
    ap.add_argument("--out", help="output directory (default RUN_DIR/eval)")
    ap.add_argument("--model", default="best", help="best, final, latest or a model .zip")
    ap.add_argument("--quick-baselines", action="store_true",
                    help="tiny optimisation budget for the tuned/optimised baselines (tests)")
    ap.add_argument("--no-plots", action="store_true")
    a = ap.parse_args(argv)
    try:
        if not 1 <= a.seeds <= MAX_SEEDS:
            raise EvalError(f"--seeds {a.seeds}: must be an integer in [1, {MAX_SEEDS}]")
        loads = parse_loads(a.loads)
        many = len(a.runs) > 1
        runs = [resolve_run(r, a.model, f"ppo:{Path(r).name}" if many else "ppo")
                for r in a.runs]
        out = Path(a.out) if a.out else (runs[0].run / "eval" if runs else Path("runs/eval"))
        resolve.check_output_dir(out, "--out")
        for pr in runs:
            pr.model = load_model(pr.model_path, device="cpu")
        if a.direction == "both":
            dirs = ["lift", "lower"]
        elif a.direction:
            dirs = [a.direction]
        else:
            dirs = sorted({resolve.env_config(p.cfg).direction for p in runs}
                          or {"lift"}, key=["lift", "lower"].index)
        budget = bl.Budget.quick() if a.quick_baselines else None
        res = evaluate(runs, loads, dirs, a.seeds, out, budget=budget,
                       plots=not a.no_plots)
    except (EvalError, TrainError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table(res))
    print(f"\nwrote {out}/results.csv, results.json"
          + "".join(f", {Path(p).name}" for p in res["waveform_csv"].values())
          + (", " + ", ".join(Path(f).name for f in res["figures"]) if res["figures"] else "")
          + f" ({res['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
