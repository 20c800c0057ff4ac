"""Evaluation: files with the documented columns, figures, the comparison table; the
exported waveform replays at the policy's speed; clear errors for missing models."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from agents.evaluation import export
from agents.evaluation.evaluate import main, parse_loads, stall_load
from agents.evaluation.policy import (
    EvalError,
    PolicyRun,
    applied_voltages,
    resolve_run,
    rollout_policy,
)
from agents.evaluation.tables import COLUMNS
from agents.rl.config import from_dict
from piezo_env.physics import Trapezoid


def test_eval_writes_documented_files(trained_run, tmp_path, capsys):
    out = tmp_path / "eval"
    rc = main([str(trained_run), "--loads", "0,4", "--seeds", "2", "--out", str(out),
               "--quick-baselines", "--direction", "both"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "lift: rod speed" in printed and "tuned" in printed and "stall" in printed
    with (out / "results.csv").open() as f:
        r = csv.DictReader(f)
        assert r.fieldnames == list(COLUMNS)
        rows = list(r)
    lift = [row for row in rows if row["direction"] == "lift"]
    drives = {row["drive"] for row in lift}
    assert drives == {"ppo", "paper", "sinusoid", "tuned", "optimised_range", "optimised"}
    assert len(lift) == 2 * len(drives)
    # the policy was trained to lift: lowering has the baselines only
    assert {row["drive"] for row in rows if row["direction"] == "lower"} == drives - {"ppo"}
    ppo = [row for row in rows if row["drive"] == "ppo"]
    assert all(int(row["seeds"]) == 2 for row in ppo)
    assert all(row["stall_load_n"] for row in lift)
    res = json.loads((out / "results.json").read_text())
    assert set(res["columns"]) == set(COLUMNS)
    assert {"lift", "lower"} == set(res["summary"])
    assert "lower: rod speed" in printed
    for name in ("speed_vs_load", "tip_trajectories", "channel_voltages", "training_curve"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    cycles = export.read_csv(out / "waveform.csv")
    assert sorted(c.load for c in cycles) == [0.0, 4.0]


def test_missing_model_is_named(tmp_path, trained_run, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    bad = run / "best" / "best_model.zip"
    bad.write_bytes(b"garbage")
    assert main([str(run), "--loads", "0", "--out", str(tmp_path / "o")]) == 2
    assert "best_model.zip" in capsys.readouterr().err
    assert main([str(tmp_path), "--loads", "0"]) == 2
    assert "config.yaml does not exist" in capsys.readouterr().err
    for p in [run / "best", run / "checkpoints"]:
        shutil.rmtree(p)
    (run / "final_model.zip").unlink()
    with pytest.raises(EvalError, match="holds no model"):
        resolve_run(run)


def test_loads_and_stall():
    assert parse_loads("0:7:8") == [float(x) for x in range(8)]
    assert parse_loads("0, 2.5") == [0.0, 2.5]
    assert stall_load([0, 1, 2], [2.0, 1.0, -1.0]) == (1.5, False)
    s, ext = stall_load([0, 1, 2], [3.0, 2.0, 1.0])
    assert s == pytest.approx(3.0) and ext
    assert math.isinf(stall_load([0, 1], [1.0, 2.0])[0])


class ClockTrapezoid:
    """A scripted closed-loop 'policy': the paper's trapezoid read off the observed drive
    clock (sin, cos at 925 Hz), so its output is periodic."""

    def __init__(self, config, frequency=925.0):
        self.c = config
        self.drive = Trapezoid(frequency=frequency)

    def predict(self, obs, deterministic=True):
        a = self.c.action_dim
        s, co = obs[:, 2 + a], obs[:, 3 + a]
        t = np.mod(np.arctan2(s, co), 2 * np.pi) / (2 * np.pi * self.c.clock_frequency)
        t = t + self.c.control_period  # the target for the end of the step
        v = self.drive.channels(t)
        return ((v - self.c.voltage_min) / (0.5 * (self.c.voltage_max - self.c.voltage_min))
                - 1.0).astype(np.float32), None


class ConstantTable:
    """A scripted waveform-mode 'policy': one fixed (frequency level, table) action."""

    def __init__(self, action):
        self.a = np.asarray(action, np.float32)

    def predict(self, obs, deterministic=True):
        return np.tile(self.a, (len(obs), 1)), None


def _scripted_run(env, policy_factory, tmp_path):
    cfg = from_dict({"env_id": env.pop("env_id", "PiezoLegs-v0"), "env": env,
                     "normalize": {"obs": False, "reward": False}})
    pr = PolicyRun("scripted", tmp_path, cfg, tmp_path / "none.zip", None)
    from agents.rl.build import env_kwargs_of
    from piezo_env.config import PiezoLegsConfig

    pr.model = policy_factory(PiezoLegsConfig.from_kwargs(**env_kwargs_of(cfg)))
    return pr


@pytest.mark.parametrize("load", [0.0, 4.0])
def test_exported_channels_cycle_replays_within_2_percent(tmp_path, load):
    pr = _scripted_run({}, ClockTrapezoid, tmp_path)
    ro = rollout_policy(pr, load, 1)
    cyc, c = ro["cycle"], ro["config"]
    assert cyc.drive_frequency == pytest.approx(925.0, rel=0.01)
    path = export.write_csv(tmp_path / "w.csv", [cyc])
    back = export.read_csv(path, dt=c.dt)[0]
    rep = export.replay(back, c.motor_params, c.episode_duration, c.friction)
    pol = ro["speeds"][0]
    assert pol > 1.0
    assert rep.speed_mm_s == pytest.approx(pol, rel=0.02)


def test_exported_waveform_cycle_replays_within_2_percent(tmp_path):
    k = 16
    table = np.clip(np.cos(2 * np.pi * np.arange(k) / k) * 1.6, -1, 1)  # trapezoid-like
    pr = _scripted_run({"env_id": "PiezoLegsWaveform-v0", "load": 2.0},
                       lambda c: ConstantTable(np.concatenate([[0.8], table])), tmp_path)
    ro = rollout_policy(pr, 2.0, 1)
    cyc, c = ro["cycle"], ro["config"]
    assert cyc.cycles == 1 and cyc.mismatch_v < 1e-9
    back = export.read_csv(export.write_csv(tmp_path / "w.csv", [cyc]), dt=cyc.dt)[0]
    rep = export.replay(back, c.motor_params, c.episode_duration, c.friction)
    assert ro["speeds"][0] > 1.0
    assert rep.speed_mm_s == pytest.approx(ro["speeds"][0], rel=0.02)


def test_trained_policy_replay_is_reported(trained_run):
    """The tiny trained policy's replay is close to its own speed (absolute, mm/s: an
    untrained drive barely moves the rod)."""
    from agents.rl.checkpoints import load_model

    pr = resolve_run(trained_run)
    pr.model = load_model(pr.model_path)
    ro = rollout_policy(pr, 1.0, 1)
    c = ro["config"]
    rep = export.replay(ro["cycle"], c.motor_params, c.episode_duration, c.friction)
    assert abs(rep.speed_mm_s - ro["speeds"][0]) < 0.5


@pytest.mark.parametrize("mode", ["channels", "waveform"])
def test_applied_voltages_match_the_env(mode):
    """The evaluation rebuilds the driver's output from the actions as the env plays it."""
    from piezo_env.sb3 import make_sb3_vec_env

    kw = {"action_mode": mode, "load": 1.0}
    venv = make_sb3_vec_env(1, seed=3, **kw)
    venv.reset()
    rng = np.random.default_rng(0)
    acts, us = [], []
    for _ in range(12):
        a = rng.uniform(-1, 1, (1, venv.config.action_dim)).astype(np.float32)
        a[0, 0] = rng.uniform(0.5, 1.0) if mode == "waveform" else a[0, 0]  # no truncation
        venv.step(a)
        acts.append(a[0])
        us.append(venv.core.u[0].copy())
    t, v, dts = applied_voltages(venv.config, np.array(acts))
    per = len(dts) // len(acts)
    assert np.allclose(v[per::per], np.array(us), atol=1e-9)


def test_a_model_file_finds_the_statistics_saved_with_it(trained_run):
    """--model with a checkpoint zip takes that checkpoint's VecNormalize statistics
    (model_vecnormalize_N_steps.pkl), the final model its final_vecnormalize.pkl, any
    other zip the vecnormalize.pkl beside it: the names piezo-train saves them under."""
    ckpt = sorted((trained_run / "checkpoints").glob("model_*_steps.zip"))[0]
    n = ckpt.name.split("_")[1]
    pr = resolve_run(trained_run, str(ckpt))
    assert pr.norm_path == ckpt.with_name(f"model_vecnormalize_{n}_steps.pkl")
    assert pr.norm_path.is_file()
    final = trained_run / "final_model.zip"
    assert resolve_run(trained_run, str(final)).norm_path == \
        trained_run / "final_vecnormalize.pkl"
    best = trained_run / "best" / "best_model.zip"
    assert resolve_run(trained_run, str(best)).norm_path == \
        trained_run / "best" / "vecnormalize.pkl"


def test_the_run_config_names_the_model_that_stands_for_it(trained_run, tmp_path):
    """eval.model picks the model wherever none is named (piezo-eval without --model);
    an explicit choice still wins; a value other than best or final is refused by name."""
    import shutil

    import yaml

    assert resolve_run(trained_run).model_path == trained_run / "best" / "best_model.zip"
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg.setdefault("eval", {})["model"] = "final"
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    pr = resolve_run(run)
    assert pr.model_path == run / "final_model.zip"
    assert pr.norm_path == run / "final_vecnormalize.pkl"
    assert resolve_run(run, "best").model_path == run / "best" / "best_model.zip"
    cfg["eval"]["model"] = "latest"
    with pytest.raises(ValueError, match="eval.model"):
        from_dict(cfg)


def test_several_runs_get_distinct_names(tmp_path):
    """Runs of the same directory name under different parents (seed0 of two studies) are
    told apart by their parents; a directory given twice is refused."""
    from agents.evaluation.evaluate import run_names

    a, b, c = tmp_path / "g096" / "seed0", tmp_path / "g097" / "seed0", tmp_path / "seed1"
    assert run_names([a, c]) == ["ppo:seed0", "ppo:seed1"]
    assert run_names([a, b, c]) == ["ppo:g096/seed0", "ppo:g097/seed0",
                                    f"ppo:{tmp_path.name}/seed1"]
    with pytest.raises(EvalError, match="twice"):
        run_names([a, tmp_path / "g096" / ".." / "g096" / "seed0"])
