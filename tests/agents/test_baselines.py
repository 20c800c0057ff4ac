"""Open-loop baselines: the driver limits as the env applies them, the batched runner
against simulate(), the env itself, and a quick optimisation sweep."""

from __future__ import annotations

import numpy as np
import pytest

from agents.openloop import baselines as bl
from agents.openloop import registry
from agents.openloop.optimise import Lockstep
from piezo_env.physics import Trapezoid, simulate
from piezo_env.physics.params import calibrated_params

P = calibrated_params()
LIM = bl.DriverLimits()


def test_registry_orders_and_labels_the_baselines():
    assert bl.BASELINES == tuple(registry.REGISTRY) == (
        "paper", "sinusoid", "tuned", "optimised_range", "optimised")
    assert bl.LABELS == {n: b.label for n, b in registry.REGISTRY.items()}


def test_sweep_context_builds_each_baseline_once(monkeypatch):
    """A builder's drives are built on first use and shared; a cycle is an error."""
    calls = []

    def build(ctx):
        calls.append(1)
        return [bl.PAPER] * len(ctx.loads)

    reg = {**registry.REGISTRY, "twice": registry.Baseline("x", build),
           "loop": registry.Baseline("y", lambda ctx: ctx.get("loop"))}
    monkeypatch.setattr(registry, "REGISTRY", reg)
    ctx = registry.SweepContext(P, bl.SweepSettings(loads=(0.0, 1.0), direction="lift"))
    assert ctx.get("twice") == [bl.PAPER] * 2 and ctx.get("twice") and len(calls) == 1
    with pytest.raises(ValueError, match="depends on itself"):
        ctx.get("loop")


def test_drive_voltages_respect_the_limits():
    fast = bl.DriveSpec("trapezoid", 2500.0, 90.0, 180.0, 0.1)  # too steep: limited
    v = bl.drive_voltages([bl.PAPER, fast], "lift", LIM, P, 800)
    assert v.min() >= LIM.voltage_min - 1e-12 and v.max() <= LIM.voltage_max + 1e-12
    slope = np.abs(np.diff(v, axis=0)).max() / bl.DEFAULT_DT
    assert slope <= LIM.slew_rate(P) * (1 + 1e-9)
    assert np.isclose(slope, LIM.slew_rate(P))  # the steep one is clipped


def test_tuned_trapezoid_ramp_stays_within_the_slew_limit():
    for f in (500.0, 1500.0, 2500.0):
        sp = bl.trapezoid_spec([f, 0.0, 120.0], LIM, P)
        ramp_slope = LIM.span / (sp.ramp_fraction / f)
        assert ramp_slope <= LIM.slew_rate(P) * (1 + 1e-6)


def test_batched_runner_matches_simulate():
    loads = np.array([0.0, 3.0, 6.0])
    s = bl.SweepSettings(loads=tuple(loads), direction="lift")
    res = bl._evaluate_specs(P, [bl.PAPER] * 3, loads, s, duration=0.02, measure_from=0.5)
    ref = simulate(P, Trapezoid(), load=loads, duration=0.02)
    n = int(0.01 * 925)
    assert np.allclose(res.speed, ref.mean_speed(n), rtol=2e-3)


def test_paper_baseline_matches_the_env():
    """The paper trapezoid played through the env (channels mode, targets sampled at the
    control points) gives the baseline's speed."""
    from piezo_env.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(1, seed=0, load=2.0)
    c = venv.config
    venv.reset()
    drive = Trapezoid()
    speeds, times = [], []
    for k in range(1, c.episode_duration and int(round(c.episode_duration / c.control_period))
                   + 1):
        v = drive.channels(k * c.control_period)
        a = (v - c.voltage_min) / (0.5 * (c.voltage_max - c.voltage_min)) - 1.0
        _, _, _, info = venv.step(a[None].astype(np.float32))
        speeds.append(info[0]["rod_speed_mps"])
        times.append(k * c.control_period)
    t = np.array(times)
    w = t > t[-1] / 2
    env_speed = np.mean(np.array(speeds)[w]) * 1e3
    s = bl.SweepSettings(loads=(2.0,), direction="lift")
    res = bl._evaluate_specs(P, [bl.PAPER], np.array([2.0]), s, duration=0.02,
                             measure_from=0.5)
    assert env_speed == pytest.approx(res.speed[0] * 1e3, rel=0.01)


def test_lockstep_gathers_calls():
    import scipy.optimize

    calls = []

    def batch(b):
        calls.append(sum(len(x) for x in b.values()))
        return {i: ((X - i) ** 2).sum(axis=1) for i, X in b.items()}

    def job(i):
        return lambda vec, scalar: scipy.optimize.minimize(
            scalar, [0.0], method="Nelder-Mead", options={"maxiter": 30}).x[0]

    out = Lockstep(batch).run([job(1), job(2), job(3)])
    assert np.allclose(out, [0, 1, 2], atol=1e-2)
    assert max(calls) == 3  # the three optimisers were evaluated together


def test_quick_sweep_and_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PIEZO_BASELINE_CACHE", str(tmp_path))
    s = bl.SweepSettings(loads=(0.0, 4.0), direction="lift", budget=bl.Budget.quick())
    logs = []
    data = bl.baseline_sweep(P, s, log=logs.append)
    assert set(data["baselines"]) == set(bl.BASELINES)
    paper = [r["speed_mm_s"] for r in data["baselines"]["paper"]]
    tuned = [r["speed_mm_s"] for r in data["baselines"]["tuned"]]
    opt = [r["speed_mm_s"] for r in data["baselines"]["optimised"]]
    rng = [r["speed_mm_s"] for r in data["baselines"]["optimised_range"]]
    assert paper[0] == pytest.approx(5.07, abs=0.3)  # the calibration (eq. 22)
    assert all(t >= p - 1e-9 for t, p in zip(tuned, paper, strict=True))
    assert all(o >= r - 1e-9 for o, r in zip(opt, rng, strict=True))
    for rows in data["baselines"].values():
        for r in rows:
            assert r["current_limit_use"] <= 1.0 + 1e-6
            assert r["drive"]["frequency"] <= LIM.max_frequency + 1e-9
    assert list(tmp_path.glob("lift-*.json"))
    again = bl.baseline_sweep(P, s, log=logs.append)
    assert again == data and "cached" in logs[-1]


def test_sweep_does_not_depend_on_thread_scheduling(monkeypatch):
    """The optimisers run in threads; each problem's random generator is drawn before they
    start, so the sweep is the same when the first problem's thread starts late (with a
    generator shared across threads it would draw the others' starting points)."""
    import threading
    import time

    s = bl.SweepSettings(loads=(0.0, 4.0), direction="lift", budget=bl.Budget.quick())
    first = bl.compute_sweep(P, s, log=lambda *a: None)
    base = threading.Thread
    created = []

    class LateFirst(base):
        def __init__(self, *args, target=None, **kw):
            idx = len(created)
            created.append(idx)

            def run(*a):
                if idx == 0:
                    time.sleep(0.05)  # the others draw first
                target(*a)

            super().__init__(*args, target=run, **kw)

    monkeypatch.setattr(threading, "Thread", LateFirst)
    again = bl.compute_sweep(P, s, log=lambda *a: None)
    assert len(created) >= 2
    for name in bl.BASELINES:
        assert [r["drive"] for r in again["baselines"][name]] == \
            [r["drive"] for r in first["baselines"][name]]
