"""How far past its target must a heavy load go before it can be held there at rest?

``python -m agents.studies.lift_overshoot [--json PATH]``

Under a hanging weight above the stall of slow lifting (L* = s0 / (2 c), about 2.5 N;
:mod:`agents.studies.step_length`) the Delta table lifts the rod only when played fast,
and a fast lift that stops leaves the rod to slide back as its contacts take up the
static strain. Played slowly, the table moves the rod along a sawtooth: while one pair
(or both together) carries the rod, the rod rises with the legs' stroke; at each
hand-over it drops by the new pair's strain. So a rod at rest can rise at most to the end
of the rising segment it sits on ("the climb"); further up, only a fast lift gets it.

A lifting move that ends held at rest at the target T therefore ends with a climb (or a
slow descent) from a rest reached after the last fast lift, and its overshoot is at
least P - H, with P the peak of that last fast lift and H the highest point the rod can
then climb to. This study measures P - H over a family of stops on the position env's
motor and driver (:func:`play_stops`): a jog at action 0.98 from rest (``jog_time``), a
linear ramp of the rate down to ``end_action`` (``ramp_time``), on at that rate until the
table reaches ``stop_phase`` (the last control period lands on it exactly), a rest of
:data:`WAIT`, then a climb at :data:`CLIMB_RATE` for half a table cycle. Per load the
smallest P - H over the family is the **overshoot floor** of a controller that settles
lifts at rest; the smallest P - R (R the rest after the stop) is the smallest slide-back.

What it is not: a proof over every possible drive. The family covers abrupt stops, ramps
from 0.5 to 4 ms and every stop phase at 1/24 of a cycle; a controller that keeps
walking at the stall rate can stay near the target without a stop, but its position
ripples by 60 to 230 nm peak to peak at 3-6 N (:func:`stall_ripple`), so it does not
hold within 10 nm. docs/drive_modes.md ("Under load") discusses the result.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from agents.studies import write_json
from agents.studies.step_length import REST, make_core
from piezo_env.physics.microstep import MICROSTEPS_PER_STEP

__all__ = ["StopProfile", "LOADS", "JOG_ACTION", "WAIT", "CLIMB_RATE", "profile_grid",
           "play_stops", "floors", "stall_ripple", "main"]

LOADS = (3.0, 4.0, 5.0, 6.0)
"""Hanging weights of the study [N] (all above the stall of slow lifting)."""

JOG_ACTION = 0.98
"""Microstep action of the jog (the top speed at every load)."""

WAIT = 5e-3
"""Rest at rate 0 after the stop [s] (the slide-back settles in about 2 ms)."""

CLIMB_RATE = 20.0
"""Table steps per second of the climb after the rest (quasi-static: a rising segment of
0.15 to 0.2 cycles takes 7.5 to 10 ms against transients of a few ms)."""

CLIMB_CYCLES = 0.5
"""Length of the climb [table cycles] (a rising segment and the hand-over after it)."""


@dataclass(frozen=True)
class StopProfile:
    """One way to end a fast lift (times in s, actions in action units, phase in cycles)."""

    jog_time: float
    """Time at :data:`JOG_ACTION` from rest [s], (0, 0.1]."""
    ramp_time: float
    """Linear ramp of the rate from the jog's down to ``end_action``'s [s], [0, 0.1]."""
    end_action: float
    """Action at the end of the ramp, kept until the stop phase, (0, 1]."""
    stop_phase: float
    """Table phase at the stop [cycles], [0, 1)."""

    def __post_init__(self):
        for name, lo, hi, lo_open, hi_open in (("jog_time", 0.0, 0.1, True, False),
                                               ("ramp_time", 0.0, 0.1, False, False),
                                               ("end_action", 0.0, 1.0, True, False),
                                               ("stop_phase", 0.0, 1.0, False, True)):
            v = getattr(self, name)
            ok = np.isfinite(v) and (v > lo if lo_open else v >= lo) and \
                (v < hi if hi_open else v <= hi)
            if not ok:
                raise ValueError(f"{name} = {v!r} is invalid: it must be in "
                                 f"{'(' if lo_open else '['}{lo:g}, {hi:g}"
                                 f"{')' if hi_open else ']'}")


def profile_grid(jog_times: Sequence[float] = (0.3e-3, 1e-3, 3e-3),
                 ramp_times: Sequence[float] = (0.0, 0.5e-3, 1e-3, 2e-3, 4e-3),
                 end_actions: Sequence[float] = (0.4, 0.5, 0.6, 0.7, 0.8, 0.9),
                 phases: int = 24) -> list[StopProfile]:
    """The study's family: every combination, the stop phases k / ``phases``."""
    if not 1 <= int(phases) <= 1024:
        raise ValueError(f"phases = {phases!r} is invalid: it must be in [1, 1024]")
    return [StopProfile(j, r, e, k / int(phases)) for j, r, e, k in
            itertools.product(jog_times, ramp_times, end_actions, range(int(phases)))]


def play_stops(loads: Sequence[float], profiles: Sequence[StopProfile],
               env_kwargs: dict | None = None, wait: float = WAIT,
               climb_rate: float = CLIMB_RATE, jog_action: float = JOG_ACTION) -> dict:
    """Play every profile under every load, all in one batch of motors.

    Returns ``peak_m``, ``stop_m``, ``rest_m`` and ``climb_m`` (L, P) [m], heights above
    the rod's position at rest before the jog: P (the highest point before the climb), the
    height at the end of the stop's control period, R (after the rest) and H (the highest
    point of the rest and the climb); ``slide_m`` = P - R and
    ``floor_m`` = P - H."""
    loads = np.asarray(loads, float).reshape(-1)
    if loads.size == 0 or not np.all(np.isfinite(loads) & (loads >= 0.0) & (loads <= 12.0)):
        raise ValueError(f"loads = {loads!r} is invalid: each must be in [0, 12] N")
    profiles = list(profiles)
    if not profiles or not all(isinstance(p, StopProfile) for p in profiles):
        raise ValueError("profiles must be a non-empty sequence of StopProfile")
    if not 0.0 < wait <= 0.1:
        raise ValueError(f"wait = {wait!r} is invalid: it must be in (0, 0.1] s")
    if not 0.0 < jog_action <= 1.0:
        raise ValueError(f"jog_action = {jog_action!r} is invalid: it must be in (0, 1]")
    nl, npf = loads.size, len(profiles)
    n = nl * npf
    core = make_core(n, env_kwargs)
    period, m = core.config.control_period, MICROSTEPS_PER_STEP
    r_max, curve = core.player.max_rate, core.config.rate_curve
    if not 0.0 < climb_rate <= 0.01 * r_max / m:
        raise ValueError(f"climb_rate = {climb_rate!r} steps/s is invalid: quasi-static "
                         f"means (0, {0.01 * r_max / m:g}] steps/s")
    jog = np.tile([p.jog_time for p in profiles], nl)
    ramp = np.tile([p.ramp_time for p in profiles], nl)
    r_end = np.tile([p.end_action ** curve * r_max for p in profiles], nl)
    phase = np.tile([p.stop_phase for p in profiles], nl)
    r_jog = jog_action ** curve * r_max
    core.set_load(np.arange(n), np.repeat(loads, npf))
    zero = np.zeros((n, 1))
    for _ in range(int(round(REST / period))):
        core.step(zero)
    x0 = core.state.rod_x.copy()
    wait_steps = int(round(wait / period))
    climb_steps = int(round(CLIMB_CYCLES / climb_rate / period))
    stopped_at = np.full(n, -1)  # the step at which the stop period was played
    peak = np.full(n, -np.inf)
    rest = np.full(n, np.nan)
    at_stop = np.full(n, np.nan)
    climb = np.full(n, -np.inf)
    k = 0
    limit = int(round((jog.max() + ramp.max()) / period)) + int(1.0 / (r_end.min() / m)
                                                                 / period) + 2
    while True:
        t = k * period
        moving = stopped_at < 0
        f = np.clip((t - jog) / np.where(ramp > 0.0, ramp, 1.0), 0.0, 1.0)
        f = np.where(t < jog, 0.0, np.where(ramp > 0.0, f, 1.0))
        rate = r_jog + (r_end - r_jog) * f
        seeking = moving & (t >= jog + ramp)
        here = np.mod(core.table_position, m) / m
        gap = np.mod(phase - here, 1.0)
        last = seeking & (gap * m <= rate * period)
        rate = np.where(last, gap * m / period, rate)
        since = k - stopped_at
        in_climb = ~moving & (since > wait_steps)
        rate = np.where(moving, rate, np.where(in_climb, climb_rate * m, 0.0))
        a = (rate / r_max) ** (1.0 / curve)
        core.step(a[:, None])
        x = core.state.rod_x - x0
        peak = np.where(moving | (since <= wait_steps), np.maximum(peak, x), peak)
        rest = np.where(~moving & (since == wait_steps), x, rest)
        at_stop = np.where(last, x, at_stop)
        climb = np.where(~moving & (since >= wait_steps), np.maximum(climb, x), climb)
        stopped_at = np.where(last, k, stopped_at)
        k += 1
        if np.all(~moving & (k - stopped_at > wait_steps + climb_steps)):
            break
        if k > limit + wait_steps + climb_steps + 1:
            raise RuntimeError("a stop profile did not reach its stop phase")
    shape = (nl, npf)
    out = {"peak_m": peak.reshape(shape), "rest_m": rest.reshape(shape),
           "stop_m": at_stop.reshape(shape),
           "climb_m": climb.reshape(shape)}
    out["slide_m"] = out["peak_m"] - out["rest_m"]
    out["floor_m"] = out["peak_m"] - out["climb_m"]
    return out


def floors(loads: Sequence[float], profiles: Sequence[StopProfile], result: dict) -> list:
    """Per load: the smallest P - H (the overshoot floor) and P - R (the slide-back) with
    the profiles that reach them, and the floor per jog time (``floor_by_jog_m``, jog time
    [s] -> floor [m]: the longest jog starts its stop at the top speed, as a long move
    does)."""
    jogs = np.array([p.jog_time for p in profiles])
    rows = []
    for i, ld in enumerate(np.asarray(loads, float).reshape(-1)):
        fl, sl = result["floor_m"][i], result["slide_m"][i]
        jf, js = int(np.argmin(fl)), int(np.argmin(sl))
        rows.append({"load_n": float(ld), "floor_m": float(fl[jf]),
                     "floor_profile": asdict(profiles[jf]),
                     "slide_m": float(sl[js]), "slide_profile": asdict(profiles[js]),
                     "floor_by_jog_m": {f"{j:g}": float(fl[jogs == j].min())
                                        for j in sorted(set(jogs.tolist()))}})
    return rows


def stall_ripple(loads: Sequence[float], offsets: Sequence[float] = (-0.01, 0.0, 0.01),
                 env_kwargs: dict | None = None, seconds: float = 0.03) -> dict:
    """How still a rod walking at about the stall rate stays: per load [N] and action
    offset from the stall action (the stall-rate line of
    :class:`~agents.closedloop.approach.FromAbove`), after a 3 ms jog and 10 ms at
    that action, the mean speed [m/s] and the peak-to-peak of the 100 us samples about
    their straight-line trend [m] over ``seconds``: ``speed_mps`` and ``ripple_m`` (L, O),
    and ``actions`` (L, O)."""
    from agents.closedloop.approach import FromAbove

    loads = np.asarray(loads, float).reshape(-1)
    if loads.size == 0 or not np.all(np.isfinite(loads) & (loads >= 3.0) & (loads <= 12.0)):
        raise ValueError(f"loads = {loads!r} is invalid: each must be in [3, 12] N (the "
                         "stall-rate line is fitted at 3-6 N)")
    offs = np.asarray(offsets, float).reshape(-1)
    if offs.size == 0 or not np.all(np.abs(offs) <= 0.2):
        raise ValueError(f"offsets = {offsets!r} is invalid: each must be in [-0.2, 0.2]")
    if not 0.005 <= seconds <= 1.0:
        raise ValueError(f"seconds = {seconds!r} is invalid: it must be in [0.005, 1] s")
    nl, no = loads.size, offs.size
    core = make_core(nl * no, env_kwargs)
    period, r_max, curve = core.config.control_period, core.player.max_rate, \
        core.config.rate_curve
    stall = (FromAbove().stall_rate(loads) / r_max) ** (1.0 / curve)
    acts = np.clip(stall[:, None] + offs[None, :], 0.0, 1.0)
    core.set_load(np.arange(nl * no), np.repeat(loads, no))
    for a, steps in ((0.0, REST), (JOG_ACTION, 3e-3), (None, 0.01)):
        act = np.full(nl * no, a) if a is not None else acts.reshape(-1)
        for _ in range(int(round(steps / period))):
            core.step(act[:, None])
    xs = []
    for _ in range(int(round(seconds / period))):
        core.step(acts.reshape(-1, 1))
        xs.append(core.state.rod_x.copy())
    xs = np.asarray(xs)
    k = np.arange(xs.shape[0])
    fit = np.polynomial.polynomial.polyfit(k, xs, 1)  # (2, N)
    resid = xs - (fit[0][None, :] + fit[1][None, :] * k[:, None])
    return {"loads_n": loads, "actions": acts,
            "speed_mps": (fit[1] / period).reshape(nl, no),
            "ripple_m": (resid.max(axis=0) - resid.min(axis=0)).reshape(nl, no)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    profiles = profile_grid()
    res = play_stops(LOADS, profiles)
    rows = floors(LOADS, profiles, res)
    print(f"{len(profiles)} stop profiles per load; heights in um")
    jogs = list(rows[0]["floor_by_jog_m"])
    print(f"{'load [N]':>8} {'floor P-H':>10} {'slide P-R':>10} "
          + " ".join(f"{'jog ' + f'{float(j) * 1e3:g} ms':>11}" for j in jogs)
          + "  profile of the floor (jog, ramp [ms], end action, stop phase)")
    for r in rows:
        p = r["floor_profile"]
        print(f"{r['load_n']:>8.1f} {r['floor_m'] * 1e6:>10.2f} {r['slide_m'] * 1e6:>10.2f} "
              + " ".join(f"{r['floor_by_jog_m'][j] * 1e6:>11.2f}" for j in jogs)
              + f"  {p['jog_time'] * 1e3:g}, {p['ramp_time'] * 1e3:g}, {p['end_action']:g}, "
              f"{p['stop_phase']:.3f}")
    rip = stall_ripple(LOADS)
    print("walking at about the stall action (offsets -0.01, 0, +0.01): mean speed [mm/s], "
          "ripple peak to peak [nm]")
    for i, ld in enumerate(LOADS):
        print(f"{ld:>8.1f} " + "  ".join(
            f"a {rip['actions'][i, j]:.3f}: {rip['speed_mps'][i, j] * 1e3:+.3f}, "
            f"{rip['ripple_m'][i, j] * 1e9:.0f}" for j in range(rip['actions'].shape[1])))
    if args.json:
        write_json(args.json, {"loads_n": list(LOADS), "profiles": len(profiles),
                               "wait_s": WAIT, "climb_rate_steps_per_s": CLIMB_RATE,
                               "jog_action": JOG_ACTION, "floors": rows,
                               "stall_walk": {k: v.tolist() for k, v in rip.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
