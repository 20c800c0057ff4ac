"""Config loading and validation: unknown and ill-typed keys are named with the nearest
valid key; overrides; the resolved config round-trips."""

from __future__ import annotations

import re

import pytest
import yaml

from agents.rl.config import (
    ConfigError,
    TrainConfig,
    all_keys,
    apply_overrides,
    describe,
    from_dict,
    load_config,
    save_config,
)


def test_defaults_are_valid():
    cfg = from_dict({})
    assert isinstance(cfg, TrainConfig)
    assert cfg.env_id == "PiezoLegs-v0"


@pytest.mark.parametrize("data, key, near", [
    ({"ppo": {"learnig_rate": 1e-3}}, "ppo.learnig_rate", "ppo.learning_rate"),
    ({"n_env": 4}, "n_env", "n_envs"),
    ({"env": {"diretion": "lift"}}, "env.diretion", "env.direction"),
    ({"policy": {"net_arc": [8]}}, "policy.net_arc", "policy.net_arch"),
])
def test_unknown_key_names_key_and_nearest(data, key, near):
    with pytest.raises(ConfigError) as e:
        from_dict(data, "cfg.yaml")
    msg = str(e.value)
    assert "cfg.yaml" in msg and f"'{key}'" in msg and f"did you mean '{near}'" in msg


@pytest.mark.parametrize("data, key", [
    ({"ppo": {"learning_rate": "fast"}}, "ppo.learning_rate"),
    ({"n_envs": 2.5}, "n_envs"),
    ({"normalize": {"obs": "yes"}}, "normalize.obs"),
    ({"policy": {"net_arch": [64, "x"]}}, "policy.net_arch[1]"),
    ({"policy": {"activation_fn": "sigmoid"}}, "policy.activation_fn"),
    ({"ppo": 3}, "ppo"),
])
def test_ill_typed_value_names_key(data, key):
    with pytest.raises(ConfigError, match=re.escape(f"'{key}'")):
        from_dict(data)


def test_env_values_are_checked_by_the_env():
    with pytest.raises(ConfigError, match="direction"):
        from_dict({"env": {"direction": "sideways"}})


def test_yaml_exponent_strings_are_numbers():
    cfg = from_dict({"ppo": {"learning_rate": "3e-4"}, "total_timesteps": 1e5})
    assert cfg.ppo.learning_rate == 3e-4 and cfg.total_timesteps == 100000


def test_overrides_and_round_trip(tmp_path, tiny_config):
    cfg = load_config(tiny_config, ["ppo.n_epochs=3", "env.load=2.5", "seed=7"])
    assert cfg.ppo.n_epochs == 3 and cfg.env["load"] == 2.5 and cfg.seed == 7
    out = tmp_path / "resolved.yaml"
    save_config(cfg, out)
    assert load_config(out) == cfg
    assert yaml.safe_load(out.read_text())["ppo"]["n_epochs"] == 3


def test_exponent_floats_read_as_numbers(tmp_path, tiny_config):
    """'1e5', '3e-4' and '1.0e5' are floats (YAML 1.2), in --set and in files, where
    PyYAML's YAML 1.1 rules would make them strings and the range check reject them."""
    cfg = load_config(tiny_config, ["ppo.learning_rate=3e-4", "env.load=2e0"])
    assert cfg.ppo.learning_rate == 3e-4 and cfg.env["load"] == 2.0
    path = tmp_path / "exp.yaml"
    path.write_text(tiny_config.read_text() + "\nclip_note: 1.0e5\n")
    with pytest.raises(ConfigError, match="clip_note"):  # still checked as a key
        load_config(path)
    from agents.rl.config import read_yaml

    assert read_yaml("[1e5, 1.0e5, .5e1, -2E+3, 1e, e5, 12, 1.5]") == [
        1e5, 1e5, 5.0, -2000.0, "1e", "e5", 12, 1.5]


def test_override_bad_key_names_it(tiny_config):
    with pytest.raises(ConfigError, match="'ppo.n_epoch'.*'ppo.n_epochs'"):
        load_config(tiny_config, ["ppo.n_epoch=3"])
    assert apply_overrides({}, ["a.b=1"]) == {"a": {"b": 1}}


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("ppo: [1, 2\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_config(bad)


def test_every_field_is_documented():
    text = describe()
    for key in all_keys():
        if not key.startswith("env."):
            line = next(ln for ln in text.splitlines() if ln.startswith(key + " ")
                        or ln.startswith(key + ":"))
            assert line.split(":", 1)[1].strip(), key


def test_shipped_configs_are_valid():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "configs"
    names = sorted(p.name for p in root.glob("*.yaml"))
    assert {"ppo_quick.yaml", "ppo_lift.yaml", "ppo_lower.yaml", "ppo_waveform.yaml"} <= set(names)
    for p in root.glob("*.yaml"):
        load_config(p)


@pytest.mark.parametrize("data, key, rule", [
    ({"ppo": {"gamma": 0.0}}, "ppo.gamma", "(0, 1]"),
    ({"ppo": {"gamma": 1.5}}, "ppo.gamma", "(0, 1]"),
    ({"ppo": {"gae_lambda": -0.1}}, "ppo.gae_lambda", "[0, 1]"),
    ({"ppo": {"gae_lambda": 1.01}}, "ppo.gae_lambda", "[0, 1]"),
    ({"ppo": {"ent_coef": -0.01}}, "ppo.ent_coef", ">= 0"),
    ({"ppo": {"ent_coef": float("nan")}}, "ppo.ent_coef", "finite"),
    ({"ppo": {"vf_coef": float("inf")}}, "ppo.vf_coef", "finite"),
    ({"ppo": {"vf_coef": -1}}, "ppo.vf_coef", ">= 0"),
    ({"ppo": {"n_epochs": 0}}, "ppo.n_epochs", ">= 1"),
    ({"ppo": {"learning_rate": 0.0}}, "ppo.learning_rate", "> 0"),
    ({"ppo": {"learning_rate": -1e-3}}, "ppo.learning_rate", "> 0"),
    ({"ppo": {"learning_rate": "nan"}}, "ppo.learning_rate", "finite"),
    ({"ppo": {"learning_rate": float("inf")}}, "ppo.learning_rate", "finite"),
    ({"ppo": {"clip_range": 0.0}}, "ppo.clip_range", "> 0"),
    ({"ppo": {"max_grad_norm": 0.0}}, "ppo.max_grad_norm", "> 0"),
    ({"ppo": {"target_kl": -0.1}}, "ppo.target_kl", "> 0"),
    ({"ppo": {"sde_sample_freq": -2}}, "ppo.sde_sample_freq", "-1"),
    ({"ppo": {"n_steps": 1}}, "ppo.n_steps", ">= 2"),
    ({"ppo": {"batch_size": 1}}, "ppo.batch_size", ">= 2"),
    ({"n_envs": 2, "ppo": {"n_steps": 4, "batch_size": 16}}, "ppo.batch_size",
     "n_steps * n_envs"),
    ({"n_envs": 3, "ppo": {"n_steps": 3, "batch_size": 4}}, "ppo.batch_size",
     "single sample"),
    ({"policy": {"net_arch": [64, 0]}}, "policy.net_arch[1]", ">= 1"),
    ({"policy": {"vf_arch": [-3]}}, "policy.vf_arch[0]", ">= 1"),
    ({"policy": {"log_std_init": float("nan")}}, "policy.log_std_init", "finite"),
    ({"normalize": {"clip_obs": 0.0}}, "normalize.clip_obs", "> 0"),
    ({"normalize": {"clip_reward": -1.0}}, "normalize.clip_reward", "> 0"),
    ({"eval": {"n_episodes": 0}}, "eval.n_episodes", ">= 1"),
    ({"eval": {"freq": -1}}, "eval.freq", ">= 0"),
    ({"device": "gpu"}, "device", "'cuda:N'"),
    ({"device": "cuda:x"}, "device", "'cuda:N'"),
    ({"torch_threads": -1}, "torch_threads", ">= 1"),
    ({"n_envs": 0}, "n_envs", ">= 1"),
    ({"total_timesteps": 0}, "total_timesteps", ">= 1"),
    ({"checkpoint_freq": -5}, "checkpoint_freq", ">= 0"),
    ({"seed": -1}, "seed", "4294967295"),
    ({"seed": 2**32}, "seed", "4294967295"),
])
def test_out_of_range_value_names_key_and_range(data, key, rule):
    with pytest.raises(ConfigError) as e:
        from_dict(data, "cfg.yaml")
    msg = str(e.value)
    assert "cfg.yaml" in msg and f"'{key}'" in msg and "out of range" in msg
    assert rule in msg


@pytest.mark.parametrize("data", [
    {"seed": 0}, {"seed": 2**32 - 1}, {"device": "cuda:1"}, {"device": "auto"},
    {"ppo": {"gamma": 1.0, "gae_lambda": 0.0, "target_kl": 0.02}},
    {"torch_threads": 0}, {"policy": {"net_arch": []}},
])
def test_boundary_values_are_valid(data):
    from_dict(data)


def test_config_file_not_utf8(tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("env: {direction: lift}  # caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="latin1.yaml.*not UTF-8"):
        load_config(bad)
