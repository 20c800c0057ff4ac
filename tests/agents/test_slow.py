"""Long runs (pytest -m slow): the demo config trains and beats the paper's trapezoid;
the full baseline sweep fits its time budget."""

from __future__ import annotations

import json
import time

import pytest

from agents.openloop import baselines as bl
from piezo_env.physics.params import calibrated_params


@pytest.mark.slow
def test_quick_config_trains_and_beats_the_paper(tmp_path):
    from agents.evaluation.evaluate import main as eval_main
    from agents.rl.train import main as train_main

    run = tmp_path / "demo"
    t0 = time.time()
    assert train_main(["--config", "configs/ppo_quick.yaml", "--out", str(run)]) == 0
    assert eval_main([str(run), "--out", str(run), "--seeds", "2"]) == 0
    assert time.time() - t0 < 300
    rows = json.loads((run / "results.json").read_text())["rows"]
    by = {(r["drive"], r["load_n"]): r for r in rows}
    for load in (0.0, 2.0, 4.0, 6.0):
        assert by[("ppo", load)]["speed_mm_s"] > by[("paper", load)]["speed_mm_s"]
        assert abs(by[("ppo", load)]["replay_error_pct"]) < 2.0


@pytest.mark.slow
def test_full_baseline_sweep_budget(tmp_path, monkeypatch):
    monkeypatch.setenv("PIEZO_BASELINE_CACHE", str(tmp_path))
    t0 = time.time()
    settings = [bl.SweepSettings(loads=tuple(float(x) for x in range(8)), direction=d)
                for d in ("lift", "lower")]
    out = bl.baseline_sweeps(calibrated_params(), settings, log=lambda *a: None)
    assert time.time() - t0 < 180
    for data in out:
        tuned = [r["speed_mm_s"] for r in data["baselines"]["tuned"]]
        paper = [r["speed_mm_s"] for r in data["baselines"]["paper"]]
        assert all(t > 1.5 * p for t, p in zip(tuned, paper, strict=True))
