"""A first training stage on other settings (``start``): the staged run against the two
commands it stands for, the loads each stage draws, the best model per stage, a resume
from inside the first stage, and bad first stages refused before any work."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from agents.rl.checkpoints import load_model, read_run_config
from agents.rl.config import ConfigError, from_dict
from agents.rl.start_stage import stage_config, train_staged
from agents.rl.train import train

START = {"timesteps": 1024, "set": {"env.load_range": [0.0, 1.0],
                                    "ppo": {"learning_rate": 5.0e-4}}}


def _cfg(tiny_config, **extra):
    """The tiny config at a constant learning rate; a constant discount table equal to
    ppo.gamma (the same training) puts each step's load in its info."""
    tiny = yaml.safe_load(tiny_config.read_text())
    ppo = {**tiny["ppo"], "lr_schedule": "constant", "gamma": 0.99,
           "gamma_by_load": [[0.0, 0.99]]}
    return from_dict({**tiny, "ppo": ppo, **extra})


class Loads(BaseCallback):
    """Each step's loads and timestep count."""

    def __init__(self):
        super().__init__()
        self.rows = []

    def _on_step(self):
        self.rows.append((self.num_timesteps, [i["load_n"] for i in self.locals["infos"]]))
        return True


def _params(path):
    m = load_model(path)
    return [p.detach().clone() for p in m.policy.parameters()]


def test_a_staged_run_is_the_first_stage_then_a_resume(tiny_config, tmp_path):
    """The staged run (1024 steps on 0-1 N at lr 5e-4, then to 2048 on the config's 0-4 N
    at lr 1e-3) ends with the same network and VecNormalize statistics, bit for bit, as
    training the first stage's settings and resuming with the config's: the documented
    equivalence. The first stage draws every load in 0-1 N, the second beyond 1 N too;
    config.yaml records the whole config; only the second stage's best model is left."""
    cfg = _cfg(tiny_config, start=START)
    seen = Loads()
    train_staged(cfg, tmp_path / "staged", log=lambda *a: None, extra_callbacks=[seen])
    first = stage_config(cfg)
    assert first.env["load_range"] == [0.0, 1.0] and first.ppo.learning_rate == 5e-4
    plain = from_dict({**cfg.to_dict(), "start": {}})
    train(first, tmp_path / "manual", log=lambda *a: None)
    train(plain, tmp_path / "manual", resume=True, log=lambda *a: None)

    for a, b in zip(_params(tmp_path / "staged" / "final_model.zip"),
                    _params(tmp_path / "manual" / "final_model.zip"), strict=True):
        assert torch.equal(a, b)
    va, vb = (pickle.loads((tmp_path / r / "final_vecnormalize.pkl").read_bytes())
              for r in ("staged", "manual"))
    np.testing.assert_array_equal(va.obs_rms.mean, vb.obs_rms.mean)
    np.testing.assert_array_equal(va.obs_rms.var, vb.obs_rms.var)

    early = np.concatenate([r for t, r in seen.rows if t <= 1024])
    late = np.concatenate([r for t, r in seen.rows if t > 1024])
    assert early.max() <= 1.0 and late.max() > 1.0 and late.max() <= 4.0
    assert read_run_config(tmp_path / "staged").start.timesteps == 1024
    best = json.loads((tmp_path / "staged" / "best" / "best.json").read_text())
    assert best["num_timesteps"] > 1024 and "stage" not in best
    assert [h.get("stage") for h in best["history"]][0] == "start"  # the first stage's best


def test_a_run_stopped_in_the_first_stage_resumes_through_both(tiny_config, tmp_path):
    """Stopped (Ctrl-C) inside the first stage, ``--resume`` finishes the first stage on
    its settings and then runs the second: the loads stay in 0-1 N up to 1024 steps."""
    from agents.rl.signals import Interrupted

    cfg = _cfg(tiny_config, start=START, checkpoint_freq=512)

    class Stop(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= 512:
                raise KeyboardInterrupt
            return True

    with pytest.raises(Interrupted):
        train_staged(cfg, tmp_path / "run", log=lambda *a: None, extra_callbacks=[Stop()])
    seen = Loads()
    train_staged(read_run_config(tmp_path / "run"), tmp_path / "run", resume=True,
                 log=lambda *a: None, extra_callbacks=[seen])
    early = np.concatenate([r for t, r in seen.rows if t <= 1024])
    late = np.concatenate([r for t, r in seen.rows if t > 1024])
    assert seen.rows[0][0] < 1024 and early.max() <= 1.0 and late.max() > 1.0
    summary = json.loads((tmp_path / "run" / "train_summary.json").read_text())
    assert summary["num_timesteps"] >= 2048


@pytest.mark.parametrize("start, key", [
    ({"timesteps": 0, "set": {"env.load_range": [0.0, 1.0]}}, "start.timesteps"),
    ({"timesteps": 4096, "set": {"env.load_range": [0.0, 1.0]}}, "start.timesteps"),
    ({"timesteps": 1024}, "start.set"),
    ({"timesteps": 1024, "set": {"seed": 3}}, "start.set.seed"),
    ({"timesteps": 1024, "set": {"policy.net_arch": [8]}}, "start.set.policy.net_arch"),
    ({"timesteps": 1024, "set": {"env.load_rang": [0.0, 1.0]}}, "env.load_range"),
    ({"timesteps": 1024, "set": {"ppo": {"learning_rate": -1.0}}}, "ppo.learning_rate"),
])
def test_bad_first_stages_are_refused_naming_the_key(tiny_config, start, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        _cfg(tiny_config, start=start)


def test_stages_with_other_spaces_are_refused_before_any_file(tiny_config, tmp_path):
    """A first stage without the load in the observation could not hand its model on."""
    cfg = _cfg(tiny_config, start={"timesteps": 1024, "set": {"env.observe_load": False}})
    with pytest.raises(ConfigError, match="observation_space"):
        train_staged(cfg, tmp_path / "run", log=lambda *a: None)
    assert not (tmp_path / "run").exists()


def test_train_alone_refuses_a_config_with_a_first_stage(tiny_config, tmp_path):
    """train() without a stage would skip the first stage silently: it refuses instead,
    before any file is written."""
    from agents.rl.checkpoints import TrainError

    with pytest.raises(TrainError, match="train_staged"):
        train(_cfg(tiny_config, start=START), tmp_path / "run", log=lambda *a: None)
    assert not (tmp_path / "run").exists()
