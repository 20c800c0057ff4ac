"""piezo-sweep: a 2 x 2 grid of tiny runs on local Ray ends with the merged table (and the
evaluation against the baselines); the same grid on a simulated two-node cluster uses
both nodes; a sweep killed mid-way and resumed reruns no finished trial and continues the
unfinished one from its checkpoint; bad sweep files fail before Ray starts."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ray = pytest.importorskip("ray")
pytest.importorskip("optuna")

from agents.rl.sweep import load_sweep, main, run_sweep  # noqa: E402

MB = 1024 * 1024


@pytest.fixture(autouse=True)
def _light_ray(monkeypatch):
    """Ray kept small and quiet, no usage statistics; never left running by a test."""
    monkeypatch.setenv("RAY_DEDUP_LOGS", "0")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    monkeypatch.setenv("RAY_DISABLE_DOCKER_CPU_WARNING", "1")
    yield
    if ray.is_initialized():
        ray.shutdown()


def _write(tmp_path: Path, sweep: dict, name: str = "sweep.yaml") -> Path:
    """The sweep file beside the tiny training config (tiny_config: tmp_path/tiny.yaml)."""
    assert (tmp_path / "tiny.yaml").is_file()
    path = tmp_path / name
    path.write_text(yaml.safe_dump(sweep, sort_keys=False))
    return path


def _grid(out: Path, **extra) -> dict:
    return {"base": "tiny.yaml", "out": str(out),
            "grid": {"seed": [0, 1], "ppo.learning_rate": [1.0e-4, 3.0e-4]},
            "resources": {"cpus": 1}, **extra}


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_grid_sweep_local(tmp_path, tiny_config):
    out = tmp_path / "sweep"
    path = _write(tmp_path, _grid(out, evaluate={"loads": [0, 2], "seeds": 1,
                                                 "budget": "quick"}))
    assert main([str(path), "--num-cpus", "2", "--object-store-mb", "100"]) == 0
    rows = _rows(out / "sweep.csv")
    assert [r["trial"] for r in rows] == ["000_seed0_learning_rate0.0001",
                                          "001_seed0_learning_rate0.0003",
                                          "002_seed1_learning_rate0.0001",
                                          "003_seed1_learning_rate0.0003"]
    assert {(r["seed"], r["ppo.learning_rate"]) for r in rows} == {
        ("0", "0.0001"), ("0", "0.0003"), ("1", "0.0001"), ("1", "0.0003")}
    for r in rows:
        assert r["status"] == "finished" and r["timesteps"] == "2048"
        assert int(r["evaluations"]) == 2  # eval.freq 1024: reported at 1024 and 2048
        for k in ("final_eval_speed_mm_s", "best_eval_speed_mm_s", "best_eval_reward",
                  "speed_0_mm_s", "speed_2_mm_s", "baseline_0_mm_s", "ratio_2", "mean_ratio"):
            assert r[k] not in ("", "nan"), k
        assert float(r["baseline_2_mm_s"]) > 0 and r["baseline_2_drive"]
        run = Path(r["run_dir"])
        # an ordinary piezo-train run directory
        assert json.loads((run / "train_summary.json").read_text())["num_timesteps"] == 2048
        assert (run / "config.yaml").is_file() and (run / "best" / "best_model.zip").is_file()
        assert (run / "eval" / "evaluations.npz").is_file()
        assert (run / "sweep_eval" / "results.csv").is_file()  # piezo-eval's table
    data = json.loads((out / "sweep.json").read_text())
    assert data["finished"] == 4 and data["best_trial"] in {r["trial"] for r in rows}
    assert data["rows"][0]["overrides"] == "seed=0; ppo.learning_rate=0.0001"
    assert (out / "sweep.png").stat().st_size > 10_000
    assert not ray.is_initialized()


def test_grid_sweep_on_two_node_cluster(tmp_path, tiny_config):
    from ray.cluster_utils import Cluster

    out = tmp_path / "sweep"
    sw = load_sweep(_write(tmp_path, _grid(out)))
    node = {"num_cpus": 1, "object_store_memory": 80 * MB}
    cluster = Cluster(initialize_head=True,
                      head_node_args={**node, "include_dashboard": False})
    try:
        cluster.add_node(**node)
        cluster.wait_for_nodes()
        result = run_sweep(sw, address=cluster.address, log=lambda *a: None)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()
    rows = result["rows"]
    assert len(rows) == 4 and all(r["status"] == "finished" for r in rows)
    # two trials at a time on two 1-CPU nodes: both nodes train
    assert len({r["node_id"] for r in rows}) == 2
    assert {r["node_id"] for r in _rows(out / "sweep.csv")} == {r["node_id"] for r in rows}


def test_killed_sweep_resumes_without_rerunning_finished_trials(tmp_path, tiny_config):
    out = tmp_path / "sweep"
    # a short trial, and a long one that is killed after a checkpoint
    path = _write(tmp_path, {"base": "tiny.yaml", "out": str(out),
                             "grid": {"total_timesteps": [2048, 16384]}})
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_DEDUP_LOGS": "0"}
    log = open(tmp_path / "sweep.log", "w")
    p = subprocess.Popen([sys.executable, "-m", "agents.rl.sweep", str(path), "--num-cpus",
                          "1", "--object-store-mb", "100"], stdout=log, stderr=subprocess.STDOUT,
                         env=env, start_new_session=True)
    short, long_ = out / "000_total_timesteps2048", out / "001_total_timesteps16384"
    t0 = time.time()
    try:
        while not ((short / "sweep_result.json").exists()
                   and list((long_ / "checkpoints").glob("model_[0-9]*_steps.zip"))):
            assert p.poll() is None, (tmp_path / "sweep.log").read_text()[-3000:]
            assert time.time() - t0 < 150, "the sweep did not reach its second trial"
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the sweep and its Ray, at once
        p.wait()
        log.close()
    assert not (long_ / "train_summary.json").exists(), "killed too late"
    assert not (out / "sweep.csv").exists()
    mtime = (short / "train_summary.json").stat().st_mtime_ns
    # starting it again without --resume is refused
    assert main([str(path), "--num-cpus", "1"]) == 2
    assert main([str(out), "--resume", "--num-cpus", "1", "--object-store-mb", "100"]) == 0
    assert (short / "train_summary.json").stat().st_mtime_ns == mtime  # not rerun
    assert not (short / "logs" / "resume-1").exists()
    summary = json.loads((long_ / "train_summary.json").read_text())
    assert summary["num_timesteps"] == 16384
    assert (long_ / "logs" / "resume-1").is_dir()  # continued from its checkpoint
    rows = _rows(out / "sweep.csv")
    assert [r["status"] for r in rows] == ["finished", "finished"]
    assert [r["timesteps"] for r in rows] == ["2048", "16384"]
    # its evaluations are those of one run: before the checkpoint, then the resumed ones
    steps = [int(r["timesteps"]) for r in _rows(long_ / "sweep_evals.csv")]
    assert steps == sorted(set(steps)) and steps[-1] == 16384


BAD = [
    ({"bogus": 1}, "'bogus'"),
    ({"grid": {}}, "'grid' is empty"),
    ({"grid": {"seed": []}}, "'grid.seed'"),
    ({"grid": {"ppo.learnig_rate": [1e-4]}}, "'ppo.learnig_rate'"),
    ({"grid": {"ppo.n_epochs": [2.5]}}, "'ppo.n_epochs'"),
    ({"grid": {"config": ["missing.yaml"]}}, "grid.config[0]"),
    ({"grid": {"seed": [0]}, "resources": {"cpu": 1}}, "'resources.cpu'"),
    ({"grid": {"seed": [0]}, "evaluate": {"loads": []}}, "'evaluate.loads'"),
    ({"grid": {"seed": [0]}, "evaluate": {"stall": "yes"}}, "'evaluate.stall'"),
    ({"grid": {"seed": [0]}, "evaluate": {"stall": True, "baselines": False}},
     "'evaluate.stall'"),
    ({"grid": {"seed": [0]}, "search": {"space": {}}}, "'grid' and 'search'"),
    ({"search": {"space": {"ppo.learning_rate": {"type": "normal", "low": 0, "high": 1}}}},
     "search.space.ppo.learning_rate"),
    ({"search": {"space": {"ppo.learning_rate": {"type": "loguniform", "low": 0,
                                                 "high": 1}}}}, "search.space.ppo.learning_rate"),
    ({"search": {"space": {"ppo.n_epochs": {"type": "uniform", "low": 1, "high": 4}}}},
     "ppo.n_epochs"),
    ({"search": {"space": {"policy.activation_fn": {"type": "choice", "values": []}}}},
     "search.space.policy.activation_fn"),
    ({"search": {"space": {"ppo.gama": {"type": "uniform", "low": 0.9, "high": 1}}}},
     "'ppo.gama'"),
    ({"search": {"space": {"seed": {"type": "randint", "low": 0, "high": 9}},
                 "metric": "speed"}}, "'search.metric'"),
]


@pytest.mark.parametrize("sweep,key", BAD, ids=[k for _, k in BAD])
def test_bad_sweep_file_fails_before_ray_starts(tmp_path, tiny_config, capsys, sweep,
                                                 key):
    path = _write(tmp_path, {"base": "tiny.yaml", "out": str(tmp_path / "out"), **sweep})
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and key in err, err
    assert not ray.is_initialized()
    assert not (tmp_path / "out").exists()


def test_dry_run_lists_the_trials(tmp_path, tiny_config, capsys):
    path = _write(tmp_path, _grid(tmp_path / "out", set={"total_timesteps": 1024}))
    assert main([str(path), "--dry-run", "--set", "n_envs=4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[0].startswith("000_seed0_learning_rate0.0001: ")
    assert "total_timesteps=1024" in lines[0] and "n_envs=4" in lines[0]
    assert not ray.is_initialized()


@pytest.mark.parametrize("name", ["lift_grid.yaml", "lift_search.yaml"])
def test_example_sweep_files_are_valid(name, tmp_path):
    root = Path(__file__).resolve().parents[2]
    sw = load_sweep(root / "configs" / "sweeps" / name, out=tmp_path / "out")
    assert Path(sw.base) == root / "configs" / "ppo_lift.yaml"
    assert len(sw.trials) == 6 if sw.grid else sw.search["num_samples"] == 16
    assert sw.evaluate["loads"] == [0.0, 2.0, 4.0, 6.0]
    assert not ray.is_initialized()


def test_every_committed_sweep_file_loads(tmp_path):
    """Every sweep file in configs/sweeps/ validates (its base, grid or search and every
    override), so a committed sweep can be rerun as it stands."""
    root = Path(__file__).resolve().parents[2] / "configs" / "sweeps"
    files = sorted(root.glob("*.yaml"))
    assert len(files) >= 5
    for f in files:
        sw = load_sweep(f, out=tmp_path / f.stem)
        assert sw.trials or sw.search
    assert not ray.is_initialized()


def test_trial_evaluation_with_the_stall_columns(trained_run, tmp_path):
    """evaluate.stall: a lifting trial's row has its stall load and the tuned trapezoid's,
    both as piezo-eval's stall search measures them (the same numbers as piezo-eval's
    summary of the same run)."""
    import shutil

    from agents.evaluation.evaluate import main as eval_main
    from agents.rl.sweep.merge import evaluate_run

    run = tmp_path / "trial"
    shutil.copytree(trained_run, run)
    ev = {"loads": [0.0, 4.0], "seeds": 1, "model": "best", "baselines": True,
          "budget": "quick", "stall": True}
    cols = evaluate_run(run, ev, log=lambda *a: None)
    assert eval_main([str(run), "--loads", "0,4", "--seeds", "1", "--out",
                      str(tmp_path / "eval"), "--quick-baselines", "--no-plots"]) == 0
    summ = json.loads((tmp_path / "eval" / "results.json").read_text())["summary"]["lift"]
    assert cols["stall_tuned_n"] == pytest.approx(summ["tuned"]["stall_load_n"])
    assert cols["stall_load_n"] == pytest.approx(summ["ppo"]["stall_load_n"])
    assert cols["stall_tuned_n"] > 4.0  # the tuned trapezoid lifts at 4 N
