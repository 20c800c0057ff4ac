"""Speed bound of any drive: the analytic kinematic bound's arithmetic, and the general
four-channel drive against the baselines' evaluation path."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from agents.openloop import baselines as bl
from agents.studies import bound as bd
from piezo_env.physics.params import calibrated_params

P = calibrated_params()
LIM = bl.DriverLimits()
# the tuned trapezoid's shape at 0 N lifting: 2500 Hz, the slew limit's minimum ramp
TUNED_LIKE = bl.trapezoid_spec([2500.0, 0.0, 146.25], LIM, P)


def test_default_limits_are_the_env_defaults():
    assert bd.default_limits() == bl.DriverLimits(0.0, 24.0, 0.1, 2500.0)


def test_free_tip_ceiling_arithmetic():
    """2 x slew x 3 L^2 d_eff / (8 h L), computed here from MotorParams' fields alone."""
    d_eff = P.d33 * P.actuation_scale
    gain = 3.0 * P.length**2 * d_eff / (8.0 * P.stack_height * P.length)
    eps_free = P.permittivity + d_eff * d_eff * P.youngs_modulus
    c_channel = 2.0 * eps_free * P.width * P.stack_height / P.length
    slew = 0.1 / c_channel
    expected = gain * 2.0 * slew * 1e3  # mm/s
    a = bd.analytic_bounds(P, LIM, loads=(0.0, 6.0))
    assert a["free_tip_ceiling_mm_s"] == pytest.approx(expected, rel=1e-6)
    assert 16.0 < expected < 17.5
    g = a["tip_gain_m_per_v"]
    assert g["fem"] == pytest.approx(gain, rel=1e-6)
    assert g["reduced"] == pytest.approx(gain, rel=1e-6)
    # the overdamped leg's impulse response never changes sign: no amplification
    for imp in a["impulse_response"].values():
        assert imp["min_relative"] >= -1e-9
        assert imp["l1_over_dc"] == pytest.approx(1.0, abs=1e-5)
        assert imp["min_damping_ratio"] > 1.0
    # slip estimate: L0 / (k N)
    r6 = a["rows"][1]
    slip = 6.0 / (P.friction_slope_lift * P.preload) * 1e3
    assert r6["slip_to_carry_load_mm_s"] == pytest.approx(slip)
    assert r6["slip_corrected_estimate_mm_s"] == pytest.approx(expected - slip)
    stroke = 2.0 * 2.0 * gain * 24.0 * 2500.0 * 1e3
    assert a["stroke_estimate_unloaded_mm_s"] == pytest.approx(min(stroke, expected), rel=1e-6)


def test_general_drive_reproduces_the_tuned_trapezoid():
    """The trapezoid's four channel waveforms as independent general-drive channels give
    the baselines' speed (within 1 %), and so do the optimisers' steep-edged seeds."""
    loads = np.array([0.0, 4.0])
    s = bl.SweepSettings(loads=tuple(loads), direction="lift")
    ref = bl._evaluate_specs(P, [TUNED_LIKE] * 2, loads, s, duration=0.01,
                             measure_from=0.5).speed
    drives = [bd.from_spec(TUNED_LIKE, LIM), bd.from_spec(TUNED_LIKE, LIM, "table", 16, 4.0),
              bd.from_spec(TUNED_LIKE, LIM, "fourier", 3, 4.0)]
    flat = [d for d in drives for _ in loads]
    got = bd.evaluate(P, flat, np.tile(loads, len(drives)), LIM, duration=0.01).speed
    assert np.allclose(got.reshape(len(drives), 2), ref[None, :], rtol=0.01)
    assert ref[0] > 0.011  # the tuned-like drive, ~12.7 mm/s


def test_general_voltages_respect_the_limits():
    """Arbitrary targets (beyond the rails, steep) are clipped and slew-limited."""
    rng = np.random.default_rng(1)
    drives = [bd.GeneralDrive("table", 2500.0, tuple(map(tuple, rng.uniform(-12, 36, (4, 16))))),
              bd.GeneralDrive("fourier", 1800.0, tuple(map(tuple, rng.uniform(-30, 30, (4, 7)))))]
    v = bd.general_voltages(drives, LIM, P, 400)
    assert v.min() >= LIM.voltage_min and v.max() <= LIM.voltage_max
    slope = np.abs(np.diff(v, axis=0)).max() / bl.DEFAULT_DT
    assert slope == pytest.approx(LIM.slew_rate(P), rel=1e-9)  # the limit is reached
    # channels are independent: the four differ
    assert not np.allclose(v[:, 0, 0], v[:, 0, 1])


def test_space_round_trip_and_targets():
    sp = bd.Space("fourier", 3, LIM, 800.0)
    x = np.array([lo + 0.3 * (hi - lo) for lo, hi in sp.bounds()])
    d = sp.to_drive(x)
    assert np.allclose(sp.to_x(d), x)
    ph = np.linspace(0, 1, 7)
    t = ph / d.frequency
    assert np.allclose(bd._targets([d], t)[:, 0], d.targets_at_phase(ph))
    tab = bd.resample(d, "table", 32)
    assert np.allclose(tab.targets_at_phase(np.arange(32) / 32), d.targets_at_phase(
        np.arange(32) / 32))
    assert bd.GeneralDrive.from_dict(d.to_dict()) == d


def test_optimiser_never_loses_its_seed():
    """A tiny lock-step DE + Nelder-Mead run returns at least its seed's speed."""
    sp = bd.Space("fourier", 2, LIM, 800.0)
    seed = bd.from_spec(TUNED_LIKE, LIM, "fourier", 2, 4.0)
    b = dataclasses.replace(bd.BoundBudget.named("tiny"), opt_duration=0.003)
    out = bd.optimise(P, [{"space": sp, "load": 2.0, "seeds": [seed], "popsize": 6,
                           "maxiter": 1, "nm_iter": 3}], b, log=lambda *a: None)[0]
    assert out["value"] >= out["seed_value"] - 1e-9
    assert out["drive"].frequency <= LIM.max_frequency


@pytest.mark.slow
def test_tiny_study_runs(tmp_path, monkeypatch):
    """The whole study at a tiny budget (needs the baselines' sweep: minutes uncached)."""
    monkeypatch.setenv("PIEZO_BASELINE_CACHE", "runs/baseline_cache")
    out = bd.study(bd.BoundBudget.named("tiny"), log=lambda *a: None)
    for r in out["rows"]:
        assert r["general_best_mm_s"] >= r["tuned_general_path_mm_s"] - 1e-9
        assert r["general_best_mm_s"] <= r["free_tip_ceiling_mm_s"]
        # peaks may pass the free-tip ceiling (elastic rebound of the legs), not by much
        assert r["tip_check"]["peak_tip_velocity_mm_s"] <= r["free_tip_ceiling_mm_s"] * 1.3
    assert "5000" in bd.format_table(out)


# --------------------------------------------------------------------------- reference
# ``tests/reference/bound_optimise.json`` was written by ``python tests/agents/test_bound.py``
# (the writer at the bottom) from the optimiser as it was before it shared its differential
# evolution + Nelder-Mead job with the baselines' optimiser.
REFERENCE = Path(__file__).parents[1] / "reference" / "bound_optimise.json"


def _reference_case() -> list[dict]:
    """Tiny-budget lock-step runs: two problems in the Fourier space (two frequency caps)
    started from a slow drive, then one in the table space; drives, values and evaluation
    counts as JSON data (the seeds do not win, so every draw and call shows)."""
    b = bd.BoundBudget.named("tiny")
    lim_hi = dataclasses.replace(LIM, max_frequency=5000.0)
    four = bd.Space("fourier", 2, LIM, 800.0)
    four_hi = bd.Space("fourier", 2, lim_hi, 800.0)
    table = bd.Space("table", 8, LIM, 800.0)
    slow = bd.from_spec(bl.DriveSpec("trapezoid", 900.0, 40.0, 180.0, 0.25), LIM,
                        "fourier", 2, 1.0)
    probs = [{"space": four, "load": 2.0, "seeds": [slow], "popsize": 8, "maxiter": 2,
              "nm_iter": 6},
             {"space": four_hi, "load": 4.0, "seeds": [slow], "popsize": 8, "maxiter": 2,
              "nm_iter": 6}]
    out = bd.optimise(P, probs, b, log=lambda *a: None, friction="slip")  # the reference's law
    probs_t = [{"space": table, "load": 0.0,
                "seeds": [bd.resample(out[0]["drive"], "table", 8)],
                "popsize": 8, "maxiter": 2, "nm_iter": 6}]
    out += bd.optimise(P, probs_t, b, log=lambda *a: None, friction="slip")
    return [{**r, "drive": r["drive"].to_dict()} for r in out]


def _assert_same(got, want, path="result"):
    """Equal structure, equal integers and strings; floats to 1e-9 relative (the reference
    was written with the numpy backend; the compiled one agrees to ~1e-15 per run, and the
    optimiser's decisions are the same, so its counts must match exactly)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), path
        for k in want:
            _assert_same(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_same(g, w, f"{path}[{i}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-300), path
    else:
        assert got == want, path


def test_optimiser_reproduces_the_reference():
    """The shared DE + Nelder-Mead job gives the pre-refactoring optimiser's results: the
    same random draws, scipy calls, options and evaluation counts."""
    want = json.loads(REFERENCE.read_text())
    got = json.loads(json.dumps(_reference_case()))
    _assert_same(got, want)


if __name__ == "__main__":
    REFERENCE.write_text(json.dumps(_reference_case(), indent=1) + "\n")
    print(f"written {REFERENCE}")
