"""A second policy for the low loads (``low_load``): its training against the plain run it
stands for, the loads it trains on, the evaluation's hand-over at ``below``, adding one
to a finished run by ``--resume``, and bad sections refused before any work."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from agents.evaluation.policy import EvalError, policy_for, resolve_run, rollout_policy
from agents.rl.checkpoints import load_model, read_run_config
from agents.rl.config import ConfigError, from_dict, save_config
from agents.rl.low_load import LOW_LOAD_DIR, low_load_config, low_load_trained
from agents.rl.start_stage import train_staged
from agents.rl.sweep.trials import trial_trained
from agents.rl.train import main, train

LOW = {"below": 0.5, "timesteps": 1024,
       "set": {"env.load_range": [0.0, 1.0], "ppo": {"learning_rate": 5.0e-4}}}
QUIET = {"log": lambda *a: None}


def _data(tiny_config, **extra):
    """The tiny config at a constant learning rate; a constant discount table equal to
    ppo.gamma (the same training) puts each step's load in its info."""
    tiny = yaml.safe_load(tiny_config.read_text())
    ppo = {**tiny["ppo"], "lr_schedule": "constant", "gamma": 0.99,
           "gamma_by_load": [[0.0, 0.99]]}
    return {**tiny, "ppo": ppo, **extra}


class Loads(BaseCallback):
    """The loads of every step, one list per training (learn call)."""

    def __init__(self):
        super().__init__()
        self.runs = []

    def _on_training_start(self):
        self.runs.append([])

    def _on_step(self):
        self.runs[-1].extend(i["load_n"] for i in self.locals["infos"])
        return True


def _params(path):
    return [p.detach().clone() for p in load_model(path).policy.parameters()]


@pytest.fixture(scope="module")
def low_run(tmp_path_factory):
    """A run with a low-load policy (2048 steps on 0-4 N, then 1024 on 0-1 N), the loads
    each training drew, and the low-load policy trained alone for comparison."""
    from conftest import TINY

    tmp = tmp_path_factory.mktemp("low")
    (tmp / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    cfg = from_dict(_data(tmp / "tiny.yaml", low_load=LOW))
    seen = Loads()
    low_seen = Loads()
    train_staged(cfg, tmp / "run", extra_callbacks=[seen], low_load_callbacks=[low_seen],
                 **QUIET)
    train(low_load_config(cfg), tmp / "alone", **QUIET)
    return cfg, tmp / "run", tmp / "alone", seen.runs + low_seen.runs


def test_the_low_load_policy_is_a_plain_run_of_its_settings(low_run):
    """The low-load policy (run/low_load/) equals, bit for bit, a run trained alone on the
    config with low_load.set applied and low_load.timesteps steps: the documented meaning.
    It trains after the run's own policy, on loads in 0-1 N only; the run's own drew
    loads above 1 N too. The run's extra callbacks (a sweep's evaluation reporter) see only
    the run's own training, the low-load callbacks only the low-load policy's. Both
    config.yaml files record what they are."""
    cfg, run, alone, loads = low_run
    assert len(loads) == 2
    for a, b in zip(_params(run / LOW_LOAD_DIR / "final_model.zip"),
                    _params(alone / "final_model.zip"), strict=True):
        assert torch.equal(a, b)
    own, low = (np.array(x) for x in loads)
    assert len(own) == 2048 and len(low) == 1024
    assert own.max() > 1.0 and own.max() <= 4.0
    assert low.min() >= 0.0 and low.max() <= 1.0
    rec = read_run_config(run)
    assert rec.low_load.below == 0.5 and rec.low_load.timesteps == 1024
    sub = read_run_config(run / LOW_LOAD_DIR)
    assert sub.env["load_range"] == [0.0, 1.0] and sub.total_timesteps == 1024
    assert sub.low_load.below == 0.0 and low_load_trained(run, cfg) and trial_trained(run)


def test_the_load_picks_the_policy_in_the_evaluation(low_run):
    """Below low_load.below the run's low-load policy drives (the rollout equals one of
    the low_load/ run on its own), at and above it the run's own policy."""
    cfg, run, _, _ = low_run
    pr = resolve_run(run)
    assert pr.low_load is not None and pr.low_load_below == 0.5
    assert pr.low_load.model_path == run / LOW_LOAD_DIR / "best" / "best_model.zip"
    assert policy_for(pr, 0.2) is pr.low_load and policy_for(pr, 0.5) is pr
    got = rollout_policy(pr, 0.2, 2)["speeds"]
    want = rollout_policy(resolve_run(run / LOW_LOAD_DIR), 0.2, 2)["speeds"]
    np.testing.assert_array_equal(got, want)
    own = rollout_policy(resolve_run(run), 0.5, 2)["speeds"]
    alone = rollout_policy(_without_low(run), 0.5, 2)["speeds"]
    np.testing.assert_array_equal(own, alone)


def _without_low(run):
    pr = resolve_run(run)
    pr.low_load = None
    return pr


def test_a_resume_adds_a_low_load_policy_to_a_finished_run(tiny_config, tmp_path, capsys):
    """``piezo-train --resume RUN --set low_load.*`` on a finished run trains only the
    low-load policy: the run's own final model is untouched and its config.yaml records
    the section. Until the low-load policy exists, piezo-eval's resolver refuses the run
    and says how to train it."""
    data = _data(tiny_config)
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    run = tmp_path / "run"
    assert main(["--config", str(path), "--out", str(run)]) == 0
    before = (run / "final_model.zip").read_bytes()
    sets = ["--set", "low_load.below=0.5", "--set", "low_load.timesteps=1024",
            "--set", "low_load.set={env.load_range: [0.0, 1.0]}"]
    bare = tmp_path / "bare"
    shutil.copytree(run, bare)
    save_config(from_dict({**read_run_config(run).to_dict(), "low_load": {
        "below": 0.5, "timesteps": 1024, "set": {"env.load_range": [0.0, 1.0]}}}),
        bare / "config.yaml")
    with pytest.raises(EvalError, match="low-load policy .* is not trained yet"):
        resolve_run(bare)
    assert main(["--resume", str(run), *sets]) == 0
    assert (run / "final_model.zip").read_bytes() == before
    assert read_run_config(run).low_load.below == 0.5
    assert read_run_config(run / LOW_LOAD_DIR).total_timesteps == 1024
    assert resolve_run(run).low_load is not None
    out = capsys.readouterr().out
    assert "low-load policy" in out and "own policy is trained" in out
    assert "nothing to do" not in out


@pytest.mark.parametrize("low, key", [
    ({"below": 5.0, "timesteps": 10, "set": {}}, "low_load.below"),
    ({"below": -1.0, "timesteps": 10}, "low_load.below"),
    ({"below": 0.5}, "low_load.timesteps"),
    ({"below": 0.5, "timesteps": 10, "set": {"seed": 3}}, "low_load.set.seed"),
    ({"below": 0.5, "timesteps": 10, "set": {"env.observe_load": False}},
     "low_load.set.env.observe_load"),
    ({"below": 0.5, "timesteps": 10, "set": {"env.load_range": [1.0, 2.0]}},
     "low_load.set"),
    ({"below": 0.5, "timesteps": 10, "set": {"ppo.gama": 0.9}}, "ppo.gama"),
])
def test_bad_low_load_sections_are_refused_naming_the_key(tiny_config, low, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        from_dict(_data(tiny_config, low_load=low))


def test_low_load_needs_the_observed_load_and_the_speed_task(tiny_config):
    data = _data(tiny_config, low_load=LOW)
    data["env"] = {**data["env"], "observe_load": False}
    with pytest.raises(ConfigError, match="observe_load"):
        from_dict(data)
    with pytest.raises(ConfigError, match="top-speed envs"):
        from_dict({"env_id": "PiezoLegsPosition-v0", "low_load": LOW})


def test_a_run_stopped_in_its_low_load_training_resumes_it(tiny_config, tmp_path):
    """Stopped (Ctrl-C) while the low-load policy trains, ``--resume`` leaves the run's own
    policy as it was and finishes the low-load one from its checkpoint, on 0-1 N."""
    from agents.rl.signals import Interrupted

    cfg = from_dict(_data(tiny_config, low_load=LOW, checkpoint_freq=512))

    class Stop(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= 512:
                raise KeyboardInterrupt
            return True

    run = tmp_path / "run"
    with pytest.raises(Interrupted):
        train_staged(cfg, run, low_load_callbacks=[Stop()], **QUIET)
    own = (run / "final_model.zip").read_bytes()
    assert not low_load_trained(run, cfg) and not trial_trained(run)
    seen = Loads()
    train_staged(read_run_config(run), run, resume=True, extra_callbacks=[seen],
                 low_load_callbacks=[seen], **QUIET)
    assert (run / "final_model.zip").read_bytes() == own
    assert len(seen.runs) == 1 and max(seen.runs[0]) <= 1.0  # the low-load one alone
    segments = json.loads((run / LOW_LOAD_DIR / "train_summary.json").read_text())["segments"]
    assert [s["interrupted"] for s in segments] == [True, False]  # resumed, not restarted
    assert (run / LOW_LOAD_DIR / "logs" / "resume-1").is_dir()
    assert low_load_trained(run, cfg) and trial_trained(run)


def test_a_first_stage_and_a_low_load_policy_go_together(tiny_config):
    """With both sections, neither derived config carries the other: a first stage on
    0-0.4 N is valid although low_load.below (0.5 N) lies above its range, and the
    low-load policy has no first stage of its own."""
    from agents.rl.start_stage import stage_config

    cfg = from_dict(_data(tiny_config, low_load=LOW, start={
        "timesteps": 1024, "set": {"env.load_range": [0.0, 0.4]}}))
    first = stage_config(cfg)
    assert first.env["load_range"] == [0.0, 0.4] and first.low_load.below == 0.0
    low = low_load_config(cfg)
    assert low.start.timesteps == 0 and low.env["load_range"] == [0.0, 1.0]
