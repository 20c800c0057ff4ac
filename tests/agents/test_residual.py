"""Residual control: the env gets clip(baseline + scale x correction, -1, 1).

Oracles: the PMD loop itself (a zero correction must reproduce its trajectory bit for bit,
through the training VecEnv and through the evaluation), the closed form of the sum, and the
config checks naming the key."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import yaml

import piezo_env  # noqa: F401
from agents.closedloop import PMDController, load_gains, run_cases
from agents.closedloop.baselines import make, settings_of
from agents.closedloop.evaluate import held_out_cases
from agents.closedloop.residual import Residual
from agents.rl import resolve
from agents.rl.config import ConfigError, from_dict
from agents.rl.residual_env import ResidualVecEnv, residual_of, with_baseline_gains
from piezo_env.sb3 import make_sb3_vec_env

SHORT = {"episode_duration": 0.004, "load_range": (0.0, 6.0), "observe_load": True}


def test_combine_is_the_clipped_sum():
    """combine = clip(pmd(obs) + scale clip(c, -1, 1), -1, 1), the PMD loop stepped once."""
    env = gym.make_vec("PiezoLegsPosition-v0", num_envs=4, **SHORT)
    obs, _ = env.reset(seed=1)
    ref = PMDController(load_gains("position")).bind(env)
    res = Residual(PMDController(load_gains("position")), 0.4).bind(env)
    c = np.array([[0.5], [-3.0], [0.0], [1.0]])
    for _ in range(3):
        base = ref.act(obs)
        np.testing.assert_array_equal(res.combine(obs, c),
                                      np.clip(base + 0.4 * np.clip(c, -1, 1), -1, 1))
    np.testing.assert_array_equal(res.baseline.integral, ref.integral)


def test_a_gated_residual_leaves_the_loop_alone_where_it_takes_no_correction():
    """gate: combine = base where the baseline's correctable() is False, the clipped sum
    elsewhere; FromAbove takes none while it holds."""
    from agents.closedloop.approach import DOWN, HOLD, FromAbove

    env = gym.make_vec("PiezoLegsPosition-v0", num_envs=4, **SHORT)
    obs, _ = env.reset(seed=1)
    obs = np.array(obs, float)
    names = env.unwrapped.core.task.observation_names
    obs[:2, names.index("position_error_um")] = 0.0  # on target: envs 0 and 1 keep holding
    obs[2:, names.index("position_error_um")] = -5.0  # 5 um above: envs 2 and 3 come down
    phases = np.array([HOLD, HOLD, DOWN, DOWN], float)
    ref = FromAbove().bind(env)
    ref.phase[:] = phases
    base = ref.act(obs)
    np.testing.assert_array_equal(ref.correctable(), [False, False, True, True])
    c = np.full((4, 1), 0.3)
    res = Residual(FromAbove(), 0.5, gate=True).bind(env)
    res.baseline.phase[:] = phases
    np.testing.assert_array_equal(res.combine(obs, c),
                                  np.where([[False], [False], [True], [True]],
                                           np.clip(base + 0.15, -1, 1), base))
    # ungated, the same state takes the correction everywhere
    res = Residual(FromAbove(), 0.5).bind(env)
    res.baseline.phase[:] = phases
    np.testing.assert_array_equal(res.combine(obs, c), np.clip(base + 0.15, -1, 1))
    with pytest.raises(ValueError, match="gate"):
        Residual(FromAbove(), 0.5, gate="yes")


def test_the_sum_is_clipped_to_the_limit():
    """limit L: combine = clip(base + scale c, -L, L); L = 1 is the env's own clip."""
    env = gym.make_vec("PiezoLegsPosition-v0", num_envs=4, **SHORT)
    obs, _ = env.reset(seed=1)
    ref = PMDController(load_gains("position")).bind(env)
    res = Residual(PMDController(load_gains("position")), 1.0, limit=0.98).bind(env)
    c = np.array([[1.0], [-1.0], [0.0], [0.01]])
    for _ in range(3):
        base = ref.act(obs)
        out = res.combine(obs, c)
        np.testing.assert_array_equal(out, np.clip(base + c, -0.98, 0.98))
        assert np.all(np.abs(out) <= 0.98)
    for bad in (0.0, 1.5, np.nan):
        with pytest.raises(ValueError, match="limit"):
            Residual(PMDController(), 0.5, limit=bad)


def test_zero_correction_is_the_baseline_bit_for_bit():
    """Training VecEnv with zero actions == the PMD loop driving the same SB3 VecEnv."""
    kw = resolve.env_kwargs(from_dict({"env_id": "PiezoLegsPosition-v0", "env": dict(
        SHORT, load_range=[0.0, 6.0], task_options={"observe_log_error": True})}))
    a = make_sb3_vec_env(3, seed=5, **kw)
    b = make_sb3_vec_env(3, seed=5, **kw)
    wrapped = ResidualVecEnv(a, Residual(PMDController(load_gains("position")), 0.5))
    pmd = PMDController(load_gains("position")).bind(b)
    oa, ob = wrapped.reset(), b.reset()
    steps = a.unwrapped.core.episode_steps
    for _ in range(steps + 5):  # across an autoreset
        oa, ra, da, _ = wrapped.step(np.zeros((3, 1), np.float32))
        act = pmd.act(ob).astype(np.float32)
        ob, rb, db, _ = b.step(act)
        if db.any():
            pmd.reset(idx=db)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)


def test_evaluation_of_a_zero_correction_equals_the_baseline():
    """run_cases on a Residual whose policy outputs 0 gives the PMD loop's metrics."""
    cases = held_out_cases("position")[:6]
    kw = {"episode_duration": 0.004}
    zero = Residual(PMDController(load_gains("position")), 1.0,
                    lambda obs: np.zeros((len(obs), 1)))
    r1 = run_cases(zero, "PiezoLegsPosition-v0", cases, env_kwargs=kw)
    r2 = run_cases(PMDController(load_gains("position")), "PiezoLegsPosition-v0", cases,
                   env_kwargs=kw)
    assert r1.rows == r2.rows


def test_config_checks_name_the_key():
    with pytest.raises(ConfigError, match="residual.baseline"):
        from_dict({"env_id": "PiezoLegs-v0", "residual": {"baseline": "pmd"}})
    with pytest.raises(ConfigError, match=r"residual.scale.*\(0, 2\]"):
        from_dict({"env_id": "PiezoLegsPosition-v0",
                   "residual": {"baseline": "pmd", "scale": 0.0}})
    with pytest.raises(ConfigError, match=r"residual.limit.*\(0, 1\]"):
        from_dict({"env_id": "PiezoLegsPosition-v0",
                   "residual": {"baseline": "pmd", "limit": 1.2}})
    with pytest.raises(ConfigError, match="residual.gate.*bool"):
        from_dict({"env_id": "PiezoLegsPosition-v0",
                   "residual": {"baseline": "pmd", "gate": 1}})
    with pytest.raises(ConfigError, match="residual.gains.*kq"):
        from_dict({"env_id": "PiezoLegsPosition-v0",
                   "residual": {"baseline": "pmd", "gains": {"kq": 1.0}}})
    with pytest.raises(ConfigError, match="residual.gains"):
        from_dict({"env_id": "PiezoLegsPosition-v0", "residual": {"gains": {"kp": 1.0}}})
    with pytest.raises(ValueError, match="scale"):
        Residual(PMDController(), 3.0)
    with pytest.raises(ValueError, match="no correction policy"):
        Residual(PMDController(), 1.0).act(np.zeros((1, 3)))


def test_runs_record_the_gains_they_train_on():
    """An empty residual.gains becomes the stored tuned set; the speed task has none."""
    cfg = from_dict({"env_id": "PiezoLegsSpeed-v0", "residual": {"baseline": "pmd"}})
    full = with_baseline_gains(cfg)
    assert full.residual.gains == load_gains("tracking").to_dict()
    assert yaml.safe_load(yaml.safe_dump(full.to_dict()))["residual"]["gains"]
    assert with_baseline_gains(full) is full
    assert residual_of(from_dict({"env_id": "PiezoLegs-v0"})) is None
    assert settings_of("position", "pmd", {"kp": 10.0}).kp == 10.0
    assert type(make("tracking", "pmd")).__name__ == "PMDSpeedController"
