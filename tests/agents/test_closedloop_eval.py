"""piezo-eval on closed-loop runs: a tiny PPO run of the position task (and of the tracking
task) is evaluated with the tuned PMD baseline and the jog heuristic on the same held-out
set; the documented files are written; bad inputs give ``error:`` and exit status 2."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import yaml

from agents.closedloop.evaluate import HELD_OUT_LOADS, HELD_OUT_MOVES, held_out_cases
from agents.evaluation import closedloop_eval as cl
from agents.evaluation.evaluate import main as eval_main
from agents.rl.config import ConfigError, from_dict


def _trains(env_id: str) -> bool:
    try:
        from_dict({"env_id": env_id})
    except ConfigError:
        return False
    return True


needs_training = pytest.mark.skipif(
    not (_trains("PiezoLegsPosition-v0") and _trains("PiezoLegsSpeed-v0")),
    reason="piezo-train does not take the closed-loop env ids")

TINY_CL = {
    "env": {"observe_load": True, "episode_duration": 0.004},
    "n_envs": 8,
    "total_timesteps": 1024,
    "torch_threads": 1,
    "checkpoint_freq": 0,
    "progress_bar": False,
    "ppo": {"n_steps": 64, "batch_size": 256, "n_epochs": 1, "gamma": 0.99},
    "policy": {"net_arch": [16, 16]},
    "eval": {"freq": 512, "n_episodes": 2},
}


def _train(tmp_path_factory, env_id: str):
    from agents.rl.train import main

    tmp = tmp_path_factory.mktemp(env_id.split("-")[0])
    cfg = tmp / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"env_id": env_id, **TINY_CL}))
    run = tmp / "run"
    assert main(["--config", str(cfg), "--out", str(run)]) == 0
    return run


@pytest.fixture(scope="module")
def position_run(tmp_path_factory):
    return _train(tmp_path_factory, "PiezoLegsPosition-v0")


@pytest.fixture(scope="module")
def tracking_run(tmp_path_factory):
    return _train(tmp_path_factory, "PiezoLegsSpeed-v0")


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err, err
    return err


# --------------------------------------------------------------------------- no training


def test_cases_are_the_held_out_sets():
    assert cl.cases_for("position") == held_out_cases("position")
    assert cl.cases_for("tracking") == held_out_cases("tracking")
    lifts = cl.cases_for("position", loads=[1.0], directions=("lift",))
    assert [c.move for c in lifts] == list(HELD_OUT_MOVES)
    assert {c.load for c in lifts} == {1.0}
    heavy = cl.cases_for("tracking", loads=[8.0])
    assert all(c.load_steps[0][1] == 0.0 for c in heavy)  # no negative weight


def test_summary_counts_unsettled_as_inf():
    def row(st, fe, settled):
        return {"settle_time_s": st, "overshoot_m": 1e-9, "final_error_m": fe,
                "hold_rms_error_m": 1e-9 if settled else math.inf,
                "electrical_energy_j": 1e-3, "settled": settled,
                "in_band_last_quarter": 1.0 if settled else 0.0, "terminated": False}

    rows = [row(0.01, 1e-9, True), row(math.inf, 1e-6, False), row(math.inf, 2e-6, False)]
    s = cl.summary_of(rows, "position")
    assert s["settled_fraction"] == pytest.approx(1 / 3)
    assert s["settle_time_median_s"] == math.inf  # most did not settle
    assert s["settle_time_median_settled_s"] == pytest.approx(0.01)
    assert s["final_error_max_m"] == pytest.approx(2e-6)
    r = cl.ratios_of({"ppo": s, "pmd": s}, "position", ["ppo"], ["pmd"])["ppo"]["pmd"]
    assert r["final_error_max_m"] == 1.0 and math.isnan(r["settle_time_median_s"])


def test_representative_cases_pick_distinct_moves():
    cases = held_out_cases("position")
    idx = cl.representative_cases("position", cases)
    labels = [cases[i].label for i in idx]
    assert labels[:2] == ["lift 200 um, 6 N", "lower 200 um, 6 N"]
    assert len(set(labels)) == len(labels) >= 3


# --------------------------------------------------------------------------- piezo-eval


@needs_training
def test_eval_position_run_writes_documented_files(position_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert eval_main([str(position_run), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| pmd |" in printed and "| jog |" in printed and "| ppo |" in printed
    assert "| above |" in printed  # the run observes the load, which FromAbove reads
    rows = list(csv.DictReader((out / "results.csv").open()))
    n = len(HELD_OUT_MOVES) * 2 * len(HELD_OUT_LOADS)
    by = {}
    for r in rows:
        by.setdefault(r["controller"], []).append(r)
    assert set(by) == {"ppo", "pmd", "jog", "above"}
    assert all(len(v) == n for v in by.values())
    # the same cases, in the same order, for every controller
    assert [r["case"] for r in by["ppo"]] == [r["case"] for r in by["pmd"]]
    assert {r["direction"] for r in rows} == {"lift", "lower"}
    assert set(cl.COLUMNS) >= set(rows[0])
    res = json.loads((out / "results.json").read_text())
    t = res["tasks"]["position"]
    assert set(t["summary"]) == {"ppo", "pmd", "jog", "above"}
    for s in t["summary"].values():
        assert {"settled_fraction", "settle_time_median_s", "final_error_max_m",
                "overshoot_max_m"} <= set(s)
    assert set(t["ratios"]["ppo"]) == {"pmd", "jog", "above"}
    assert t["baselines"] == ["pmd", "jog", "above"]
    assert len(res["rows"]) == 4 * n
    figs = [p for p in res["figures"] if "step_response_" in p]
    assert figs and all((out / p.split("/")[-1]).is_file() for p in figs)


@needs_training
def test_eval_tracking_run(tracking_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert eval_main([str(tracking_run), "--out", str(out), "--loads", "0,6"]) == 0
    res = json.loads((out / "results.json").read_text())
    t = res["tasks"]["tracking"]
    assert set(t["summary"]) == {"ppo", "pmd"} and t["cases"] == 4
    assert {r["controller"] for r in res["rows"]} == {"ppo", "pmd"}
    assert "rms_error_after_change_mps" in res["rows"][0]
    assert any("speed_tracking_" in p for p in res["figures"])


@needs_training
@pytest.mark.parametrize("loads", ["0:7", "x", "-1", "0,99"])
def test_eval_bad_loads(position_run, tmp_path, capsys, loads):
    out = tmp_path / "eval"
    assert eval_main([str(position_run), "--out", str(out), "--loads", loads]) == 2
    assert "--loads" in _err(capsys)
    assert not out.exists()


@needs_training
def test_eval_out_is_a_file(position_run, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert eval_main([str(position_run), "--out", str(f)]) == 2
    assert "is a file" in _err(capsys)
    assert f.read_text() == "x"


@needs_training
def test_eval_refuses_a_mix_with_the_speed_task(position_run, trained_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert eval_main([str(position_run), str(trained_run), "--out", str(out)]) == 2
    assert "separate piezo-eval calls" in _err(capsys)
    assert not out.exists()


@needs_training
def test_learned_actions_do_not_depend_on_the_batch(position_run):
    """The learned policy's action for an observation is the same whether it is evaluated
    alone or in a batch of 32 (bit for bit): a case's evaluation does not depend on the
    cases run beside it. The reference is the single-row call."""
    import gymnasium as gym
    import numpy as np

    from agents.evaluation.policy import resolve_run

    pr = resolve_run(position_run, "final")
    act = cl.learned_policy(pr)
    space = gym.make(pr.cfg.env_id, **cl._env_kwargs(pr)).observation_space
    space.seed(0)
    obs = np.stack([space.sample() for _ in range(32)]) * 1e-3  # spread over a few units
    batch = act(obs)
    alone = np.concatenate([act(obs[i:i + 1]) for i in range(32)])
    np.testing.assert_array_equal(batch, alone)


@needs_training
def test_the_fast_row_path_is_predict_row_by_row(position_run):
    """deterministic_rows calls the policy's layers directly; its actions equal SB3's
    ``model.predict(row, deterministic=True)`` bit for bit, including the clip to the
    action space (the output layer shifted so that some actions pass it)."""
    import gymnasium as gym
    import torch

    from agents.evaluation.policy import deterministic_rows, resolve_run
    from agents.rl.checkpoints import load_model

    pr = resolve_run(position_run, "final")
    model = load_model(pr.model_path, device="cpu")
    space = gym.make(pr.cfg.env_id, **cl._env_kwargs(pr)).observation_space
    obs = np.random.default_rng(0).normal(0.0, 30.0, (64, space.shape[0])).astype(np.float32)
    rows = deterministic_rows(model)
    for shift in (0.0, 1.0):  # the briefly trained net's actions, then shifted past +1
        with torch.no_grad():
            model.policy.action_net.bias += shift
        fast = rows(obs)
        ref = np.concatenate([model.predict(obs[i:i + 1], deterministic=True)[0]
                              for i in range(64)])
        assert fast.dtype == ref.dtype and fast.shape == ref.shape == (64, 1)
        np.testing.assert_array_equal(fast, ref)
    assert np.any(ref == 1.0) and np.any(ref < 1.0)  # the clip was exercised


@needs_training
def test_eval_replicas_pool_dithered_runs(position_run, tmp_path, capsys):
    """--replicas 2: every case twice (replica 0 and one dithered copy), the rows tagged
    with their replica and replica 0 the same as an evaluation without replicas."""
    one, two = tmp_path / "one", tmp_path / "two"
    common = [str(position_run), "--loads", "4", "--direction", "lift", "--no-plots"]
    assert eval_main([*common, "--out", str(one)]) == 0
    assert eval_main([*common, "--out", str(two), "--replicas", "2", "--dither",
                      "1e-4"]) == 0
    assert "x 2 replicas" in capsys.readouterr().out
    r1 = json.loads((one / "results.json").read_text())
    r2 = json.loads((two / "results.json").read_text())
    assert r2["tasks"]["position"]["replicas"] == 2
    assert len(r2["rows"]) == 2 * len(r1["rows"])
    rep0 = [r for r in r2["rows"] if r["replica"] == 0]
    assert [r["replica"] for r in r1["rows"]] == [0] * len(r1["rows"])
    assert rep0 == r1["rows"]
    assert {r["replica"] for r in csv.DictReader((two / "results.csv").open())} == {"0", "1"}


@needs_training
@pytest.mark.parametrize("args, name", [(["--replicas", "0"], "--replicas"),
                                        (["--replicas", "65"], "--replicas"),
                                        (["--replicas", "2", "--dither", "0"], "--dither"),
                                        (["--replicas", "2", "--dither", "0.5"], "--dither")])
def test_eval_bad_replicas(position_run, tmp_path, capsys, args, name):
    out = tmp_path / "eval"
    assert eval_main([str(position_run), "--out", str(out), *args]) == 2
    assert name in _err(capsys)
    assert not out.exists()


def test_eval_replicas_refused_for_the_speed_task(trained_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert eval_main([str(trained_run), "--out", str(out), "--replicas", "2"]) == 2
    assert "--replicas" in _err(capsys)
    assert not out.exists()


def test_tuning_cases_are_a_set_apart_from_the_held_out_one():
    """--cases tuning runs the PMD loops' tuning cases: the same loads, none of the
    held-out moves or profiles; a position direction filter still applies."""
    from agents.closedloop.tuning import TUNING_LOADS, tuning_cases

    for task in ("position", "tracking"):
        tune = cl.cases_for(task, case_set="tuning")
        assert [c.label for c in tune] == [c.label for c in tuning_cases(task)]
        assert not {c.label for c in tune} & {c.label for c in cl.cases_for(task)}
        assert {c.load for c in tune} == set(TUNING_LOADS)
    lifts = cl.cases_for("position", directions=("lift",), case_set="tuning")
    assert lifts and all(c.move > 0 for c in lifts)
    assert [c.load for c in cl.cases_for("tracking", [2.0], case_set="tuning")] == [2.0, 2.0]
    with pytest.raises(cl.EvalError, match="--cases"):
        cl.cases_for("tracking", case_set="test")


def test_the_validation_set_is_drawn_in_the_held_out_design_but_apart_from_it():
    """--cases validation: moves within the held-out sizes' range (one per stratum of the
    log range), profiles within the held-out levels' magnitudes, every load of 0-6 N at
    1 N, the held-out load-step rule (L -> 6 N - L at 60 %); the same draw every time, and
    no case of the held-out or the tuning set."""
    from agents.closedloop import case_sets as cs
    from agents.closedloop.evaluate import HELD_OUT_MOVES, HELD_OUT_PROFILES

    for task in ("position", "tracking"):
        val = cl.cases_for(task, case_set="validation")
        assert val == cl.cases_for(task, case_set="validation")  # one fixed draw
        others = {c.label for s in ("held-out", "tuning") for c in cl.cases_for(task, case_set=s)}
        assert not {c.label for c in val} & others
        assert sorted({c.load for c in val}) == list(cs.VALIDATION_LOADS) == [0, 1, 2, 3, 4, 5, 6]
    moves = cs.validation_moves()
    assert len(moves) == cs.VALIDATION_MOVES
    lo, hi = np.log(min(HELD_OUT_MOVES)), np.log(max(HELD_OUT_MOVES))
    u = (np.log(moves) - lo) / (hi - lo) * len(moves)
    assert np.array_equal(np.floor(u), np.arange(len(moves)))  # one per stratum
    held_mags = [abs(v) for lv, _, _ in HELD_OUT_PROFILES for v in lv]
    for levels, ramps, _name in cs.validation_profiles():
        assert len(levels) == len(ramps) == 4
        assert all(min(held_mags) <= abs(v) <= max(held_mags) for v in levels)
    track = cl.cases_for("tracking", case_set="validation")
    assert len(track) == cs.VALIDATION_PROFILES * len(cs.VALIDATION_LOADS)
    assert all(c.load_steps == ((0.6, 6.0 - c.load),) for c in track)
    pos = cl.cases_for("position", directions=("lower",), case_set="validation")
    assert len(pos) == cs.VALIDATION_MOVES * len(cs.VALIDATION_LOADS)
    assert all(c.move < 0 for c in pos)
    assert {c.load for c in cl.cases_for("tracking", [2.5], case_set="validation")} == {2.5}
    with pytest.raises(ValueError, match="case_set"):
        cs.cases_for("tracking", [1.0], case_set="test")


@needs_training
def test_eval_tracking_run_on_the_tuning_cases(tracking_run, tmp_path):
    out = tmp_path / "eval"
    assert eval_main([str(tracking_run), "--out", str(out), "--loads", "0",
                      "--cases", "tuning", "--no-plots"]) == 0
    res = json.loads((out / "results.json").read_text())
    t = res["tasks"]["tracking"]
    assert res["case_set"] == t["case_set"] == "tuning"
    assert t["case_labels"] == [c.label for c in cl.cases_for("tracking", [0.0],
                                                                case_set="tuning")]


def test_eval_cases_refused_for_the_speed_task(trained_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert eval_main([str(trained_run), "--out", str(out), "--cases", "tuning"]) == 2
    assert "--cases" in _err(capsys)
    assert not out.exists()


@pytest.mark.parametrize("shared", [True, False])
def test_the_fast_row_path_with_either_features_extractor(shared):
    """The same bit-for-bit equality with predict for a freshly built PPO on a Box env,
    with the actor's features extractor shared with the critic or its own."""
    from stable_baselines3 import PPO

    from agents.evaluation.policy import deterministic_rows

    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, seed=0, device="cpu",
                policy_kwargs={"share_features_extractor": shared, "log_std_init": -1.0})
    obs = np.random.default_rng(1).normal(0.0, 3.0, (16, 3)).astype(np.float32)
    ref = np.concatenate([model.predict(obs[i:i + 1], deterministic=True)[0]
                          for i in range(16)])
    np.testing.assert_array_equal(deterministic_rows(model)(obs), ref)
