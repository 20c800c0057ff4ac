"""Bad inputs to piezo-train and piezo-eval: an ``error:`` line naming the field or range on
stderr and exit status 2, before any work starts and without touching existing files."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest

from agents.evaluation import evaluate as ev
from agents.evaluation.evaluate import LoadsError, parse_loads
from agents.rl.train import main as train_main


def tree(root: Path) -> dict:
    """Every path under root with the sha256 of its content (None for folders)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            if p.is_file() else None for p in sorted(Path(root).rglob("*"))}


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err, err
    return err


@pytest.fixture
def no_sweep(monkeypatch):
    """The baseline sweep must not start."""
    def fail(*a, **k):
        raise AssertionError("the baseline sweep started")

    monkeypatch.setattr(ev.bl, "baseline_sweeps", fail)


# --------------------------------------------------------------------------- piezo-train


@pytest.mark.parametrize("seed", ["-1", str(2**32)])
def test_train_seed_out_of_range(tiny_config, tmp_path, capsys, seed):
    run = tmp_path / "run"
    assert train_main(["--config", str(tiny_config), "--out", str(run),
                       "--set", f"seed={seed}"]) == 2
    err = _err(capsys)
    assert "'seed'" in err and "[0, 4294967295]" in err
    assert not run.exists()


def test_train_config_not_utf8(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"n_envs: 4\n# \xff\xfe\n")
    assert train_main(["--config", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert "not UTF-8" in _err(capsys)
    assert not (tmp_path / "run").exists()


def test_train_out_under_a_file(tiny_config, tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("keep")
    assert train_main(["--config", str(tiny_config), "--out", str(f / "run")]) == 2
    assert "is a file, not a folder" in _err(capsys)
    assert train_main(["--config", str(tiny_config), "--out", str(f)]) == 2
    assert "is a file, not a folder" in _err(capsys)
    assert f.read_text() == "keep"


def test_train_out_read_only(tiny_config, tmp_path, capsys, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, m: False if Path(p) == ro else real(p, m))
    assert train_main(["--config", str(tiny_config), "--out", str(ro / "run")]) == 2
    assert "not writable" in _err(capsys)
    assert list(ro.iterdir()) == []


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_train_out_read_only_for_real(tiny_config, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert train_main(["--config", str(tiny_config), "--out", str(ro / "run")]) == 2
        assert "not writable" in _err(capsys)
    finally:
        ro.chmod(0o755)


def test_fresh_run_refuses_an_existing_run(tiny_config, trained_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    before = tree(run)
    assert train_main(["--config", str(tiny_config), "--out", str(run)]) == 2
    err = _err(capsys)
    assert "already holds a training run" in err and f"--resume {run}" in err
    assert "new --out" in err
    assert tree(run) == before


@pytest.mark.parametrize("artefact", ["final_model.zip", "best/best_model.zip", "logs/x.csv",
                                      "checkpoints/model_8_steps.zip", "eval/evaluations.npz",
                                      "train_summary.json", "config.yaml", "other.zip"])
def test_fresh_run_refuses_any_run_artefact(tiny_config, tmp_path, capsys, artefact):
    run = tmp_path / "run"
    (run / artefact).parent.mkdir(parents=True, exist_ok=True)
    (run / artefact).write_bytes(b"precious")
    (run / "notes.txt").write_text("unrelated")
    before = tree(run)
    assert train_main(["--config", str(tiny_config), "--out", str(run)]) == 2
    assert "--resume" in _err(capsys)
    assert tree(run) == before


def test_fresh_run_into_a_folder_without_run_files(tiny_config, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "notes.txt").write_text("unrelated")
    assert train_main(["--config", str(tiny_config), "--out", str(run),
                       "--set", "total_timesteps=1024", "--set", "eval.freq=0"]) == 0
    assert (run / "notes.txt").read_text() == "unrelated"
    assert not [p for p in run.rglob(".tmp-*")]


def test_resume_with_corrupt_summary(trained_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    (run / "train_summary.json").write_text("{not json")
    before = tree(run)
    assert train_main(["--resume", str(run), "--set", "total_timesteps=4096"]) == 2
    assert "train_summary.json is corrupt" in _err(capsys)
    assert tree(run) == before


def test_resume_nothing_to_do_without_summary(trained_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    (run / "train_summary.json").unlink()
    before = tree(run)
    assert train_main(["--resume", str(run)]) == 2
    err = _err(capsys)
    assert "nothing to do" in err and "total_timesteps" in err
    assert tree(run) == before
    # with its summary the same resume reports and succeeds, writing nothing
    shutil.copy(trained_run / "train_summary.json", run / "train_summary.json")
    before = tree(run)
    assert train_main(["--resume", str(run)]) == 0
    assert tree(run) == before


def test_resume_of_a_read_only_run(trained_run, tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, m: False if Path(p) == run else real(p, m))
    assert train_main(["--resume", str(run), "--set", "total_timesteps=4096"]) == 2
    assert "not writable" in _err(capsys)


# --------------------------------------------------------------------------- piezo-eval


@pytest.mark.parametrize("text, why", [
    ("nan", "outside [0, 50] N"),
    ("inf", "outside [0, 50] N"),
    ("1e9", "outside [0, 50] N"),
    ("60", "outside [0, 50] N"),
    ("-1", "outside [0, 50] N"),
    ("0:100:3", "outside [0, 50] N"),
    ("0:7:100000000", "count 100000000 is outside [1, 1000]"),
    ("0:7:0", "count 0 is outside [1, 1000]"),
    ("0:7:2.5", "not an integer"),
    ("0:7", "three fields"),
    ("a,b", "not a number"),
    ("", "no loads"),
    (",".join(["1"] * 1001), "more than 1000"),
])
def test_eval_bad_loads(text, why, tmp_path, capsys, no_sweep):
    with pytest.raises(LoadsError) as e:
        parse_loads(text)
    assert isinstance(e.value, ValueError)
    assert why in str(e.value) and "start:stop:count" in str(e.value)
    out = tmp_path / "eval"
    assert ev.main(["--loads", text, "--no-plots", "--out", str(out)]) == 2
    err = _err(capsys)
    assert why in err and "[0, 50] N" in err and "e.g. 0:7:8" in err
    assert not out.exists()


def test_eval_good_loads():
    assert parse_loads("0:7:8") == [float(x) for x in range(8)]
    assert parse_loads("0, 2.5,50") == [0.0, 2.5, 50.0]
    assert parse_loads("3:3:1") == [3.0]


def test_eval_out_under_a_file_or_read_only(tmp_path, capsys, no_sweep, monkeypatch):
    f = tmp_path / "afile"
    f.write_text("keep")
    assert ev.main(["--loads", "0,1", "--no-plots", "--out", str(f / "eval")]) == 2
    assert "is a file, not a folder" in _err(capsys)
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, m: False if Path(p) == ro else real(p, m))
    assert ev.main(["--loads", "0,1", "--no-plots", "--out", str(ro / "eval")]) == 2
    assert "not writable" in _err(capsys)


def test_eval_bad_seeds_and_runs(tmp_path, capsys, no_sweep):
    assert ev.main(["--seeds", "0", "--no-plots", "--out", str(tmp_path / "e")]) == 2
    assert "--seeds" in _err(capsys)
    assert ev.main([str(tmp_path / "norun"), "--no-plots"]) == 2
    assert "not a training run directory" in _err(capsys)
