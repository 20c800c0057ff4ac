"""Fault injection: SIGTERM saves a checkpoint and --resume continues from the newest intact
one; a second interrupt during a checkpoint write never leaves a checkpoint that resume
picks; the best model only ever changes to a better evaluation; a failed resume leaves the
run folder byte for byte as it was."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.rl import checkpoints as ckpts
from agents.rl import train as tr
from agents.rl.config import load_config

ROOT = Path(__file__).resolve().parents[2]


def tree(root: Path) -> dict:
    """Every path under root with the sha256 of its content (None for folders)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            if p.is_file() else None for p in sorted(Path(root).rglob("*"))}


def _quiet(*a, **k):
    pass


def _copy(trained_run, tmp_path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    return run


# --------------------------------------------------------------------------- SIGTERM


def test_sigterm_saves_a_checkpoint_and_resume_continues(tiny_config, tmp_path, capsys):
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "agents.rl.train", "--config", str(tiny_config), "--out",
         str(run), "--set", "total_timesteps=100000000", "--set", "checkpoint_freq=0",
         "--set", "eval.freq=0"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        progress = run / "logs" / "progress.csv"
        deadline = time.time() + 90
        while time.time() < deadline and proc.poll() is None:
            if progress.exists() and len(progress.read_text().splitlines()) >= 2:
                break  # training has run a rollout, no checkpoint yet
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, (out, err)
    assert "Traceback" not in err and "interrupted (SIGTERM)" in out
    ck = tr.latest_checkpoint(run)
    assert ck is not None and ck[2] >= 1024 and ck[1] is not None
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["segments"][-1]["interrupted"] is True
    assert summary["num_timesteps"] == ck[2]
    # a newer but incomplete checkpoint (zip cut short) is skipped
    (run / "checkpoints" / "model_99999999_steps.zip").write_bytes(
        ck[0].read_bytes()[: ck[0].stat().st_size // 2])
    shutil.copy(ck[1], run / "checkpoints" / "model_vecnormalize_99999999_steps.pkl")
    assert tr.latest_checkpoint(run)[2] == ck[2]
    n = ck[2]
    capsys.readouterr()
    assert tr.main(["--resume", str(run), "--set", f"total_timesteps={n + 1024}"]) == 0
    assert f"from model_{n}_steps.zip at {n} timesteps" in capsys.readouterr().out
    assert tr.load_model(run / "final_model.zip").num_timesteps == n + 1024


# --------------------------------------------------------------------------- interrupts


def _interrupt_at(steps):
    from stable_baselines3.common.callbacks import BaseCallback

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= steps:
                raise KeyboardInterrupt
            return True

    return Interrupt()


def test_second_interrupt_mid_write_leaves_no_checkpoint_resume_picks(
        tiny_config, tmp_path, monkeypatch, capsys):
    """The interrupt's checkpoint write is cut (as by a second Ctrl-C that is not held):
    only temporary files were written, removed, and resume takes the older checkpoint."""
    cfg = load_config(tiny_config, ["eval.freq=0", "total_timesteps=4096"])
    run = tmp_path / "run"
    real = ckpts._write_model

    def cut(model, f):
        if model.num_timesteps == 1024:
            return real(model, f)
        f.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(ckpts, "_write_model", cut)
    with pytest.raises(KeyboardInterrupt):
        tr.train(cfg, run, extra_callbacks=[_interrupt_at(1500)], log=_quiet)
    names = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert "model_1024_steps.zip" in names and not any(".tmp-" in n for n in names)
    assert not [n for n in names if n.endswith(".zip") and n != "model_1024_steps.zip"]
    assert tr.latest_checkpoint(run)[2] == 1024
    monkeypatch.setattr(ckpts, "_write_model", real)
    capsys.readouterr()
    assert tr.main(["--resume", str(run), "--set", "total_timesteps=2048"]) == 0
    assert "from model_1024_steps.zip" in capsys.readouterr().out


def test_signals_during_a_write_are_held(tiny_config, tmp_path, monkeypatch):
    """SIGINT during the periodic checkpoint: the checkpoint is finished, then training
    stops; SIGINT again during the interrupt's own save: ignored, the save completes."""
    cfg = load_config(tiny_config, ["eval.freq=0", "total_timesteps=4096"])
    run = tmp_path / "run"
    real = ckpts._write_model
    calls = []

    def signalled(model, f):
        calls.append(model.num_timesteps)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        return real(model, f)

    monkeypatch.setattr(ckpts, "_write_model", signalled)
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN where the test runs in the background
    with pytest.raises(KeyboardInterrupt) as e:
        tr.train(cfg, run, log=_quiet)
    assert isinstance(e.value, tr.Interrupted) and e.value.exit_status == 130
    assert calls == [1024, 1024]  # the periodic save, then the interrupt's (both whole)
    ck = tr.latest_checkpoint(run)
    assert ck[2] == 1024 and tr.load_model(ck[0]).num_timesteps == 1024
    assert json.loads((run / "train_summary.json").read_text())["num_timesteps"] == 1024
    assert signal.getsignal(signal.SIGINT) is before  # the handler is given back


def test_corrupt_checkpoints_are_skipped(trained_run, tmp_path):
    run = _copy(trained_run, tmp_path)
    assert tr.latest_checkpoint(run)[2] == 2048
    (run / "checkpoints" / "model_2048_steps.zip").write_bytes(b"garbage")
    (run / "final_model.zip").write_bytes(b"garbage too")
    assert tr.latest_checkpoint(run)[0].name == "model_1024_steps.zip"
    # statistics missing while the config normalises: incomplete, skipped
    (run / "checkpoints" / "model_vecnormalize_1024_steps.pkl").unlink()
    assert tr.latest_checkpoint(run) is None


# --------------------------------------------------------------------------- best model


def _best(run):
    return json.loads((run / "best" / "best.json").read_text())


def test_best_model_only_improves_over_a_resume(trained_run, tmp_path):
    run = _copy(trained_run, tmp_path)
    hist = _best(run)["history"]
    rewards = [h["mean_reward"] for h in hist]
    assert rewards == sorted(rewards) and len(set(rewards)) == len(rewards)
    # a recorded best no evaluation can beat: the resumed segment's evaluations (whose
    # first one SB3 would always save) leave best_model untouched
    data = _best(run)
    data["mean_reward"] = 1e9
    (run / "best" / "best.json").write_text(json.dumps(data))
    before = tree(run / "best")
    assert tr.main(["--resume", str(run), "--set", "total_timesteps=3072"]) == 0
    assert (run / "eval" / "resume-1" / "evaluations.npz").is_file()
    assert tree(run / "best") == before
    # a recorded best every evaluation beats: replaced, the history stays increasing
    data["mean_reward"] = -1e9
    data["history"] = [{"mean_reward": -1e9, "num_timesteps": 0}]
    (run / "best" / "best.json").write_text(json.dumps(data))
    zip_before = (run / "best" / "best_model.zip").read_bytes()
    assert tr.main(["--resume", str(run), "--set", "total_timesteps=4096"]) == 0
    after = _best(run)
    rewards = [h["mean_reward"] for h in after["history"]]
    assert len(rewards) >= 2 and all(b > a for a, b in zip(rewards, rewards[1:], strict=False))
    assert after["mean_reward"] == rewards[-1] > -1e9
    assert (run / "best" / "best_model.zip").read_bytes() != zip_before
    assert tr.load_model(run / "best" / "best_model.zip").num_timesteps > 3072


def test_best_reward_of_old_runs_from_their_evaluations(trained_run, tmp_path):
    import numpy as np

    run = _copy(trained_run, tmp_path)
    best = _best(run)["mean_reward"]
    (run / "best" / "best.json").unlink()
    with np.load(run / "eval" / "evaluations.npz") as d:
        want = float(d["results"].mean(axis=1).max())
    assert tr.read_best(run) == pytest.approx(want) == pytest.approx(best)
    assert tr.read_best(tmp_path / "nothing") == -np.inf


# --------------------------------------------------------------------------- failed resume


@pytest.mark.parametrize("overrides, message", [
    (["env.observe=full"], "VecNormalize statistics"),
    (["normalize.obs=false"], "normalize.obs"),
    (["policy.net_arch=[8]"], "policy.net_arch"),
    (["ppo.use_sde=true"], "ppo.use_sde"),
    (["env_id=PiezoLegsWaveform-v0"], "cannot change on --resume"),
    (["ppo.gamma=2"], "ppo.gamma"),
])
def test_failed_resume_leaves_the_run_unchanged(trained_run, tmp_path, capsys, overrides,
                                                message):
    run = _copy(trained_run, tmp_path)
    before = tree(run)
    args = ["--resume", str(run), "--set", "total_timesteps=4096"]
    for o in overrides:
        args += ["--set", o]
    assert tr.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err, err
    assert tree(run) == before
    # and the run still resumes
    assert tr.main(["--resume", str(run), "--set", "total_timesteps=3072"]) == 0
