"""What the learned drive does differently, and whether the learned-drive targets are met.

``python -m agents.evaluation.analysis RESULTS_DIR [--loads 0,2,4,6] [--no-plots]``

Reads a piezo-eval output folder (``results.json`` and the policies' ``waveform*.csv``)
and writes beside it:

* ``analysis.json``: per direction and load, the training seeds' speeds aggregated (mean,
  spread, ratios to every baseline), the learned-drive targets with their measured values,
  and a description of each drive at the analysis loads (below);
* ``analysis.md``: the same as Markdown tables (the README's Results section);
* ``handover.png``: over one steady cycle at the plot load, the normal force each leg
  pair carries, and the rod's velocity beside the load-weighted tip velocity, for the
  paper and tuned trapezoids and each policy.

A drive's description comes from one open-loop run of its steady cycle on the physics
core (the baselines from their specs, a policy from its exported cycle, both through the
driver's slew limit), measured over the last whole cycle:

* frequency [Hz]; per channel the fraction of the cycle at the slew limit (|dV/dt| within
  2 % of current_limit / C) and at a rail (within 0.05 V), and the harmonic content
  (RMS of harmonics 2-4 over the fundamental's amplitude);
* phase: fundamental lag of the lower stack behind the upper in pair A and in pair B,
  and of pair B behind pair A [deg] (the paper: 90, 90, 180);
* hand-over: the fraction of the cycle in which pair A (legs 1, 3) carries more than
  90 % of the preload, pair B more than 90 %, or both share it, and the hand-overs per
  cycle (crossings of an equal share);
* transmission: the mean over the cycle of the normal-force-weighted tip velocity of the
  legs along the task direction, beside the rod's mean speed [mm/s] (the difference is
  the mean slip that carries the load);
* electrical power [W] and efficiency L0 v / P (lifting).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from agents.evaluation import export
from agents.openloop import baselines as bl
from piezo_env.physics import DEFAULT_DT, PeriodicDrive, channels_to_electrodes, simulate
from piezo_env.physics.friction import DEFAULT_FRICTION

__all__ = ["TARGETS", "TARGET_LOADS", "ENGINEERED", "best_engineered_ratio", "RAIL_TOL",
           "SLEW_TOL", "FULL_SHARE", "voltage_features",
    "contact_features", "describe_drives", "policy_names", "seed_table", "targets",
    "describe_results", "markdown", "handover_figure", "analyse", "main"]

TARGETS = {
    "lift_ratio_tuned": 1.2,
    "lift_ratio_paper": 2.0,
    "lower_ratio_tuned": 1.0,
    "stall_ratio_tuned": 1.15,
    "ratio_optimised_range": 1.0,
    "ratio_best_engineered": 0.99,
    "stall_over_tuned": 1.0,
}
"""The learned-drive targets (ratios of the policy's measured speed or stall load)."""
TARGET_LOADS = (0.0, 2.0, 4.0, 6.0)
"""Lifting loads of the speed targets [N]."""
ENGINEERED = ("tuned", "optimised", "optimised_range")
"""The engineered drives: the learned drive's reference is the fastest of them per load."""
RAIL_TOL = 0.05
"""Distance from a rail that counts as at the rail [V]."""
SLEW_TOL = 0.98
"""|dV/dt| above this fraction of the slew limit counts as at the limit."""
FULL_SHARE = 0.9
"""Share of the preload above which one pair carries the rod alone."""


# --------------------------------------------------------------------------- voltages


def voltage_features(cycle_volts: np.ndarray, frequency: float, dt: float, slew: float,
                     voltage_min: float, voltage_max: float, cycles: int = 1) -> dict:
    """Shape and phase of one period of applied channel voltages (n + 1, 4) [V] sampled at
    dt [s] (first and last rows one period apart) holding ``cycles`` drive cycles of
    ``frequency`` [Hz]; harmonics are counted in drive cycles."""
    v = np.asarray(cycle_volts, float)
    per = v.shape[0] - 1
    dv = np.diff(v, axis=0) / dt
    mid = 0.5 * (v[1:] + v[:-1])
    at_rails = ((mid <= voltage_min + RAIL_TOL) | (mid >= voltage_max - RAIL_TOL)).mean(0)
    spec = np.fft.rfft(v[1:], axis=0) * 2.0 / per  # (n//2+1, 4) amplitudes
    k = int(cycles)
    c1 = spec[k]
    lag = np.mod(-np.degrees(np.angle(c1) - np.angle(c1[0])), 360.0)
    harm = np.sqrt((np.abs(spec[2 * k:5 * k:k]) ** 2).sum(axis=0)) / np.maximum(np.abs(c1),
                                                                              1e-12)
    return {
        "frequency_hz": float(frequency),
        "v_min": v.min(axis=0).tolist(),
        "v_max": v.max(axis=0).tolist(),
        "fundamental_amplitude_v": np.abs(c1).tolist(),
        "harmonic_content": harm.tolist(),
        "fraction_at_slew_limit": (np.abs(dv) >= SLEW_TOL * slew).mean(axis=0).tolist(),
        "fraction_at_rails": at_rails.tolist(),
        "fundamental_lag_deg": lag.tolist(),
        "stack_lag_a_deg": float(np.mod(lag[1] - lag[0], 360.0)),
        "stack_lag_b_deg": float(np.mod(lag[3] - lag[2], 360.0)),
        "pair_lag_deg": float(np.mod(lag[2] - lag[0], 360.0)),
        "peak_slew_over_limit": float(np.abs(dv).max() / slew),
    }


# --------------------------------------------------------------------------- contact


def contact_features(normal: np.ndarray, tip_velocity: np.ndarray, rod_v: np.ndarray,
                     sign: float, cycles: int = 1) -> dict:
    """Hand-over and transmission over one cycle: normal (n, 4) [N], tip transverse
    velocity (n, 4) [m/s], rod velocity (n,) [m/s] over a period of ``cycles`` drive
    cycles; sign +1 lifting, -1 lowering."""
    total = normal.sum(axis=1)
    share_a = (normal[:, 0] + normal[:, 2]) / np.maximum(total, 1e-12)
    above = share_a > 0.5
    crossings = int(np.count_nonzero(above != np.roll(above, 1)))
    w_tip = (normal * tip_velocity).sum(axis=1) / np.maximum(total, 1e-12)
    return {
        "fraction_pair_a_alone": float((share_a > FULL_SHARE).mean()),
        "fraction_pair_b_alone": float((share_a < 1.0 - FULL_SHARE).mean()),
        "fraction_shared": float(((share_a <= FULL_SHARE)
                                  & (share_a >= 1.0 - FULL_SHARE)).mean()),
        "handovers_per_cycle": crossings / cycles,
        "weighted_tip_speed_mm_s": float(sign * w_tip.mean() * 1e3),
        "rod_speed_mm_s": float(sign * rod_v.mean() * 1e3),
        "peak_tip_speed_mm_s": float(np.abs(tip_velocity).max() * 1e3),
    }


def describe_drives(params, drives: list[dict], direction: str, limits: bl.DriverLimits,
                    duration: float, friction: str = DEFAULT_FRICTION, dt: float = DEFAULT_DT,
                    keep_traces: bool = False) -> list[dict]:
    """Run M drives at once, each {'name', 'load', 'volts' (T+1, 4) [V], 'frequency' [Hz],
    optional 'cycles' (drive cycles in its period, default 1)}, open loop on the physics
    core; describe the last whole period of each (hand-overs counted per drive cycle)."""
    n = int(round(duration / dt))
    volts = np.stack([d["volts"][: n + 1] for d in drives], axis=1)  # (T+1, M, 4)
    e_all = channels_to_electrodes(volts)
    res = simulate(params, PeriodicDrive(frequency=drives[0]["frequency"], direction=direction),
                   load=np.array([d["load"] for d in drives], float), duration=n * dt, dt=dt,
                   direction=direction, friction=friction,
                   electrodes=lambda t: e_all[int(round(t / dt))])
    slew = limits.slew_rate(params)
    sign = 1.0 if direction == "lift" else -1.0
    out = []
    for j, d in enumerate(drives):
        k = int(d.get("cycles", 1))
        per = max(2, int(round(k / (d["frequency"] * dt))))
        sl = slice(n - per, n)  # outputs of the last `per` steps (res index k -> t=(k+1)dt)
        feat = voltage_features(volts[n - per:, j], d["frequency"], dt, slew,
                                limits.voltage_min, limits.voltage_max, cycles=k)
        feat["cycles_in_period"] = k
        feat.update(contact_features(res.normal[sl, j], res.tip_velocity[sl, j],
                                     res.rod_v[sl, j], sign, k))
        p_el = float(res.electrical_power[sl, j].mean())
        feat.update({"name": d["name"], "load_n": float(d["load"]), "electrical_power_w": p_el,
                     "efficiency": (d["load"] * feat["rod_speed_mm_s"] * 1e-3 / p_el
                                    if direction == "lift" and p_el > 0 else float("nan"))})
        if keep_traces:
            feat["trace"] = {"phase": (np.arange(per) + 1) / per,
                             "normal": res.normal[sl, j], "rod_v": res.rod_v[sl, j],
                             "tip_velocity": res.tip_velocity[sl, j]}
        out.append(feat)
    return out


# --------------------------------------------------------------------------- results


def _rows(result: dict, direction: str) -> dict:
    return {(r["drive"], float(r["load_n"])): r for r in result["rows"]
            if r["direction"] == direction}


def policy_names(result: dict, direction: str) -> list[str]:
    return list(dict.fromkeys(r["drive"] for r in result["rows"] if r["direction"] == direction
                              and r["drive"] not in bl.BASELINES))


def seed_table(result: dict, direction: str) -> list[dict]:
    """Per load: the policies' speeds (one per training seed), their mean, spread and
    minimum, and the ratios of the mean and of the slowest seed to every baseline."""
    rows = _rows(result, direction)
    pols = policy_names(result, direction)
    out = []
    for load in sorted({k[1] for k in rows}):
        sp = np.array([rows[(p, load)]["speed_mm_s"] for p in pols if (p, load) in rows])
        if sp.size == 0:
            continue
        row = {"load_n": load, "policy_speeds_mm_s": sp.tolist(),
               "policy_mean_mm_s": float(sp.mean()), "policy_std_mm_s": float(sp.std()),
               "policy_min_mm_s": float(sp.min())}
        for b in bl.BASELINES:
            if (b, load) in rows:
                v = rows[(b, load)]["speed_mm_s"]
                row[f"{b}_mm_s"] = v
                row[f"mean_over_{b}"] = float(sp.mean() / v) if v > 0 else float("nan")
                row[f"min_over_{b}"] = float(sp.min() / v) if v > 0 else float("nan")
        out.append(row)
    return out


def targets(result: dict) -> list[dict]:
    """The learned-drive targets: what each asks, the measured value (the worst seed and load),
    and whether it is met."""
    out = []

    def add(name, asks, value, need):
        out.append({"target": name, "asks": asks, "measured": value,
                    "met": bool(value is not None and math.isfinite(value) and value >= need)})

    lift = {r["load_n"]: r for r in seed_table(result, "lift")}
    pols = policy_names(result, "lift")
    rows = _rows(result, "lift")
    tl = [x for x in TARGET_LOADS if x in lift]
    if tl and pols:
        add("lift >= 1.2 x tuned, every seed, L0 = 0, 2, 4, 6 N", "min ratio >= 1.2",
            min(lift[x]["min_over_tuned"] for x in tl), TARGETS["lift_ratio_tuned"])
        add("lift >= 2 x paper, every seed, L0 = 0, 2, 4, 6 N", "min ratio >= 2",
            min(lift[x]["min_over_paper"] for x in tl), TARGETS["lift_ratio_paper"])
        summ = result["summary"]["lift"]
        stall_t = summ["tuned"]["stall_load_n"]
        stalls = [summ[p]["stall_load_n"] for p in pols]
        worst_stall = min((s if s is not None else math.inf) for s in stalls)
        add("stall (lift) >= 1.15 x tuned, every seed", "min ratio >= 1.15",
            worst_stall / stall_t if stall_t else None, TARGETS["stall_ratio_tuned"])
        add("lift >= optimised waveform (whole range), every seed and load",
            "min ratio >= 1", min(r["min_over_optimised_range"] for r in lift.values()),
            TARGETS["ratio_optimised_range"])
        per_seed = []
        for p in pols:
            per_seed.append(min(rows[(p, x)]["speed_mm_s"] / rows[("tuned", x)]["speed_mm_s"]
                                for x in tl))
        out.append({"target": "each of the seeds meets the lifting target",
                    "asks": "every seed's min ratio >= 1.2", "measured": per_seed,
                    "met": bool(len(per_seed) >= 3
                                and min(per_seed) >= TARGETS["lift_ratio_tuned"])})
    lower = seed_table(result, "lower")
    if lower:
        add("lower >= tuned, every seed and load", "min ratio >= 1",
            min(r["min_over_tuned"] for r in lower), TARGETS["lower_ratio_tuned"])
    for direction in ("lift", "lower"):
        worst = best_engineered_ratio(result, direction)
        if worst:
            add(f"{direction} >= 0.99 x the best engineered drive (fastest of "
                f"{', '.join(ENGINEERED)}), every seed and load ({len(worst)} seeds)",
                "min ratio >= 0.99", min(worst.values()), TARGETS["ratio_best_engineered"])
    if tl and pols:
        add("stall (lift) >= tuned, every seed", "min ratio >= 1",
            worst_stall / stall_t if stall_t else None, TARGETS["stall_over_tuned"])
    return out


def best_engineered_ratio(result: dict, direction: str) -> dict[str, float]:
    """Per policy: its lowest speed ratio, over the loads, to the fastest engineered drive
    (:data:`ENGINEERED`) at that load."""
    rows = _rows(result, direction)
    out = {}
    for p in policy_names(result, direction):
        ratios = []
        for (d, load), r in rows.items():
            if d != p:
                continue
            best = max((rows[(b, load)]["speed_mm_s"] for b in ENGINEERED
                        if (b, load) in rows), default=None)
            if best:
                ratios.append(r["speed_mm_s"] / best)
        if ratios:
            out[p] = min(ratios)
    return out


def describe_results(result: dict, out_dir: Path, loads=TARGET_LOADS, params=None,
                     keep_traces: bool = True) -> dict:
    """Descriptions of the paper and tuned trapezoids, the per-load optimised waveform and
    every policy's exported cycle at ``loads`` for each direction of the results (with
    the recorded cycle under 'trace' when ``keep_traces``, for the hand-over figure)."""
    from piezo_env.config import PiezoLegsConfig

    cfg = PiezoLegsConfig()
    params = params or cfg.motor_params
    duration = cfg.episode_duration
    waves = {}
    run_of = {r["name"]: r["run"] for r in result.get("runs", [])}
    for name, path in (result.get("waveform_csv") or {}).items():
        p = Path(path)
        if not p.is_file():
            p = Path(out_dir) / p.name
        waves[name] = {(c.direction, c.load): c
                       for c in export.read_csv(p, dt=_policy_dt(run_of.get(name)))}
    out = {}
    for d in result["directions"]:
        lim = bl.DriverLimits(**result["driver_limits"][d])
        slew = lim.slew_rate(params)
        specs = result["baseline_drives"][d]
        sweep_loads = [float(x) for x in result["loads"]]
        drives = []
        for load in loads:
            if load not in sweep_loads:
                continue
            i = sweep_loads.index(load)
            for b in ("paper", "tuned", "optimised"):
                spec = bl.DriveSpec.from_dict(specs[b][i])
                n = int(round(duration / DEFAULT_DT))
                v = bl.drive_voltages([spec], d, lim, params, n, DEFAULT_DT)[:, 0]
                drives.append({"name": b, "load": load, "volts": v,
                               "frequency": spec.frequency})
            for name, cyc in waves.items():
                c = cyc.get((d, load))
                if c is None or abs(c.dt - DEFAULT_DT) > 1e-6 * DEFAULT_DT:
                    continue
                t = np.arange(int(round(duration / DEFAULT_DT)) + 1) * DEFAULT_DT
                drives.append({"name": name, "load": load, "frequency": c.drive_frequency,
                               "cycles": c.cycles, "volts": export.driver_output(c, t, slew)})
        if drives:  # results written before the key existed were produced under 'slip'
            friction = (result.get("friction") or {}).get(d, "slip")
            out[d] = describe_drives(params, drives, d, lim, duration, friction=friction,
                                     keep_traces=keep_traces)
    return out


def _policy_dt(run) -> float:
    """Physics step [s] a policy's env ran at (its run's config; the default without)."""
    from agents.rl import resolve
    from agents.rl.config import CONFIG_FILE, TrainConfig

    if run is None or not (Path(run) / CONFIG_FILE).is_file():
        return resolve.env_config(TrainConfig()).dt
    return resolve.env_config(Path(run), load=None).dt


# --------------------------------------------------------------------------- report


def _f(x, fmt=".2f"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def markdown(analysis: dict) -> str:
    """The Results tables as Markdown."""
    lines = []
    for d, rows in analysis["seeds"].items():
        if not rows:
            continue
        n = len(rows[0]["policy_speeds_mm_s"])
        lines += [f"**{d}**: rod speed [mm/s] along the task direction; PPO: mean +/- std "
                  f"over {n} training seed(s) (min)", "",
                  "| L0 [N] | paper | tuned | opt. range | opt. per load | PPO | PPO / tuned "
                  "| PPO / paper | PPO / opt. range |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(
                f"| {r['load_n']:g} | {_f(r.get('paper_mm_s'))} | {_f(r.get('tuned_mm_s'))} "
                f"| {_f(r.get('optimised_range_mm_s'))} | {_f(r.get('optimised_mm_s'))} "
                f"| {r['policy_mean_mm_s']:.2f} +/- {r['policy_std_mm_s']:.2f} "
                f"({r['policy_min_mm_s']:.2f}) | {_f(r.get('mean_over_tuned'))} "
                f"| {_f(r.get('mean_over_paper'))} | {_f(r.get('mean_over_optimised_range'))} |")
        lines.append("")
    if analysis["stall"]:
        lines += ["| stall load, lifting [N] | value | from |", "|---|---|---|"]
        for k, v in analysis["stall"].items():
            src = analysis["stall_source"].get(k, "")
            lines.append(f"| {k} | {_f(v)} | {src} |")
        lines += ["", "from: `sweep`, interpolated inside the evaluation sweep; `search`, "
                  "measured above it (piezo-eval's stall search); `extrapolated`, a "
                  "straight line through the sweep's two heaviest loads.", ""]
    lines += ["| target | measured | met |", "|---|---|---|"]
    for t in analysis["targets"]:
        m = t["measured"]
        ms = ", ".join(_f(x, ".3f") for x in m) if isinstance(m, list) else _f(m, ".3f")
        lines.append(f"| {t['target']} | {ms} | {'yes' if t['met'] else 'no'} |")
    lines.append("")
    for d, descs in analysis["drives"].items():
        lines += [f"**What each drive does** ({d}, one steady cycle replayed open loop)", "",
                  "| drive | L0 [N] | f [Hz] | lag A / B / pair [deg] | at slew | at rails "
                  "| harmonics | A alone / B alone / shared | hand-overs | tip / rod [mm/s] "
                  "| P [mW] | eff. [%] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for x in descs:
            eff = x["efficiency"]
            lines.append(
                f"| {x['name']} | {x['load_n']:g} | {x['frequency_hz']:.0f} "
                f"| {x['stack_lag_a_deg']:.0f} / {x['stack_lag_b_deg']:.0f} / "
                f"{x['pair_lag_deg']:.0f} | {np.mean(x['fraction_at_slew_limit']):.2f} "
                f"| {np.mean(x['fraction_at_rails']):.2f} "
                f"| {np.mean(x['harmonic_content']):.2f} "
                f"| {x['fraction_pair_a_alone']:.2f} / {x['fraction_pair_b_alone']:.2f} / "
                f"{x['fraction_shared']:.2f} | {x['handovers_per_cycle']:.1f} "
                f"| {x['weighted_tip_speed_mm_s']:.2f} / {x['rod_speed_mm_s']:.2f} "
                f"| {1e3 * x['electrical_power_w']:.0f} "
                f"| {_f(100 * eff if math.isfinite(eff) else float('nan'), '.1f')} |")
        lines.append("")
    return "\n".join(lines)


def handover_figure(path: Path, descs: list[dict], load: float, direction: str) -> Path | None:
    """Pair A and B normal force, and rod against load-weighted tip velocity, over one
    cycle at one load, a column per drive."""
    sel = [x for x in descs if x["load_n"] == load and "trace" in x
           and x["name"] != "optimised"]
    if not sel:
        return None
    from agents.evaluation.plots import _plt

    plt = _plt()
    fig, axes = plt.subplots(2, len(sel), figsize=(3.6 * len(sel), 5.2), squeeze=False,
                             sharey="row")
    sign = 1.0 if direction == "lift" else -1.0
    for j, x in enumerate(sel):
        tr = x["trace"]
        ph = tr["phase"]
        nrm = tr["normal"]
        ax = axes[0, j]
        ax.plot(ph, nrm[:, 0] + nrm[:, 2], color="tab:blue", label="pair A (legs 1, 3)")
        ax.plot(ph, nrm[:, 1] + nrm[:, 3], color="tab:red", label="pair B (legs 2, 4)")
        k = x.get("cycles_in_period", 1)
        ax.set_title(f"{x['name']}, {x['frequency_hz']:.0f} Hz"
                     + (f" ({k} cycles: its output repeats every {k})" if k > 1 else ""),
                     fontsize=8.5)
        ax.grid(alpha=0.3)
        ax = axes[1, j]
        tot = nrm.sum(axis=1)
        w = (nrm * tr["tip_velocity"]).sum(axis=1) / np.maximum(tot, 1e-12)
        ax.plot(ph, sign * tr["rod_v"] * 1e3, color="k", label="rod")
        ax.plot(ph, sign * w * 1e3, color="tab:green", label="load-weighted tip")
        ax.set_xlabel("phase in period")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("normal force [N]")
    axes[1, 0].set_ylabel(f"velocity along {direction} [mm/s]")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(f"hand-over between the leg pairs, {direction}, L0 = {load:g} N", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def analyse(out_dir: Path, loads=TARGET_LOADS, plots: bool = True) -> dict:
    """The whole analysis of a piezo-eval folder; writes analysis.json/.md (+ figure)."""
    out_dir = Path(out_dir)
    path = out_dir / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: run piezo-eval first")
    result = json.loads(path.read_text())
    seeds = {d: seed_table(result, d) for d in result["directions"]}
    stall, source = {}, {}
    if "lift" in result.get("summary", {}):
        for name, s in result["summary"]["lift"].items():
            stall[name] = s["stall_load_n"]
            source[name] = s.get("stall_source") or (
                "extrapolated" if s.get("stall_extrapolated") else "sweep")
    drives = describe_results(result, out_dir, loads)
    analysis = {"seeds": seeds, "stall": stall, "stall_source": source,
                "targets": targets(result), "drives": drives}
    figs = []
    if plots:
        for d, descs in drives.items():
            f = handover_figure(out_dir / ("handover.png" if d == "lift" else
                                           f"handover_{d}.png"), descs, 2.0, d)
            if f:
                figs.append(str(f))
    for descs in drives.values():
        for x in descs:
            x.pop("trace", None)
    analysis["figures"] = figs
    (out_dir / "analysis.json").write_text(json.dumps(analysis, indent=1, default=_json) + "\n")
    (out_dir / "analysis.md").write_text(markdown(analysis) + "\n")
    return analysis


def _json(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agents.evaluation.analysis",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path, help="a piezo-eval output folder")
    ap.add_argument("--loads", default="0,2,4,6", help="loads described [N], comma list")
    ap.add_argument("--no-plots", action="store_true")
    a = ap.parse_args(argv)
    try:
        loads = tuple(float(x) for x in a.loads.split(",") if x.strip())
        res = analyse(a.results, loads, plots=not a.no_plots)
    except (FileNotFoundError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(markdown(res))
    print(f"wrote {a.results}/analysis.json, analysis.md"
          + "".join(f", {Path(f).name}" for f in res["figures"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
