"""Results analysis: voltage and contact features against hand-made signals whose answers
are known in closed form, the learned-drive target checks on a synthetic result, and the whole
analysis of a two-run evaluation (per-run waveform files, seed aggregation)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from agents.evaluation import analysis as an
from agents.evaluation.evaluate import main as eval_main

DT = 12.5e-6


def _cycle(shape, f=2500.0, lags=(0.0, 90.0, 180.0, 270.0), cycles=1):
    """Four channels shape(phase - lag/360) over `cycles` periods, n+1 rows."""
    per = int(round(cycles / (f * DT)))
    ph = np.arange(per + 1) * DT * f
    return np.stack([shape(ph - lag / 360.0) for lag in lags], axis=1)


def test_voltage_features_of_shifted_cosines():
    """Pure cosines 12 + 12 cos: lags exactly as built (1e-6 deg), no harmonics."""
    v = _cycle(lambda p: 12.0 + 12.0 * np.cos(2 * np.pi * p), f=2500.0,
               lags=(0.0, 120.0, 180.0, 300.0))
    x = an.voltage_features(v, 2500.0, DT, slew=1e6, voltage_min=0.0, voltage_max=24.0)
    assert x["stack_lag_a_deg"] == pytest.approx(120.0, abs=1e-6)
    assert x["stack_lag_b_deg"] == pytest.approx(120.0, abs=1e-6)
    assert x["pair_lag_deg"] == pytest.approx(180.0, abs=1e-6)
    assert np.allclose(x["fundamental_amplitude_v"], 12.0, rtol=1e-9)
    assert max(x["harmonic_content"]) < 1e-9
    assert max(x["fraction_at_slew_limit"]) == 0.0


def test_voltage_features_of_a_slew_limited_triangle():
    """A triangle rising and falling at exactly the slew rate is at the limit throughout;
    its harmonics 2-4: only the third, sampled at N points sin^2(pi/N) / sin^2(3 pi/N) of
    the fundamental (the sampled triangle's DFT; 1/9 as N -> infinity)."""
    f = 2500.0
    slew = 2 * 24.0 * f  # V/s: 0 -> 24 V in half a period

    def tri(p):
        q = np.mod(p, 1.0)
        return 24.0 * np.where(q < 0.5, 2 * q, 2 - 2 * q)

    v = _cycle(tri, f=f, lags=(0.0, 90.0, 180.0, 270.0))
    x = an.voltage_features(v, f, DT, slew=slew, voltage_min=0.0, voltage_max=24.0)
    assert np.allclose(x["fraction_at_slew_limit"], 1.0)
    n = v.shape[0] - 1
    third = np.sin(np.pi / n) ** 2 / np.sin(3 * np.pi / n) ** 2
    assert np.allclose(x["harmonic_content"], third, rtol=1e-9)
    assert x["stack_lag_a_deg"] == pytest.approx(90.0, abs=1e-6)
    # the same cycle three times, described as a period of 3 cycles: same answers
    v3 = _cycle(tri, f=f, lags=(0.0, 90.0, 180.0, 270.0), cycles=3)
    x3 = an.voltage_features(v3, f, DT, slew=slew, voltage_min=0.0, voltage_max=24.0,
                             cycles=3)
    assert x3["stack_lag_a_deg"] == pytest.approx(90.0, abs=1e-6)
    assert np.allclose(x3["harmonic_content"], x["harmonic_content"], rtol=1e-6)


def test_contact_features_of_a_square_handover():
    """Pair A carries 50 N for 40 % of the cycle, B for 40 %, two 10 % linear ramps."""
    n = 1000
    ph = (np.arange(n) + 0.5) / n
    share = np.interp(ph, [0, 0.4, 0.5, 0.9, 1.0], [1, 1, 0, 0, 1])
    normal = np.zeros((n, 4))
    normal[:, 0] = normal[:, 2] = 25.0 * share
    normal[:, 1] = normal[:, 3] = 25.0 * (1 - share)
    tip_v = np.where(share[:, None] > 0.5, [0.01, 0.0, 0.01, 0.0], [0.0, 0.01, 0.0, 0.01])
    rod_v = np.full(n, 0.008)
    x = an.contact_features(normal, tip_v, rod_v, sign=1.0)
    # share > 0.9 on [0, 0.41] and [0.99, 1]: 0.42; < 0.1 on [0.49, 0.91]: 0.42
    assert x["fraction_pair_a_alone"] == pytest.approx(0.42, abs=2e-3)
    assert x["fraction_pair_b_alone"] == pytest.approx(0.42, abs=2e-3)
    assert x["fraction_shared"] == pytest.approx(0.16, abs=2e-3)
    assert x["handovers_per_cycle"] == 2
    assert x["rod_speed_mm_s"] == pytest.approx(8.0)
    # the loaded pair's tips move at 10 mm/s: weight 1 outside the ramps (80 %), on the
    # ramps max(s, 1 - s), mean 0.75 (20 %): 0.8 * 10 + 0.2 * 7.5 = 9.5 mm/s
    assert x["weighted_tip_speed_mm_s"] == pytest.approx(9.5, abs=0.01)
    low = an.contact_features(normal, -tip_v, -rod_v, sign=-1.0)
    assert low["rod_speed_mm_s"] == pytest.approx(8.0)


def _result(policy_over_tuned: float, n_seeds: int = 3) -> dict:
    loads = [0.0, 2.0, 4.0, 6.0]
    tuned = {x: 12.0 - 0.9 * x for x in loads}
    rows = []
    for b, k in (("paper", 0.4), ("tuned", 1.0), ("optimised_range", 0.99),
                 ("optimised", 1.01), ("sinusoid", 0.3)):
        rows += [{"drive": b, "direction": "lift", "load_n": x, "speed_mm_s": k * tuned[x]}
                 for x in loads]
    pols = [f"ppo:s{i}" for i in range(n_seeds)]
    for i, p in enumerate(pols):
        rows += [{"drive": p, "direction": "lift", "load_n": x,
                  "speed_mm_s": (policy_over_tuned + 0.01 * i) * tuned[x]} for x in loads]
    stall = {b: {"stall_load_n": 13.3 * k} for b, k in (("paper", 0.4), ("tuned", 1.0),
                                                        ("optimised_range", 0.99),
                                                        ("optimised", 1.01),
                                                        ("sinusoid", 0.3))}
    stall.update({p: {"stall_load_n": 13.3 * policy_over_tuned} for p in pols})
    return {"rows": rows, "directions": ["lift"], "summary": {"lift": stall}}


def test_targets_met_and_missed():
    met = {t["target"]: t["met"] for t in an.targets(_result(1.25))}
    assert all(met.values()) and len(met) == 7
    t = {t["target"]: t for t in an.targets(_result(0.9))}
    assert not any(x["met"] for x in t.values() if "paper" not in x["target"])
    assert t["lift >= 2 x paper, every seed, L0 = 0, 2, 4, 6 N"]["met"]  # 0.9/0.4 = 2.25
    assert t["lift >= 1.2 x tuned, every seed, L0 = 0, 2, 4, 6 N"]["measured"] == \
        pytest.approx(0.9)
    # two seeds that pass are not "three seeds"
    two = {t["target"]: t["met"] for t in an.targets(_result(1.25, n_seeds=2))}
    assert not two["each of the seeds meets the lifting target"]


def test_analysis_of_a_two_run_evaluation(trained_run, tmp_path):
    a, b = tmp_path / "seed_a", tmp_path / "seed_b"
    shutil.copytree(trained_run, a)
    shutil.copytree(trained_run, b)
    out = tmp_path / "eval"
    assert eval_main([str(a), str(b), "--loads", "0,2", "--seeds", "1", "--out", str(out),
                      "--quick-baselines", "--no-plots"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert set(res["waveform_csv"]) == {"ppo:seed_a", "ppo:seed_b"}
    assert (out / "waveform_seed_a.csv").is_file() and (out / "waveform_seed_b.csv").is_file()
    rc = an.main([str(out), "--loads", "0,2"])
    assert rc == 0
    data = json.loads((out / "analysis.json").read_text())
    rows = data["seeds"]["lift"]
    assert [r["load_n"] for r in rows] == [0.0, 2.0]
    # the same model twice: identical speeds, zero spread
    assert rows[0]["policy_speeds_mm_s"][0] == pytest.approx(rows[0]["policy_speeds_mm_s"][1])
    assert rows[0]["policy_std_mm_s"] == pytest.approx(0.0, abs=1e-9)
    names = {x["name"] for x in data["drives"]["lift"]}
    assert {"paper", "tuned", "optimised", "ppo:seed_a", "ppo:seed_b"} <= names
    # the paper's trapezoid replayed here gives its speed in the evaluation (same physics)
    paper_eval = {r["load_n"]: r["speed_mm_s"] for r in res["rows"] if r["drive"] == "paper"}
    for x in data["drives"]["lift"]:
        if x["name"] == "paper":
            assert x["rod_speed_mm_s"] == pytest.approx(paper_eval[x["load_n"]], rel=0.02)
            assert x["stack_lag_a_deg"] == pytest.approx(90.0, abs=1.0)
            assert x["handovers_per_cycle"] == 2
    assert (out / "analysis.md").read_text().count("| target") == 1
    assert (out / "handover.png").stat().st_size > 10_000
    assert an.main([str(tmp_path / "nothing")]) == 2


def test_best_engineered_ratio_takes_the_fastest_drive_per_load():
    """The reference is max(tuned, optimised, optimised_range) = 1.01 x tuned here (the
    paper trapezoid and the sinusoid are not engineered references): a policy at 1.0 x
    tuned is at 1/1.01 of it, and the target (0.99) is met from 0.9999 x tuned on."""
    r = _result(1.0, n_seeds=1)
    assert an.best_engineered_ratio(r, "lift") == {"ppo:s0": pytest.approx(1 / 1.01)}
    t = {t["target"]: t for t in an.targets(r)}
    key = next(k for k in t if k.startswith("lift >= 0.99 x the best engineered"))
    assert t[key]["met"]
    assert not {x["target"]: x for x in an.targets(_result(0.99, 1))}[key]["met"]
    assert an.best_engineered_ratio(r, "lower") == {}
