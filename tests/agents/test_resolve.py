"""The one resolver: a TrainConfig, a YAML config and the run directory trained from it give
the same env config, with the registration defaults of the env_id merged once."""

from __future__ import annotations

import pytest
import yaml

import piezo_env
from agents.rl import resolve
from agents.rl.config import ConfigError, TrainConfig, from_dict, load_config


def test_yaml_and_run_dir_resolve_alike(tiny_config, trained_run):
    a = resolve.resolve(tiny_config)
    b = resolve.resolve(trained_run)
    assert a == b
    assert a.env == b.env
    assert resolve.env_kwargs(tiny_config) == resolve.env_kwargs(trained_run)
    assert resolve.env_config(tiny_config) == resolve.env_config(load_config(tiny_config))
    assert a.env.load_range == (0.0, 4.0) and a.env.observe_load is True
    assert a.env.episode_duration == 0.005


def test_registration_defaults_are_merged(tmp_path):
    path = tmp_path / "wave.yaml"
    path.write_text(yaml.safe_dump({"env_id": "PiezoLegsWaveform-v0",
                                    "env": {"direction": "lower"}}))
    reg = piezo_env.ENV_IDS["PiezoLegsWaveform-v0"]["kwargs"]
    kw = resolve.env_kwargs(path)
    for k, v in reg.items():
        assert kw[k] == v
    ec = resolve.env_config(path)
    assert ec.action_mode == "waveform" and ec.episode_duration == reg["episode_duration"]
    assert ec.direction == "lower"
    # the config's own env keys win over the registration defaults
    cfg = from_dict({"env_id": "PiezoLegsWaveform-v0", "env": {"episode_duration": 0.08}})
    assert resolve.env_config(cfg).episode_duration == 0.08
    # TrainConfig.env_kwargs is the same resolver
    assert cfg.env_kwargs() == resolve.env_kwargs(cfg)
    assert resolve.registration_kwargs("PiezoLegsWaveform-v0") == reg


def test_overrides_and_fixed_load():
    cfg = from_dict({"env": {"load": 2.0, "load_range": [0.0, 3.0]}})
    kw = resolve.env_kwargs(cfg, randomize=False)
    assert kw["load"] == 2.0 and kw["load_range"] == (0.0, 3.0) and kw["randomize"] is False
    assert "load" not in resolve.env_kwargs(cfg, load=None)
    assert resolve.env_config(cfg, load=None).load is None
    assert resolve.env_config(cfg, direction="lower").direction == "lower"


def test_bad_sources_and_values(tmp_path):
    with pytest.raises(TypeError, match="TrainConfig, a YAML config path or a run directory"):
        resolve.env_kwargs(42)
    with pytest.raises(ConfigError, match="not a training run directory"):
        resolve.env_kwargs(tmp_path)
    with pytest.raises(ValueError, match="load.*50"):
        resolve.env_config(TrainConfig(), load=60.0)
    with pytest.raises(ValueError, match="unknown keyword"):
        resolve.env_kwargs(TrainConfig(), bogus=1)
    with pytest.raises(ConfigError, match="ppo.n_epochs"):
        resolve.train_config(TrainConfig(), ["ppo.n_epochs=0"])


def test_check_output_dir(tmp_path, monkeypatch):
    assert resolve.check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        resolve.check_output_dir(f)
    with pytest.raises(ConfigError, match="is a file"):
        resolve.check_output_dir(f / "run")
    import os

    monkeypatch.setattr(os, "access", lambda p, mode: False)
    with pytest.raises(ConfigError, match="not writable"):
        resolve.check_output_dir(tmp_path / "new")
