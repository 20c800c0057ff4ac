"""Figures of an evaluation (matplotlib, Agg backend; PNG files).

* ``speed_vs_load.png``: rod speed against hanging weight for every drive, one panel per
  direction, in the style of the paper's Fig. 11, with the paper's measured lines drawn
  in: eq. 22 (lifting) v = 5.072 - 0.64 L0 and eq. 23 read as v = 5.223 + 0.49 L0 mm/s
  (lowering). Policies carry error bars (spread over seeds).
* ``tip_trajectories.png``: leg 1's tip path over one steady cycle (transverse against
  axial displacement, um) at the plot load (nearest 2 N): the trapezoid's rhombus beside
  the tuned, optimised and learned paths (the learned one from its exported cycle replayed).
* ``channel_voltages.png``: one steady cycle of the four channel voltages per drive.
* ``training_curve.png``: mean rod speed of the training rollouts and of the periodic
  evaluations against timesteps, with the paper and tuned trapezoids' mean speeds over the
  training load range for reference.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from piezo_env.physics import CHANNELS

__all__ = ["PAPER_LINES", "STYLE", "speed_vs_load", "tip_trajectories", "channel_voltages",
    "read_progress", "training_curve", "all_figures"]

PAPER_LINES = {
    "lift": (5.072, -0.64, "paper eq. 22 (measured): 5.072 - 0.64 L0"),
    "lower": (5.223, 0.49, "paper eq. 23 (measured): 5.223 + 0.49 L0"),
}
STYLE = {
    "paper": dict(color="tab:gray", marker="s", ls="-"),
    "sinusoid": dict(color="tab:olive", marker="v", ls="-"),
    "tuned": dict(color="tab:blue", marker="o", ls="-", lw=3.2, alpha=0.5),
    "optimised_range": dict(color="tab:purple", marker="^", ls="--", lw=1.3),
    "optimised": dict(color="tab:green", marker="D", ls=":", lw=1.6),
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _policy_style(i: int) -> dict:
    colors = ["tab:red", "tab:orange", "tab:brown", "tab:pink", "tab:cyan"]
    return dict(color=colors[i % len(colors)], marker="*", ls="-", ms=9, lw=2)


def speed_vs_load(path: Path, rows: list[dict]) -> Path:
    plt = _plt()
    dirs = list(dict.fromkeys(r["direction"] for r in rows))
    fig, axes = plt.subplots(1, len(dirs), figsize=(6.2 * len(dirs), 4.6), squeeze=False)
    for ax, d in zip(axes[0], dirs, strict=True):
        rs = [r for r in rows if r["direction"] == d]
        drives = list(dict.fromkeys(r["drive"] for r in rs))
        loads = sorted({r["load_n"] for r in rs})
        k = 0
        for dr in drives:
            sel = sorted((r for r in rs if r["drive"] == dr), key=lambda r: r["load_n"])
            x = [r["load_n"] for r in sel]
            y = [r["speed_mm_s"] for r in sel]
            if dr in STYLE:
                ax.plot(x, y, label=sel[0]["label"], ms=5, **STYLE[dr])
            else:
                e = [r["speed_std_mm_s"] or 0.0 for r in sel]
                ax.errorbar(x, y, yerr=e, label=sel[0]["label"], capsize=3,
                            **_policy_style(k))
                k += 1
        a, b, lab = PAPER_LINES[d]
        xl = np.linspace(min(loads), max(loads), 50)
        ax.plot(xl, a + b * xl, "k:", lw=1.5, label=lab)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("hanging load L0 [N]")
        ax.set_ylabel(f"rod speed, {'up' if d == 'lift' else 'down'} [mm/s]")
        ax.set_title({"lift": "Lifting", "lower": "Lowering"}[d] + " (cf. paper Fig. 11)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def tip_trajectories(path: Path, details: dict) -> Path:
    plt = _plt()
    dirs = list(details)
    fig, axes = plt.subplots(1, len(dirs), figsize=(6.0 * len(dirs), 4.8), squeeze=False)
    k = 0
    for ax, d in zip(axes[0], dirs, strict=True):
        for name, dd in details[d].items():
            tip = np.asarray(dd["tip"]) * 1e6  # (n, 2) axial, transverse [um]
            style = STYLE.get(name)
            if style is None:
                style = _policy_style(k)
                k += 1
            ax.plot(tip[:, 1], tip[:, 0], color=style["color"], ls=style["ls"],
                    lw=2.2 if name not in STYLE else 1.4,
                    label=f"{dd['label']} ({dd['frequency']:.0f} Hz)")
            ax.plot(tip[0, 1], tip[0, 0], "o", color=style["color"], ms=4)
        load = next(iter(details[d].values()))["load"]
        ax.set_xlabel("tip transverse (along the rod, up +) [um]")
        ax.set_ylabel("tip axial (towards the rod) [um]")
        ax.set_title(f"Leg 1 tip path, one steady cycle, {d}, L0 = {load:g} N")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def channel_voltages(path: Path, details: dict) -> Path:
    plt = _plt()
    panels = [(d, n, dd) for d in details for n, dd in details[d].items()]
    ncol = min(3, len(panels))
    nrow = int(np.ceil(len(panels) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.0 * nrow), squeeze=False)
    colors = ["tab:blue", "tab:cyan", "tab:red", "tab:orange"]
    for ax, (d, _n, dd) in zip(axes.flat, panels, strict=False):
        t = np.asarray(dd["t"]) * 1e6
        v = np.asarray(dd["volts"])
        for c in range(4):
            ax.plot(t, v[:, c], color=colors[c], lw=1.4, label=CHANNELS[c])
        ax.set_title(f"{dd['label']}, {d}, {dd['load']:g} N, {dd['frequency']:.0f} Hz",
                     fontsize=8.5)
        ax.set_xlabel("time in cycle [us]")
        ax.set_ylabel("channel voltage [V]")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def read_progress(run: Path) -> dict[str, np.ndarray]:
    """The SB3 CSV logs of a run (first segment and resumed ones), merged by timestep."""
    files = [run / "logs" / "progress.csv"] + sorted((run / "logs").glob("resume-*/progress.csv"))
    out: dict[str, list] = {"steps": [], "speed": [], "eval_steps": [], "eval_speed": []}
    for f in files:
        if not f.exists():
            continue
        with f.open() as fh:
            for row in csv.DictReader(fh):
                n = row.get("time/total_timesteps")
                if not n:
                    continue
                if row.get("rollout/speed_mm_s"):
                    out["steps"].append(float(n))
                    out["speed"].append(float(row["rollout/speed_mm_s"]))
                if row.get("eval/mean_reward") and row.get("eval/mean_ep_length"):
                    out["eval_steps"].append(float(n))
                    out["eval_speed"].append(float(row["eval/mean_reward"])
                                             / float(row["eval/mean_ep_length"]))
    return {k: np.asarray(v) for k, v in out.items()}


def training_curve(path: Path, runs, sweeps: dict) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, pr in enumerate(runs):
        p = read_progress(pr.run)
        st = _policy_style(i)
        if len(p["steps"]):
            ax.plot(p["steps"], p["speed"], color=st["color"], lw=1.2,
                    label=f"{pr.run.name}: training rollouts (stochastic)")
        if len(p["eval_steps"]):
            ax.plot(p["eval_steps"], p["eval_speed"], "o--", color=st["color"], ms=4,
                    label=f"{pr.run.name}: evaluation (deterministic, reward per step)")
    for d, sw in sweeps.items():
        lo, hi = sw["settings"]["load_range"]
        for name, ls in (("paper", ":"), ("tuned", "--")):
            rs = [r for r in sw["baselines"][name] if lo <= r["load_n"] <= hi]
            if rs:
                ax.axhline(np.mean([r["speed_mm_s"] for r in rs]), color=STYLE[name]["color"],
                           ls=ls, lw=1, label=f"{name} trapezoid, {d}, mean over "
                           f"{lo:g}-{hi:g} N")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("mean rod speed along the task [mm/s]")
    ax.set_title("Training curve")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def all_figures(out: Path, rows, details, runs, sweeps) -> list[Path]:
    out = Path(out)
    figs = [speed_vs_load(out / "speed_vs_load.png", rows),
            tip_trajectories(out / "tip_trajectories.png", details),
            channel_voltages(out / "channel_voltages.png", details)]
    if runs:
        figs.append(training_curve(out / "training_curve.png", runs, sweeps))
    return figs
