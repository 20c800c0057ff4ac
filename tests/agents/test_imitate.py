"""Behaviour cloning before PPO (agents.rl.imitate, the ``imitate`` config section)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml

import piezo_env  # noqa: F401
from agents.closedloop import load_gains
from agents.rl.build import build_model, make_vec_env, wrap_normalize
from agents.rl.config import ConfigError, from_dict
from agents.rl.imitate import fit_mean_action, imitation_controller, rollouts
from agents.rl.residual_env import with_baseline_gains
from agents.rl.train import TrainError, train

ENV = {"episode_duration": 0.004, "load_range": [0.0, 6.0], "observe_load": True,
       "task_options": {"observe_log_error": True, "observe_log_velocity": True}}
BASE = {"env_id": "PiezoLegsPosition-v0", "env": ENV, "n_envs": 4, "seed": 3,
        "torch_threads": 1, "checkpoint_freq": 0, "progress_bar": False,
        "normalize": {"obs": True, "reward": True}, "eval": {"freq": 0},
        "ppo": {"n_steps": 32, "batch_size": 64, "n_epochs": 1},
        "policy": {"net_arch": [32, 32]}}


class Teacher:
    """A memoryless controller whose action is a known smooth function of one observed
    entry: a = 0.8 tanh(log_error / 3)."""

    def bind(self, env):
        self.index = env.unwrapped.core.task.observation_names.index("log_error")
        return self

    def reset(self, n=None, idx=None):
        pass

    def act(self, obs):
        return 0.8 * np.tanh(obs[:, [self.index]] / 3.0)


def test_the_fit_reproduces_a_teacher_it_can_represent():
    """The fitted mean action matches a teacher that is a smooth function of the
    observation, on fresh states of other episodes: RMS within 0.03 of an action range of
    +/- 0.8 (the untrained policy is off by about 0.5 there). Rollouts record the raw
    observations the teacher saw, in step order, and update VecNormalize's statistics."""
    cfg = from_dict(dict(BASE, n_envs=8))
    venv = wrap_normalize(make_vec_env(cfg, 8, 0), cfg)
    model = build_model(cfg, venv)
    count0 = venv.obs_rms.count
    raw, act = rollouts(venv, Teacher(), 300)
    assert raw.shape == (2400, 6) and act.shape == (2400, 1)
    assert venv.obs_rms.count == pytest.approx(count0 + 2400 + 8)  # steps + the reset
    np.testing.assert_array_equal(act, Teacher().bind(venv.venv).act(raw).astype(np.float32))
    obs = venv.normalize_obs(raw)
    losses = fit_mean_action(model.policy, obs, act, epochs=150, batch_size=256,
                             learning_rate=3e-3, log=lambda *a: None)
    assert losses[-1] < 0.05 * losses[0]
    fresh = wrap_normalize(make_vec_env(cfg, 8, 99), cfg, training=False)
    fresh.obs_rms = venv.obs_rms
    raw2, act2 = rollouts(fresh, Teacher(), 100)
    with torch.no_grad():
        mean = model.policy.get_distribution(
            torch.as_tensor(fresh.normalize_obs(raw2), dtype=torch.float32)).distribution.mean
    rms = float(np.sqrt(np.mean((mean.numpy() - act2) ** 2)))
    assert rms < 0.03, rms


def test_a_run_with_imitate_starts_from_the_clone_and_records_it(tmp_path):
    """A fresh run imitates the stored PMD loop before PPO (imitation.json: samples and
    a falling loss), config.yaml records the loop's gains, a resume neither imitates again
    nor accepts another imitate setting."""
    cfg = from_dict(dict(BASE, total_timesteps=256,
                         imitate={"baseline": "pmd", "timesteps": 1600, "epochs": 4}))
    lines = []
    train(cfg, tmp_path / "run", log=lines.append)
    rec = json.loads((tmp_path / "run" / "imitation.json").read_text())
    assert rec["samples"] == 1600 and len(rec["losses"]) == 4
    assert rec["loss_last_epoch"] < rec["loss_first_epoch"]
    saved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert saved["imitate"]["gains"] == load_gains("position").to_dict()
    assert any(line.startswith("imitate: epoch 4/4") for line in lines)
    from agents.rl.train import config_from_run

    resumed = config_from_run(tmp_path / "run")
    lines.clear()
    train(from_dict(dict(resumed.to_dict(), total_timesteps=512)), tmp_path / "run",
          resume=True, log=lines.append)
    assert lines and not any(line.startswith("imitate:") for line in lines)
    other = from_dict(dict(resumed.to_dict(), total_timesteps=768,
                           imitate=dict(resumed.imitate.__dict__, epochs=5)))
    with pytest.raises(TrainError, match="imitate.epochs"):
        train(other, tmp_path / "run", resume=True, log=lines.append)


def test_imitate_config_errors_name_the_key():
    pos = {"env_id": "PiezoLegsPosition-v0", "n_envs": 4}
    for bad, match in (
        ({"env_id": "PiezoLegs-v0", "imitate": {"baseline": "pmd"}}, "imitate.baseline"),
        (dict(pos, imitate={"baseline": "pmd"}, residual={"baseline": "pmd"}),
         "imitate.baseline.*residual"),
        (dict(pos, imitate={"baseline": "pmd", "timesteps": 3}), r"imitate.timesteps.*>= n_envs"),
        (dict(pos, imitate={"baseline": "pmd", "epochs": 0}), r"imitate.epochs.*\[1, 1000\]"),
        (dict(pos, imitate={"baseline": "pmd", "batch_size": 0}), "imitate.batch_size"),
        (dict(pos, imitate={"baseline": "pmd", "learning_rate": 2.0}), "imitate.learning_rate"),
        (dict(pos, imitate={"baseline": "pmd", "gains": {"kq": 1.0}}), "imitate.gains.*kq"),
        (dict(pos, imitate={"gains": {"kp": 1.0}}), "imitate.gains"),
    ):
        with pytest.raises(ConfigError, match=match):
            from_dict(bad)
    assert imitation_controller(from_dict(pos)) is None
    full = with_baseline_gains(from_dict(dict(pos, imitate={"baseline": "pmd"})))
    assert full.imitate.gains == load_gains("position").to_dict()
    assert full.residual.gains == {}


def test_the_kept_cloning_term_decays_and_keeps_the_policy_on_the_loop(tmp_path):
    """imitate.keep_batches: after each PPO update, round(K (1 - t / T)) minibatches of the
    cloning loss (the log's imitate/keep_batches, checked against that closed form per
    rollout; none before the first update). With one epoch of cloning only, the kept term
    lowers the cloning loss on the rollouts below the first fit's. The rollouts are kept
    for a resume, which refuses to go on without them."""
    import csv

    from agents.rl.imitate import _cloning_loss, load_rollouts
    from agents.rl.train import config_from_run

    K, T = 30, 8 * 32 * 6  # 6 rollouts of 8 envs x 32 steps
    cfg = from_dict(dict(BASE, n_envs=8, total_timesteps=T,
                         imitate={"baseline": "pmd", "timesteps": 1600, "epochs": 1,
                                  "keep_batches": K}))
    run = tmp_path / "run"
    train(cfg, run, log=lambda *a: None)
    logged = [(int(r["time/total_timesteps"]), r["imitate/keep_batches"])
              for r in csv.DictReader(open(run / "logs" / "progress.csv"))]
    assert logged[0][1] == ""  # the first rollout: no update before it
    for t, k in logged[1:]:
        done_before = t - 8 * 32  # the steps before this rollout, when the term ran
        assert int(float(k)) == round(K * (1 - done_before / T))
    raw, act = load_rollouts(run / "imitation_rollouts.npz")
    assert raw.shape == (1600, 6) and act.shape == (1600, 1)
    from stable_baselines3 import PPO

    from agents.rl.checkpoints import load_vecnormalize

    model = PPO.load(run / "final_model.zip", device="cpu")
    vn = load_vecnormalize(run / "final_vecnormalize.pkl", make_vec_env(cfg, 8, 0))
    with torch.no_grad():
        loss = float(_cloning_loss(model.policy, torch.as_tensor(
            vn.normalize_obs(raw), dtype=torch.float32), torch.as_tensor(act)))
    first = json.loads((run / "imitation.json").read_text())["loss_last_epoch"]
    assert loss < 0.5 * first, (loss, first)
    (run / "imitation_rollouts.npz").unlink()
    resumed = from_dict(dict(config_from_run(run).to_dict(), total_timesteps=2 * T))
    with pytest.raises(TrainError, match="imitation_rollouts.npz"):
        train(resumed, run, resume=True, log=lambda *a: None)
