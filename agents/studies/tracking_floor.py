"""How low can ANY controller push the tracking task's error metric? Evidence on its target.

``python -m agents.studies.tracking_floor [--json PATH] [--caps 1,2,4]``

The tracking metric (:class:`piezo_env.tasks.tracking.TrackingState`) is the RMS of
reference minus the *encoder speed estimate* over ``metric_window`` (5 ms) after every
change, averaged over the changes. The estimate is the position change over the last
``estimate_window`` control periods (10 x 100 us = 1 ms) divided by that time, so it lags
any real motion: after a step of the reference by D it needs a full window to follow, even
if the rod itself jumped to the new speed at once. Two floors on the held-out set
(:data:`agents.closedloop.evaluate.HELD_OUT_PROFILES` x loads), both computed with the
task's own estimator and metric code:

(a) ``ideal_floor``: a rod that moves exactly at the reference at every instant (no inertia,
    no gait, no load response; ``lead`` 1: one control period ahead of it). Closed form
    for one step of D with window W and metric window M (steps): the errors are
    D (1 - k / W), k = 1..W, then 0, so the RMS is D sqrt(sum_{j<W} (j / W)^2 / M) =
    0.239 D for W = 10, M = 50.
(b) ``causal_floor``: the best a controller can do that cannot see a change coming, when the
    rod's speed averaged over each control period stays within +/- ``cap`` x the motor's
    top speed (the fastest engineered drive at 0 N, lowering, in results/results.csv:
    12.8 mm/s). Up to each change the rod follows the reference exactly; after it, the
    speeds over the change's metric window are chosen freely within the cap, knowing the
    reference to come. A window's RMS is a Euclidean norm of an affine function of those
    speeds, so it is convex in them, and the box-constrained optimum found here (L-BFGS-B
    from the ideal rod) is the global one. The optimum overshoots right after a change so
    that the lagging estimate catches up, which the ideal rod does not.

The encoder's quantisation (1.22 nm, i.e. 1.2 um/s on a 1 ms estimate) is left out: it
moves the floors by about 1 um/s. The ideal rod is a reference, not a bound: a
controller that overshoots on purpose can beat it. The causal floor is a bound, and an
optimistic one: a real rod accelerates over several drive cycles, ripples with its gait
and slows under a load step.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import piezo_env  # noqa: F401  (registers the ids)
from agents.closedloop.evaluate import held_out_cases, track_draws
from agents.studies import write_json
from piezo_env.config import make_config
from piezo_env.tasks.tracking import TrackingState, TrackingTask, reference_at

__all__ = ["TOP_SPEED", "schedule", "metric_of", "ideal_floor", "causal_floor", "main"]

TOP_SPEED = 12.8e-3
"""Top rod speed of the motor [m/s]: the fastest engineered drive at 0 N (lowering, the
tuned trapezoid and the optimised waveform, 12.78 mm/s in results/results.csv)."""


def schedule(config=None, cases=None):
    """(task, cases, TrackingState with the cases' schedules, references (C, E + 1)) of the
    tracking env ``config`` (default: PiezoLegsSpeed-v0's) on ``cases`` (default: the
    held-out set)."""
    c = make_config(**gym.spec("PiezoLegsSpeed-v0").kwargs) if config is None else config
    task = TrackingTask(c)
    o = task.options
    cases = held_out_cases("tracking") if cases is None else cases
    st = TrackingState(len(cases), o, task.episode_steps, c.control_period)
    st.reset(np.arange(len(cases)), track_draws(task, cases), np.zeros(len(cases)))
    n = np.arange(task.episode_steps + 1)
    refs = np.stack([reference_at(np.full(len(cases), k), st.levels, st.ramps, st.seg_start,
                                  st.ramp_len) for k in n], axis=1)
    return task, cases, st, refs


def metric_of(config, cases, speeds: np.ndarray) -> np.ndarray:
    """The task's own metric (rms_after_change, (C,) [m/s]) of rods whose mean speed over
    control period k is speeds[:, k - 1] [m/s] (C, E), through the task's estimator."""
    task, cases, st, refs = schedule(config, cases)
    period = task.config.control_period
    x = np.zeros(len(cases))
    for k in range(1, task.episode_steps + 1):
        x = x + speeds[:, k - 1] * period
        st.estimate_speed(x)
        st.reference = refs[:, k]
        st.update_metrics(np.full(len(cases), k), st.reference, st.estimate)
    return st.rms_after_change


def ideal_floor(config=None, cases=None, lead: int = 0) -> np.ndarray:
    """(a): the metric of a rod moving at the reference, ``lead`` periods ahead [m/s]."""
    task, cases, _, refs = schedule(config, cases)
    e = task.episode_steps
    idx = np.minimum(np.arange(e) + lead, e)
    return metric_of(task.config, cases, refs[:, idx])


def causal_floor(config=None, cases=None, cap: float = 1.0, top_speed: float = TOP_SPEED,
                 max_iter: int = 5000) -> np.ndarray:
    """(b): per case, the lowest metric [m/s] a causal controller can reach when the rod's
    speed over each control period stays within +/- cap x top_speed: up to each change the
    rod follows the reference exactly (the ideal rod), after it the speeds over the change's
    window are the box-constrained optimum of that window's RMS (convex, so global)."""
    from scipy.optimize import minimize

    task, cases, st, refs = schedule(config, cases)
    e, w, m = task.episode_steps, st.window, st.metric_steps
    vmax = cap * top_speed
    ideal = refs[:, :e]  # the ideal rod: speed r(k - 1) over period k (k = 1..e)
    out = np.zeros(len(cases))
    for c in range(len(cases)):
        rms = []
        for s in st.change_steps()[c]:
            s = int(s)
            n = min(m, e - s)
            if n <= 0:
                continue
            past = ideal[c, max(s - w + 1, 0):s]  # the periods before the change in the window
            past = np.concatenate([np.zeros(w - 1 - past.size), past])  # before the reset: x0
            r = refs[c, s + 1:s + n + 1]

            def f(u, past=past, r=r, n=n):
                seq = np.concatenate([past, u])  # periods s - w + 2 .. s + n
                cs = np.concatenate([[0.0], np.cumsum(seq)])
                k = np.arange(n) + w  # the estimate at s + 1 + i: mean of seq[i .. i + w - 1]
                est = (cs[k] - cs[k - w]) / w
                err = r - est
                val = np.sqrt(np.mean(err * err))
                if val == 0.0:
                    return 0.0, np.zeros(n)
                g_est = -err / (n * val)
                gc = np.concatenate([[0.0], np.cumsum(g_est[::-1])])[::-1]
                # u[j] is seq[j + w - 1], which enters the estimates i = j .. j + w - 1
                j = np.arange(n)
                grad = (gc[j] - gc[np.minimum(j + w, n)]) / w
                return val, grad

            u0 = np.clip(ideal[c, s:s + n], -vmax, vmax)
            res = minimize(f, u0, jac=True, method="L-BFGS-B", bounds=[(-vmax, vmax)] * n,
                           options={"maxiter": max_iter, "ftol": 1e-15, "gtol": 1e-12})
            rms.append(min(res.fun, f(u0)[0]))
        out[c] = np.mean(rms)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the floors here")
    ap.add_argument("--caps", default="1,2,4",
                    help="speed caps, multiples of the top speed (default 1,2,4)")
    ap.add_argument("--baseline", type=float, default=None,
                    help="the tuned PMD loop's mean metric [m/s], for the ratios (default: "
                         "--results' tracking summary, when present)")
    ap.add_argument("--results", default="results/closedloop/tracking/results.json",
                    help="piezo-eval's results.json to take the baseline from (default "
                         "results/closedloop/tracking/results.json)")
    args = ap.parse_args(argv)
    caps = [float(x) for x in args.caps.split(",") if x.strip()]
    base = args.baseline
    res_path = Path(args.results)
    if base is None and res_path.exists():
        summ = json.loads(res_path.read_text())["tasks"]["tracking"]["summary"]
        base = summ["pmd"]["rms_error_after_change_mean_mps"]
    _, cases, _, _ = schedule()
    out = {"cases": [cs.label for cs in cases], "top_speed_mps": TOP_SPEED,
           "pmd_mean_mps": base, "floors": {}}
    rows = [("ideal rod", ideal_floor()), ("ideal rod, one period ahead", ideal_floor(lead=1))]
    for cap in caps:
        rows.append((f"causal, within +/- {cap:g} x top speed", causal_floor(cap=cap)))
    print(f"{'floor':<36} {'mean [mm/s]':>12} {'x PMD':>7}  per case [mm/s]")
    for name, v in rows:
        ratio = v.mean() / base if base else float("nan")
        print(f"{name:<36} {v.mean() * 1e3:>12.4f} {ratio:>7.3f}  "
              + " ".join(f"{x * 1e3:.3f}" for x in v))
        out["floors"][name] = {"per_case_mps": v.tolist(), "mean_mps": float(v.mean()),
                               "ratio_to_pmd": ratio}
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
