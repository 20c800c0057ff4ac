"""How far does one Delta step move a loaded rod, and how fast must the table play to lift?

``python -m agents.studies.step_length [--json PATH]``

The position and speed-tracking tasks drive the motor in microstep mode: the driver plays
the Delta table at a commanded rate (:mod:`piezo_env.physics.microstep`). This study
measures, on the registered position env's motor and driver (its defaults: the stiction
law, the 100 mA driver), what one table cycle does to a rod under a hanging weight:

* **Quasi-statically** (the table played at :data:`QUASI_STATIC_RATE` steps/s, slow
  enough for every transient to die out within a few microsteps), the step is the
  unloaded step s0 less a fixed stroke per hand-over. While a pair carries the rod, its
  legs and contacts are strained by the load, x = -c L for a pair of compliance c [m/N];
  the other pair lands unstrained and walks beside it, so when the load has passed to it
  the rod has slid back by c L. Two hand-overs per cycle give, in closed form,

      s(L) = s0 - 2 c L   (lifting),   s(L) = -(s0 + 2 c L)   (lowering),

  with c the static sag per newton of the rod resting on one pair (:func:`one_pair_sag`)
  and s0 the unloaded step. Lifting stalls at L* = s0 / (2 c): with the calibrated set
  about 2.5 N, a quarter of the running motor's stall load. Above it a slowly played
  table walks a lifted load *down*.
* **At speed** the hand-overs are too short for the contacts to strain fully (the slip
  slope carries part of the load while they slide), so the loss per step shrinks with the
  rate and lifting resumes. :func:`speed_curve` maps the mean speed against the action
  at each load; :func:`lift_thresholds` is the smallest action that lifts each load.

The consequence for closed-loop control: under 4-6 N a final approach from below by
microsteps cannot work, the rod only rises at fast rates (and then overshoots by the
hand-over strokes); it can be approached from above, where slow lowering is monotone.
docs/drive_modes.md ("Under load") discusses what this means and what it assumes.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from agents.studies import write_json
from piezo_env.physics.microstep import MICROSTEPS_PER_STEP

__all__ = ["ENV_ID", "QUASI_STATIC_RATE", "LOADS", "ACTIONS", "make_core", "one_pair_sag",
           "quasi_static_steps", "speed_curve", "lift_thresholds", "main"]

ENV_ID = "PiezoLegsPosition-v0"

QUASI_STATIC_RATE = 10.0
"""Table steps per second of the quasi-static runs (81,920 microsteps/s, 0.4 % of the
largest rate): a cycle lasts 100 ms against transients of a few ms."""

LOADS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
"""Hanging weights of the study [N]."""

ACTIONS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98)
"""Microstep actions |a| of the speed curve (rate |a|^3 x the largest rate)."""

REST = 0.01
"""Time at rate 0 under the load before a run [s] (the sag settles in about 3 ms)."""

WINDOW = 0.02
"""Shortest measuring window of the speed curve [s] (at least 2 whole table cycles)."""


def make_core(n: int, env_kwargs: dict | None = None):
    """The batched core of ``n`` position-env motors (``env_kwargs`` for ``gym.make_vec``),
    reset with seed 0, and its microstep player."""
    import gymnasium as gym

    import piezo_env  # noqa: F401  (registers the envs)

    venv = gym.make_vec(ENV_ID, num_envs=n, **dict(env_kwargs or {}))
    venv.reset(seed=0)
    core = venv.unwrapped.core
    if not core.microstep:
        raise ValueError("the study needs the microstep action mode")
    venv.close()
    return core


def _check_loads(loads) -> np.ndarray:
    loads = np.asarray(loads, float).reshape(-1)
    if loads.size == 0 or not np.all(np.isfinite(loads) & (loads >= 0.0) & (loads <= 12.0)):
        raise ValueError(f"loads = {loads!r} is invalid: each must be in [0, 12] N")
    return loads


def _run(core, loads, actions, seconds: float) -> np.ndarray:
    """Rod positions [m] (steps + 1, N): REST at rate 0 under ``loads``, then constant
    ``actions`` (N,) for ``seconds``; row 0 is the position at the end of the rest."""
    n = core.num_envs
    core.set_load(np.arange(n), loads)
    zero = np.zeros((n, 1))
    period = core.config.control_period
    for _ in range(int(round(REST / period))):
        core.step(zero)
    a = np.asarray(actions, float).reshape(n, 1)
    xs = [core.state.rod_x.copy()]
    for _ in range(int(round(seconds / period))):
        core.step(a)
        xs.append(core.state.rod_x.copy())
    return np.asarray(xs)


def one_pair_sag(loads: Sequence[float], env_kwargs: dict | None = None) -> dict:
    """The static sag of the rod resting under ``loads`` [N] at table phase 0, where one
    pair carries the rod (checked: the other pair's normal forces are 0).

    Returns ``sag_m`` (L,) [m] (negative: down) and ``compliance_m_per_n``, the
    least-squares c of sag = -c L over the non-zero loads [m/N]."""
    loads = _check_loads(loads)
    core = make_core(loads.size, env_kwargs)
    x0 = core.state.rod_x.copy()
    xs = _run(core, loads, np.zeros(loads.size), 0.0)
    normal = core.normal  # (N, 4) after the rest
    pair_a, pair_b = normal[:, [0, 2]].sum(axis=1), normal[:, [1, 3]].sum(axis=1)
    if not np.all((pair_a == 0.0) | (pair_b == 0.0)):
        raise RuntimeError("at table phase 0 both pairs touch the rod: the sag is not one "
                           "pair's (a changed table?)")
    sag = xs[0] - x0
    loaded = loads > 0.0
    c = float(-(sag[loaded] @ loads[loaded]) / (loads[loaded] @ loads[loaded])) \
        if loaded.any() else float("nan")
    return {"sag_m": sag, "compliance_m_per_n": c}


def quasi_static_steps(loads: Sequence[float], env_kwargs: dict | None = None,
                       rate: float = QUASI_STATIC_RATE) -> dict:
    """Mean rod displacement per table cycle [m] at ``rate`` steps/s, lifting and
    lowering, over the second of two cycles (the first starts from the rest's sag).

    Returns ``lift_m`` and ``lower_m`` (L,), and ``predicted_lift_m`` /
    ``predicted_lower_m`` (L,) from the closed form (module docstring) with s0 the
    measured unloaded lifting step and c from :func:`one_pair_sag`, and ``stall_n``,
    L* = s0 / (2 c)."""
    loads = _check_loads(loads)
    core = make_core(2 * loads.size, env_kwargs)
    max_rate = core.player.max_rate / MICROSTEPS_PER_STEP  # steps/s
    if not 0.0 < rate <= 0.01 * max_rate:
        raise ValueError(f"rate = {rate!r} steps/s is invalid: quasi-static means (0, "
                         f"{0.01 * max_rate:g}] steps/s (1 % of the largest rate)")
    a = (rate / max_rate) ** (1.0 / core.config.rate_curve)
    actions = np.concatenate([np.full(loads.size, a), np.full(loads.size, -a)])
    period = core.config.control_period
    xs = _run(core, np.concatenate([loads, loads]), actions, 2.0 / rate)
    k1 = int(round(1.0 / rate / period))  # one cycle in control periods
    step = xs[2 * k1] - xs[k1]
    lift, lower = step[:loads.size], step[loads.size:]
    if loads[0] != 0.0:
        s0 = float(quasi_static_steps([0.0], env_kwargs, rate)["lift_m"][0])
    else:
        s0 = float(lift[0])
    c = one_pair_sag([ld for ld in loads if ld > 0.0] or [1.0], env_kwargs)[
        "compliance_m_per_n"]
    return {"rate_steps_per_s": rate, "lift_m": lift, "lower_m": lower,
            "s0_m": s0, "compliance_m_per_n": c,
            "predicted_lift_m": s0 - 2.0 * c * loads,
            "predicted_lower_m": -(s0 + 2.0 * c * loads), "stall_n": s0 / (2.0 * c)}


def speed_curve(loads: Sequence[float] = LOADS, actions: Sequence[float] = ACTIONS,
                env_kwargs: dict | None = None) -> dict:
    """Mean rod speed [m/s] at constant microstep actions, lifting (+a) and lowering
    (-a), under each load: (L, A) each, measured over whole table cycles (at least 2 and
    at least :data:`WINDOW`) after one settling cycle (at least 5 ms)."""
    loads = _check_loads(loads)
    acts = np.asarray(actions, float).reshape(-1)
    if acts.size == 0 or not np.all((acts > 0.0) & (acts <= 1.0)):
        raise ValueError(f"actions = {actions!r} is invalid: each must be in (0, 1]")
    nl, na = loads.size, acts.size
    core = make_core(2 * nl * na, env_kwargs)
    period = core.config.control_period
    f = acts ** core.config.rate_curve * core.player.max_rate / MICROSTEPS_PER_STEP  # steps/s
    cycles = np.maximum(2, np.ceil(WINDOW * f))
    start = np.maximum(1.0 / f, 0.005)
    k0 = np.round(start / period).astype(int)
    k1 = k0 + np.round(cycles / f / period).astype(int)
    seconds = float(k1.max() * period)
    sign = np.repeat([1.0, -1.0], nl * na)
    a = sign * np.tile(np.tile(acts, nl), 2)
    ld = np.tile(np.repeat(loads, na), 2)
    xs = _run(core, ld, a, seconds)
    kk0, kk1 = np.tile(k0, 2 * nl), np.tile(k1, 2 * nl)
    cols = np.arange(xs.shape[1])
    v = (xs[kk1, cols] - xs[kk0, cols]) / ((kk1 - kk0) * period)
    v = v.reshape(2, nl, na)
    return {"loads_n": loads, "actions": acts, "rate_steps_per_s": f,
            "lift_mps": v[0], "lower_mps": v[1]}


def lift_thresholds(curve: dict) -> np.ndarray:
    """(L,) the smallest action of ``curve`` (:func:`speed_curve`) from which every larger
    action of the curve lifts the load (speed > 0); NaN where none does."""
    up = curve["lift_mps"] > 0.0
    acts = curve["actions"]
    out = np.full(up.shape[0], np.nan)
    for i, row in enumerate(up):
        if row[-1]:
            j = len(row) - 1
            while j > 0 and row[j - 1]:
                j -= 1
            out[i] = acts[j]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    qs = quasi_static_steps(LOADS)
    print(f"quasi-static ({qs['rate_steps_per_s']:g} steps/s): s0 = {qs['s0_m'] * 1e9:.1f} nm, "
          f"one pair's compliance c = {qs['compliance_m_per_n'] * 1e9:.1f} nm/N, lifting "
          f"stalls at s0 / 2c = {qs['stall_n']:.2f} N")
    print(f"{'load [N]':>8} {'lift [nm/step]':>15} {'closed form':>12} {'lower':>9} "
          f"{'closed form':>12}")
    for i, ld in enumerate(LOADS):
        print(f"{ld:>8.1f} {qs['lift_m'][i] * 1e9:>15.1f} {qs['predicted_lift_m'][i] * 1e9:>12.1f} "
              f"{qs['lower_m'][i] * 1e9:>9.1f} {qs['predicted_lower_m'][i] * 1e9:>12.1f}")
    cv = speed_curve()
    thr = lift_thresholds(cv)
    print("mean speed [mm/s] against the action, lifting (lowering in brackets)")
    print(f"{'action':>6} " + " ".join(f"{ld:>13.0f} N" for ld in LOADS))
    for j, a in enumerate(cv["actions"]):
        print(f"{a:>6.2f} " + " ".join(
            f"{cv['lift_mps'][i, j] * 1e3:>6.2f} ({cv['lower_mps'][i, j] * 1e3:>6.2f})"
            for i in range(len(LOADS))))
    print("smallest lifting action: " + ", ".join(
        f"{ld:g} N: {t:.2f}" for ld, t in zip(LOADS, thr, strict=True)))
    out = {"loads_n": list(LOADS),
           "quasi_static": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                            for k, v in qs.items()},
           "speed_curve": {k: v.tolist() for k, v in cv.items()},
           "lift_threshold_action": [None if np.isnan(t) else float(t) for t in thr]}
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
