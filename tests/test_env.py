"""PiezoLegsEnv: API checks, determinism, driver limits, the paper drive, errors, pickling."""

import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import piezo_env
from piezo_env.config import PiezoLegsConfig
from piezo_env.core import PiezoLegsCore
from piezo_env.env import PiezoLegsEnv
from piezo_env.physics import Trapezoid, WaveformTable, simulate
from piezo_env.physics.params import calibrated_params

IDS = list(piezo_env.ENV_IDS)
ROOT = Path(__file__).resolve().parents[1]


def volts_to_action(v, vmin=0.0, vmax=24.0):
    return 2.0 * (np.asarray(v) - vmin) / (vmax - vmin) - 1.0


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning either
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(env_id).unwrapped)


def test_make_in_fresh_process():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('piezo_env:PiezoLegs-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "obs, r, te, tr, info = env.step(env.action_space.sample())\n"
        "assert env.spec.max_episode_steps is None, env.spec\n"
        "assert env.spec.reward_threshold == 4000.0, env.spec\n"
        "v = gym.make_vec('PiezoLegs-v0', num_envs=3)\n"
        "assert type(v.unwrapped).__name__ == 'PiezoLegsVectorEnv', type(v)\n"
        "w = gym.make('piezo_env:PiezoLegsWaveform-v0')\n"
        "assert w.action_space.shape == (17,)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_import_is_light():
    """Registration does not import the env modules, SB3 or torch."""
    code = (
        "import sys, piezo_env\n"
        "bad = [m for m in ('piezo_env.env', 'stable_baselines3', 'torch') if m in sys.modules]\n"
        "assert not bad, bad\n"
        "import piezo_env.physics, piezo_env.calibrate\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    rec = [obs]
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        rec.append(np.concatenate([obs, [r, te, tr, info["rod_speed_mps"]]]))
        if te or tr:
            rec.append(env.reset()[0])
    return np.concatenate(rec)


@pytest.mark.parametrize("kwargs", [
    {},
    {"randomize": True, "position_noise": 2e-8, "observe": "full", "observe_load": True},
    {"action_mode": "electrodes", "episode_duration": 1e-3},
    {"action_mode": "waveform", "steps_per_cycle": 16, "episode_duration": 5e-3},
])
def test_same_seed_same_trajectory(kwargs):
    env = PiezoLegsEnv(**kwargs)
    acts = np.random.default_rng(1).uniform(-1, 1, (60, env.action_space.shape[0]))
    a = rollout(env, 7, acts)
    b = rollout(PiezoLegsEnv(**kwargs), 7, acts)
    np.testing.assert_array_equal(a, b)
    c = rollout(env, 8, acts)
    if kwargs.get("randomize") or kwargs.get("load") is None:
        assert not np.array_equal(a, c)  # another seed draws another load


def test_reward_parts_sum_and_info():
    env = PiezoLegsEnv(energy_weight=0.5, clip_weight=0.01, load=1.0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 4))
        assert r == info["reward_speed"] + info["reward_energy"] + info["reward_clip"]
        assert info["reward_energy"] == -0.5 * info["electrical_energy_mj"]
        assert info["reward_clip"] == -0.01 * info["clipped_v"]
        assert info["reward_speed"] == pytest.approx(info["rod_speed_mps"] * 1e3)
        assert info["normal_forces_n"].shape == (4,)
        assert info["load_n"] == 1.0
        assert np.isfinite(info["electrical_power_w"])
    assert info["clipped_v"] >= 0.0
    w = PiezoLegsEnv(action_mode="waveform", steps_per_cycle=16, direction="lower",
                     energy_weight=1.0)
    w.reset(seed=0)
    _, r, _, _, info = w.step(np.zeros(17))
    assert r == info["reward_speed"] + info["reward_energy"] + info["reward_clip"]
    assert info["reward_speed"] == pytest.approx(-info["rod_speed_mps"] * 1e3)
    assert 100.0 <= info["frequency_hz"] <= 2500.0


def test_slew_limit_and_clipping():
    """A 0 -> 24 V jump is cut to I_max / C per second; the rest is reported."""
    env = PiezoLegsEnv(load=0.0)
    env.reset(seed=0)
    cfg = env.config
    slew = cfg.current_limit / cfg.motor_params.channel_capacitance
    _, _, _, _, info = env.step(np.ones(4))
    reached = slew * cfg.control_period
    np.testing.assert_allclose(env.core.u[0], reached)
    assert info["clipped_v"] == pytest.approx(4 * (24.0 - reached))
    # mean channel current over the ramp stays within the limit
    env2 = PiezoLegsEnv(load=0.0, current_limit=10.0)
    env2.reset(seed=0)
    _, _, _, _, info2 = env2.step(np.ones(4))
    assert info2["clipped_v"] == 0.0
    np.testing.assert_allclose(env2.core.u[0], 24.0)


def test_control_period_and_physics_dt():
    cfg = PiezoLegsConfig()
    assert cfg.substeps == 2 and cfg.dt == pytest.approx(12.5e-6)
    cfg = PiezoLegsConfig(control_period=30e-6)
    assert cfg.substeps == 3 and cfg.dt == pytest.approx(10e-6)
    cfg = PiezoLegsConfig(control_period=50e-6, physics_dt=5e-6)
    assert cfg.substeps == 10
    with pytest.raises(ValueError, match="physics_dt"):
        PiezoLegsConfig(control_period=50e-6, physics_dt=7e-6)


@pytest.mark.parametrize("direction,load", [("lift", 0.0), ("lift", 2.0), ("lower", 2.0)])
def test_paper_trapezoid_through_channels_matches_simulate(direction, load):
    """The paper's trapezoid sampled at the control times and played as channel actions
    gives the physics core's mean speed (same 12.5 us physics step) within 1 %."""
    drive = Trapezoid(direction=direction)
    env = PiezoLegsEnv(load=load, direction=direction, episode_duration=0.05)
    env.reset(seed=0)
    period = env.config.control_period
    n = int(round(20 / drive.frequency / period))
    xs = [0.0]
    for k in range(1, n + 1):
        _, _, te, tr, info = env.step(volts_to_action(drive.channels(k * period)))
        assert not (te or tr)
        if k > 10:  # after the start-up slew, the trapezoid is within the driver's limits
            assert info["clipped_v"] < 1e-9
        xs.append(env.core.state.rod_x[0])
    k0 = n - int(round(5 / drive.frequency / period))
    v_env = (xs[n] - xs[k0]) / ((n - k0) * period)
    res = simulate(calibrated_params(), drive, load=load, duration=n * period, dt=12.5e-6)
    i0, i1 = np.argmin(abs(res.t - k0 * period)), np.argmin(abs(res.t - n * period))
    v_sim = (res.rod_x[i1, 0] - res.rod_x[i0, 0]) / (res.t[i1] - res.t[i0])
    assert abs(v_sim) > 1e-3
    assert v_env == pytest.approx(v_sim, rel=0.01)


def test_waveform_table_semantics():
    """Waveform targets are WaveformTable.channels at the end of each physics step."""
    for direction in ("lift", "lower"):
        cfg = PiezoLegsConfig(action_mode="waveform", direction=direction, steps_per_cycle=40,
                              waveform_samples=7)
        core = PiezoLegsCore(cfg, 2)
        a = np.random.default_rng(3).uniform(-1, 1, (2, 8))
        got = core.player.targets(a)
        for i in range(2):
            table = WaveformTable(samples=12.0 * (a[i, 1:] + 1.0), frequency=1.0,
                                  direction=direction)
            want = table.channels(np.arange(1, 41) / 40)
            np.testing.assert_allclose(got[i], want, atol=1e-12)


def test_waveform_trapezoid_matches_simulate():
    """The trapezoid as a 16-sample table (exact: corners on the samples) at 925 Hz in the
    waveform mode gives the physics core's speed at the same physics step."""
    spc = 64
    env = PiezoLegsEnv(action_mode="waveform", min_frequency=925.0, max_frequency=925.0,
                       steps_per_cycle=spc, load=2.0, episode_duration=0.05)
    env.reset(seed=0)
    drive = Trapezoid()
    table = drive.voltage(np.arange(16) / 16)
    a = np.concatenate([[0.0], volts_to_action(table)])
    xs = [0.0]
    for _ in range(20):
        _, _, _, _, info = env.step(a)
        xs.append(env.core.state.rod_x[0])
    assert info["frequency_hz"] == pytest.approx(925.0)
    v_env = (xs[-1] - xs[-6]) * 925.0 / 5
    dt = 1.0 / (925.0 * spc)
    res = simulate(calibrated_params(), drive, load=2.0, duration=20 / 925.0, dt=dt)
    assert v_env == pytest.approx(float(res.mean_speed(5)[0]), rel=0.01)


def test_bad_actions_raise():
    env = PiezoLegsEnv()
    env.reset(seed=0)
    for bad in (np.array([np.nan, 0, 0, 0]), np.array([0, np.inf, 0, 0]),
                np.array([0, 0, 0, -np.inf])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    for bad in (np.zeros(3), np.zeros((1, 4)), np.zeros(8), 0.5):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    with pytest.raises(TypeError, match="action"):
        env.step(["a", "b", "c", "d"])
    # out-of-range finite actions are clipped to [-1, 1]
    obs, *_ = env.step(np.array([5.0, -5.0, 0.5, 1.0]))
    np.testing.assert_array_equal(obs[2:6], np.array([1.0, -1.0, 0.5, 1.0], np.float32))


def test_unknown_option_raises():
    env = PiezoLegsEnv()
    with pytest.raises(ValueError, match="bogus"):
        env.reset(seed=0, options={"bogus": 1})
    with pytest.raises(ValueError, match="load"):
        env.reset(seed=0, options={"load": -1.0})
    _, info = env.reset(seed=0, options={"load": 3.5})
    assert info["load_n"] == 3.5


@pytest.mark.parametrize("kwargs,match", [
    ({"bogus": 1}, "bogus"),
    ({"voltage_max": 1000.0}, r"voltage_max.*\[-100, 100\]"),
    ({"voltage_min": 30.0}, "voltage_min"),
    ({"control_period": 0.0}, r"control_period.*\[1e-06, 0.01\]"),
    ({"current_limit": -0.1}, r"current_limit.*\[0.0001, 10\]"),
    ({"load": 100.0}, r"load.*\[0, 50\]"),
    ({"load_range": (3.0, 1.0)}, "load_range"),
    ({"load_range": (0.0, 60.0)}, r"load_range\[1\]"),
    ({"max_frequency": 1e6}, r"max_frequency.*\[1, 20000\]"),
    ({"min_frequency": 3000.0}, "min_frequency"),
    ({"waveform_samples": 1}, r"waveform_samples.*\[2, 1024\]"),
    ({"waveform_samples": 2.5}, "waveform_samples"),
    ({"steps_per_cycle": 2}, "steps_per_cycle"),
    ({"episode_duration": float("nan")}, "episode_duration"),
    ({"position_noise": 1.0}, "position_noise"),
    ({"energy_weight": -1.0}, "energy_weight"),
    ({"travel": 0.0}, "travel"),
    ({"friction": "glue"}, "friction"),
    ({"action_mode": "torque"}, "action_mode"),
    ({"observe": "everything"}, "observe"),
    ({"direction": "up"}, "direction"),
    ({"params": "paper"}, "params"),
    ({"render_mode": "video"}, "render_mode"),
    ({"render_speed": 0.0}, "render_speed"),
    ({"randomize": "yes"}, "randomize"),
    ({"action_mode": "waveform", "physics_dt": 1e-6}, "physics_dt"),
])
def test_bad_kwargs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PiezoLegsEnv(**kwargs)


def test_params_choices():
    from piezo_env.physics import TABLE1

    assert PiezoLegsConfig(params="table1").motor_params == TABLE1
    assert PiezoLegsConfig().motor_params == calibrated_params()
    p = TABLE1.replace(preload=40.0)
    env = PiezoLegsEnv(params=p, friction="coulomb")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.ones(4))
    assert info["normal_forces_n"].sum() == pytest.approx(40.0)


@pytest.mark.parametrize("friction", ["coulomb", "lugre"])
def test_other_friction_laws_run(friction):
    env = PiezoLegsEnv(friction=friction, load=1.0)
    env.reset(seed=0)
    drive = Trapezoid()
    for k in range(1, 200):
        obs, r, *_ = env.step(volts_to_action(drive.channels(k * 25e-6)))
    assert np.all(np.isfinite(obs)) and np.isfinite(r)


def test_observation_layout():
    env = PiezoLegsEnv(observe="full", observe_load=True, load=2.5)
    obs, _ = env.reset(seed=0)
    names = env.observation_names
    assert len(names) == obs.shape[0] == env.observation_space.shape[0] == 25
    assert obs[names.index("load_n")] == pytest.approx(2.5)
    assert obs[names.index("clock_cos")] == 1.0
    np.testing.assert_array_equal(obs[2:6], -1.0)  # 0 V held
    for _ in range(10):
        obs, _, _, _, info = env.step(np.ones(4))
    assert obs.dtype == np.float32
    normals = obs[[names.index(f"normal_force_n_leg{k}") for k in range(1, 5)]]
    np.testing.assert_allclose(normals, info["normal_forces_n"], rtol=1e-6)
    assert normals.sum() == pytest.approx(50.0, rel=1e-5)  # they share the preload
    t = 10 * 25e-6
    assert obs[names.index("clock_sin")] == pytest.approx(np.sin(2 * np.pi * 925 * t), abs=1e-6)
    assert obs[0] == pytest.approx(info["rod_speed_mps"] * 1e3, rel=1e-5)


def test_position_noise():
    env = PiezoLegsEnv(position_noise=1e-7, load=0.0)
    obs, _ = env.reset(seed=0)
    xs = [obs[1]]
    for _ in range(400):
        obs, *_ = env.step(-np.ones(4))
        xs.append(obs[1] - env.core.state.rod_x[0] * 1e6)
    assert np.std(xs) == pytest.approx(0.1, rel=0.2)  # um


def test_truncation_and_termination():
    env = gym.make("PiezoLegs-v0", episode_duration=0.001)
    env.reset(seed=0)
    for k in range(40):
        _, _, te, tr, _ = env.step(np.zeros(4, np.float32))
        assert not te
        assert tr == (k == 39)
    # a tiny stroke: a weight that slides the rod out terminates the episode
    env = PiezoLegsEnv(load=6.0, travel=2e-6)
    env.reset(seed=0)
    for _ in range(400):
        _, _, te, tr, _ = env.step(-np.ones(4))
        if te:
            break
    assert te and abs(env.core.state.rod_x[0]) > 2e-6


def test_render_rgb_array():
    env = PiezoLegsEnv(render_mode="rgb_array", load=2.0)
    env.reset(seed=0)
    f0 = env.render()
    assert f0.shape == (320, 480, 3) and f0.dtype == np.uint8
    for _ in range(20):
        env.step(np.array([1.0, -1.0, 1.0, -1.0]))
    f1 = env.render()
    assert f1.shape == f0.shape and not np.array_equal(f0, f1)
    with pytest.warns(UserWarning, match="render_mode"):
        assert PiezoLegsEnv().render() is None


def test_pickle_roundtrip():
    env = PiezoLegsEnv(load_range=(1.0, 2.0), position_noise=1e-8)
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.ones(4))
    for dumps, loads in ((pickle.dumps, pickle.loads), (cloudpickle.dumps, pickle.loads)):
        clone = loads(dumps(env))
        a = np.array([0.3, -0.2, 0.9, -1.0])
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
        np.testing.assert_array_equal(env.reset()[0], clone.reset()[0])
