"""Training smoke runs: a tiny config ends with a model, checkpoints and logs; --resume
continues the timestep count and the schedules; Ctrl-C saves a checkpoint; bad inputs
give clear errors."""

from __future__ import annotations

import csv
import json
import shutil

import pytest

from agents.rl.checkpoints import TrainError, latest_checkpoint, load_model
from agents.rl.config import load_config
from agents.rl.train import main, train


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_smoke_run_has_model_checkpoint_and_logs(trained_run):
    run = trained_run
    assert (run / "config.yaml").is_file()
    assert (run / "final_model.zip").is_file() and (run / "final_vecnormalize.pkl").is_file()
    assert (run / "checkpoints" / "model_1024_steps.zip").is_file()
    assert (run / "checkpoints" / "model_vecnormalize_1024_steps.pkl").is_file()
    assert (run / "best" / "best_model.zip").is_file()
    assert (run / "best" / "vecnormalize.pkl").is_file()
    rows = _rows(run / "logs" / "progress.csv")
    assert rows and "rollout/speed_mm_s" in rows[0] and "train/learning_rate" in rows[0]
    assert (run / "eval" / "evaluations.npz").is_file()
    # TensorBoard events beside the CSV (tensorboard is in the dev extra)
    pytest.importorskip("tensorboard")
    events = list((run / "logs").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 100
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["num_timesteps"] == 2048
    assert load_model(run / "final_model.zip").num_timesteps == 2048


def test_resume_continues_count_and_schedule(trained_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    assert main(["--resume", str(run), "--set", "total_timesteps=4096"]) == 0
    model = load_model(run / "final_model.zip")
    assert model.num_timesteps == 4096
    seg = _rows(run / "logs" / "resume-1" / "progress.csv")
    steps = [int(r["time/total_timesteps"]) for r in seg if r["time/total_timesteps"]]
    assert min(steps) > 2048 and max(steps) >= 4096
    # the linear learning-rate schedule continues: lr = lr0 * (1 - progress)
    lr0 = load_config(run / "config.yaml").ppo.learning_rate
    lrs = [(int(r["time/total_timesteps"]), float(r["train/learning_rate"]))
           for r in seg if r.get("train/learning_rate")]
    n, lr = lrs[0]
    assert lr < lr0 * (1 - 2048 / 4096) + 1e-9
    assert lr == pytest.approx(lr0 * (1 - (n - 1024) / 4096), rel=0.3)
    assert latest_checkpoint(run)[2] == 4096
    summary = json.loads((run / "train_summary.json").read_text())
    assert [s["timesteps"] for s in summary["segments"]] == [2048, 2048]


def test_ctrl_c_saves_a_checkpoint(tiny_config, tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= 640:
                raise KeyboardInterrupt
            return True

    cfg = load_config(tiny_config, ["checkpoint_freq=0", "eval.freq=0"])
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(cfg, run, extra_callbacks=[Interrupt()], log=lambda *a: None)
    ck = latest_checkpoint(run)
    assert ck is not None and ck[2] == 640 and ck[1] is not None and ck[1].exists()


def test_missing_and_corrupt_model_files(tmp_path):
    with pytest.raises(TrainError, match="nothere.zip.*does not exist"):
        load_model(tmp_path / "nothere.zip")
    bad = tmp_path / "broken.zip"
    bad.write_bytes(b"this is not a zip file")
    with pytest.raises(TrainError, match="broken.zip.*corrupt"):
        load_model(bad)


def test_cli_errors(tiny_config, tmp_path, capsys):
    assert main(["--config", str(tiny_config), "--set", "ppo.batch_sise=8"]) == 2
    err = capsys.readouterr().err
    assert "'ppo.batch_sise'" in err and "'ppo.batch_size'" in err
    assert main(["--resume", str(tmp_path / "norun")]) == 2
    assert "config.yaml does not exist" in capsys.readouterr().err


def test_resume_applies_overridden_hyperparameters(trained_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    assert main(["--resume", str(run), "--set", "total_timesteps=4096",
                 "--set", "ppo.learning_rate=0.05", "--set", "ppo.n_epochs=7",
                 "--set", "ppo.clip_range=0.1", "--set", "ppo.ent_coef=0.01"]) == 0
    cfg = load_config(run / "config.yaml")
    assert cfg.ppo.learning_rate == 0.05 and cfg.ppo.n_epochs == 7
    model = load_model(run / "final_model.zip")
    assert model.n_epochs == 7 and model.ent_coef == 0.01
    assert model.clip_range(1.0) == pytest.approx(0.1)
    assert model.lr_schedule(1.0) == pytest.approx(0.05)  # the linear schedule's start
    seg = [r for r in _rows(run / "logs" / "resume-1" / "progress.csv")
           if r.get("train/learning_rate")]
    n, lr = int(seg[0]["time/total_timesteps"]), float(seg[0]["train/learning_rate"])
    assert lr == pytest.approx(0.05 * (1 - (n - 1024) / 4096), rel=0.3)
    assert float(seg[0]["train/clip_range"]) == pytest.approx(0.1)  # constant schedule
    # 2 rollouts x 2 epochs before, then 7 epochs per rollout
    updates = [int(r["train/n_updates"]) for r in seg]
    assert updates[0] == 4 + 7


def test_resume_with_changed_spaces_without_normalisation(tiny_config, tmp_path, capsys):
    import hashlib

    run = tmp_path / "run"
    assert main(["--config", str(tiny_config), "--out", str(run), "--set",
                 "total_timesteps=1024", "--set", "eval.freq=0", "--set", "normalize.obs=false",
                 "--set", "normalize.reward=false"]) == 0

    def tree():
        return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
                for p in sorted(run.rglob("*"))}

    before = tree()
    assert main(["--resume", str(run), "--set", "total_timesteps=2048",
                 "--set", "env.observe=full"]) == 2
    err = capsys.readouterr().err
    assert "does not match the model" in err and "cannot change on --resume" in err
    assert tree() == before


@pytest.mark.parametrize("repeat", [True, False])
def test_eval_env_repeats_its_episodes_when_asked(repeat):
    """eval.repeat_episodes reseeds the evaluation env at every reset, so each evaluation
    gets the same per-episode draws (here the position task's targets, which the first
    observation entry shows); without it each evaluation draws anew. The loads are fixed
    either way."""
    import numpy as np

    from agents.rl.build import make_eval_env
    from agents.rl.config import from_dict

    cfg = from_dict({"env_id": "PiezoLegsPosition-v0", "n_envs": 4,
                     "normalize": {"obs": False, "reward": False},
                     "eval": {"n_episodes": 4, "repeat_episodes": repeat}})
    env = make_eval_env(cfg, 123)
    try:
        first, second = env.reset(), env.reset()
    finally:
        env.close()
    assert (np.array_equal(first, second)) is repeat
    np.testing.assert_array_equal(first[:, 0] != 0.0, True)  # drawn targets


def test_policy_warmup_trains_the_value_network_only_until_its_end(tiny_config, tmp_path):
    """ppo.policy_warmup = 1024 with rollouts of 1024 steps: the first update (at 1024
    collected steps, not past the warm-up) leaves every acting parameter (policy net,
    action head, log std) bit for bit as initialised while the value network moves; the
    second (at 2048) moves the policy too. A warm-up beyond total_timesteps is refused,
    naming the key."""
    import torch
    import yaml
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.rl.callbacks import policy_parameters
    from agents.rl.config import ConfigError, from_dict

    tiny = yaml.safe_load(tiny_config.read_text())
    snaps = []

    class Snap(BaseCallback):
        def _grab(self):
            pol = self.model.policy
            snaps.append(([p.detach().clone() for p in policy_parameters(pol)],
                          [p.detach().clone() for p in pol.mlp_extractor.value_net.parameters()]
                          + [p.detach().clone() for p in pol.value_net.parameters()]))

        def _on_rollout_start(self):  # after the previous rollout's update
            self._grab()

        def _on_step(self):
            return True

    cfg = from_dict({**tiny, "total_timesteps": 3072,
                     "ppo": {**tiny["ppo"], "policy_warmup": 1024}})
    train(cfg, tmp_path / "run", log=lambda *a: None, extra_callbacks=[Snap()])
    assert len(snaps) == 3  # initial, after update 1, after update 2

    def same(a, b):
        return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))

    (p0, v0), (p1, v1), (p2, v2) = snaps
    assert same(p0, p1) and not same(v0, v1)
    assert not same(p1, p2) and not same(v1, v2)
    with pytest.raises(ConfigError, match="ppo.policy_warmup"):
        from_dict({**tiny, "ppo": {**tiny["ppo"], "policy_warmup": 4096}})
