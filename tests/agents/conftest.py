"""Shared fixtures: a tiny training config and one trained run (a few thousand steps)."""

from __future__ import annotations

import pytest
import yaml

TINY = {
    "env_id": "PiezoLegs-v0",
    "env": {"load_range": [0.0, 4.0], "observe_load": True, "episode_duration": 0.005},
    "n_envs": 8,
    "total_timesteps": 2048,
    "torch_threads": 1,
    "checkpoint_freq": 1024,
    "progress_bar": False,
    "ppo": {"n_steps": 128, "batch_size": 512, "n_epochs": 2, "lr_schedule": "linear",
            "learning_rate": 1.0e-3},
    "policy": {"net_arch": [16, 16]},
    "eval": {"freq": 1024, "n_episodes": 2},
}


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path_factory, monkeypatch):
    """Baseline results are cached per session in a temporary folder, not in runs/."""
    monkeypatch.setenv("PIEZO_BASELINE_CACHE", str(tmp_path_factory.getbasetemp() / "bcache"))


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory):
    """A run directory trained for 2048 steps (shared, read-only for the tests)."""
    from agents.rl.train import main

    tmp = tmp_path_factory.mktemp("trained")
    cfg = tmp / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    run = tmp / "run"
    assert main(["--config", str(cfg), "--out", str(run)]) == 0
    return run
