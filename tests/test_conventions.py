"""Conventions shared by every front-end (gym.make, make_vec, the SB3 VecEnv): one episode
length, the reward threshold, input checks (actions, seeds, options, drives) raised before
any work, step before reset, the render modes listed."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import piezo_env
from piezo_env import inputs
from piezo_env.env import PiezoLegsEnv
from piezo_env.physics import Sinusoid, Trapezoid, WaveformTable
from piezo_env.sb3 import make_sb3_vec_env
from piezo_env.vector_env import PiezoLegsVectorEnv


def episode_length_gym(duration, **kw):
    env = gym.make("PiezoLegs-v0", episode_duration=duration, **kw)
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        _, _, te, tr, _ = env.step(np.zeros(4, np.float32))
        if te or tr:
            return n


def episode_length_vec(duration):
    venv = gym.make_vec("PiezoLegs-v0", num_envs=2, episode_duration=duration)
    venv.reset(seed=0)
    n = 0
    while True:
        n += 1
        _, _, te, tr, _ = venv.step(np.zeros((2, 4), np.float32))
        if (te | tr).any():
            return n


def episode_length_sb3(duration):
    venv = make_sb3_vec_env(2, seed=0, episode_duration=duration, info_keys=())
    venv.reset()
    n = 0
    while True:
        n += 1
        _, _, dones, _ = venv.step(np.zeros((2, 4), np.float32))
        if dones.any():
            return n


@pytest.mark.parametrize("duration,steps", [(0.04, 1600), (0.005, 200)])
def test_one_episode_length_for_every_front_end(duration, steps):
    assert episode_length_gym(duration) == steps
    assert episode_length_vec(duration) == steps
    assert episode_length_sb3(duration) == steps
    # a user's max_episode_steps still truncates earlier
    assert episode_length_gym(duration, max_episode_steps=7) == 7


def test_default_episodes_and_spec():
    for env_id, steps in (("PiezoLegs-v0", 800), ("PiezoLegsWaveform-v0", 100)):
        spec = gym.spec(env_id)
        assert spec.max_episode_steps is None
        assert spec.reward_threshold == piezo_env.episode_return(
            piezo_env.THRESHOLD_SPEED_MM_S, steps)
        env = gym.make(env_id)
        assert env.spec.max_episode_steps is None
        assert env.spec.reward_threshold == spec.reward_threshold
        check_env(env.unwrapped, skip_render_check=True)
    assert gym.spec("PiezoLegs-v0").reward_threshold == 4000.0
    assert gym.spec("PiezoLegsWaveform-v0").reward_threshold == 500.0
    assert episode_length_gym(0.02) == 800


def test_reward_threshold_is_a_mean_speed():
    """The return of an episode is the sum of per-step speeds [mm/s]: a steady 5 mm/s over
    800 steps is the threshold; doing nothing is far below."""
    env = gym.make("PiezoLegs-v0", load=0.0)
    env.reset(seed=0)
    total, n = 0.0, 0
    while True:
        _, r, te, tr, info = env.step(np.full(4, -1.0, np.float32))
        total += r
        n += 1
        assert r == pytest.approx(info["rod_speed_mps"] * 1e3)
        if te or tr:
            break
    assert n == 800 and abs(total) < env.spec.reward_threshold / 100


# --- actions ---
GOOD = [np.zeros(4, dt) for dt in (np.float16, np.float32, np.float64, np.int8, np.int64,
                                   np.uint8)] + [[0, 0.5, -1, 1], (0.0, 0.0, 0.0, 0.0)]
BAD_TYPE = [np.zeros(4, complex), [1j, 0, 0, 0], np.zeros(4, bool), [True, False, True, True],
            ["0.5", "0", "0", "0"], np.array(["1", "1", "1", "1"]), [0.0, None, 0.0, 0.0],
            [0.0, "x", 0.0, 0.0], np.array([b"1", b"1", b"1", b"1"])]
BAD_VALUE = [np.zeros(3), np.zeros((1, 4)), 0.5, [np.nan, 0, 0, 0], [0, 0, np.inf, 0],
             [[0, 0], [0]]]


@pytest.mark.parametrize("a", GOOD)
def test_check_actions_accepts_real_numbers(a):
    out = inputs.check_actions(a, (4,))
    assert out.dtype == np.float64 and out.shape == (4,)


@pytest.mark.parametrize("a", BAD_TYPE)
def test_check_actions_rejects_other_kinds(a):
    with pytest.raises(TypeError, match="action"):
        inputs.check_actions(a, (4,))


@pytest.mark.parametrize("a", BAD_VALUE)
def test_check_actions_shape_and_finite(a):
    with pytest.raises(ValueError, match="action"):
        inputs.check_actions(a, (4,))


def test_front_ends_reject_bad_actions_before_work():
    env = PiezoLegsEnv(load=1.0)
    env.reset(seed=0)
    venv = PiezoLegsVectorEnv(2, load=1.0)
    venv.reset(seed=0)
    sb3 = make_sb3_vec_env(2, seed=0, load=1.0, info_keys=())
    sb3.reset()
    for bad in (np.ones(4, complex), np.ones(4, bool), ["1", "1", "1", "1"]):
        with pytest.raises(TypeError, match="action"):
            env.step(bad)
        with pytest.raises(TypeError, match="action"):
            venv.step(np.stack([bad, bad]))
        with pytest.raises(TypeError, match="action"):
            sb3.step_async(np.stack([bad, bad]))
    assert env.core.steps[0] == 0 and venv.core.steps.sum() == 0 and sb3.core.steps.sum() == 0
    # real numbers of any dtype still step
    env.step(np.ones(4, np.int32))
    venv.step(np.ones((2, 4), np.float16))
    sb3.step(np.ones((2, 4), np.uint8))
    assert env.core.steps[0] == 1 and (venv.core.steps == 1).all()


def test_step_before_reset_raises():
    with pytest.raises(ResetNeeded, match="reset"):
        PiezoLegsEnv().step(np.zeros(4))
    with pytest.raises(ResetNeeded, match="reset"):
        PiezoLegsVectorEnv(2).step(np.zeros((2, 4)))
    with pytest.raises(ResetNeeded, match="reset"):
        make_sb3_vec_env(2).step(np.zeros((2, 4)))
    with pytest.raises(ResetNeeded):  # gym.make's OrderEnforcing says the same
        gym.make("PiezoLegs-v0").step(np.zeros(4, np.float32))


# --- seeds and options ---
def test_check_seed():
    assert inputs.check_seed(None) is None
    assert inputs.check_seed(np.int64(3)) == 3 and inputs.check_seed(0) == 0
    for bad in (1.5, 2.0, "1", True, [1]):
        with pytest.raises(TypeError, match="seed"):
            inputs.check_seed(bad)
    with pytest.raises(ValueError, match=">= 0"):
        inputs.check_seed(-1)


def test_seeds_for():
    assert inputs.seeds_for(None, 3) == [None, None, None]
    assert inputs.seeds_for(4, 3) == [4, 5, 6]
    assert inputs.seeds_for([1, None, 3], 3) == [1, None, 3]
    assert inputs.seeds_for(np.array([7, 8]), 2) == [7, 8]
    for bad in (1.5, "abc", {1, 2, 3}, [1, 2.5, 3], [-1, 0, 1], True):
        with pytest.raises((TypeError, ValueError), match="seed"):
            inputs.seeds_for(bad, 3)
    with pytest.raises(ValueError, match="3 seeds"):
        inputs.seeds_for([1, 2], 3)


def test_single_env_seed_errors():
    env = PiezoLegsEnv()
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=1.5)
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed="3")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-2)
    obs, _ = env.reset(seed=np.int64(2))
    assert np.array_equal(obs, PiezoLegsEnv().reset(seed=2)[0])


def test_vector_seed_errors():
    venv = PiezoLegsVectorEnv(3)
    with pytest.raises(TypeError, match=r"seed.*integer >= 0"):
        venv.reset(seed=1.5)
    with pytest.raises(TypeError, match="seed"):
        venv.reset(seed="abc")
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=-1)
    with pytest.raises(ValueError, match=r"seed\[1\]"):
        venv.reset(seed=[0, -1, 2])
    with pytest.raises(ValueError, match="3 seeds"):
        venv.reset(seed=[0, 1])
    venv.reset(seed=(1, None, 3))


def test_sb3_seed_and_options_errors():
    venv = make_sb3_vec_env(3, info_keys=())
    with pytest.raises(ValueError, match="3 dicts"):
        venv.set_options([{"load": 1.0}] * 4)
    with pytest.raises(ValueError, match="3 dicts"):
        venv.set_options([{}])
    with pytest.raises(TypeError, match="options"):
        venv.set_options("load")
    with pytest.raises(TypeError, match=r"options\[1\]"):
        venv.set_options([{}, 3, {}])
    with pytest.raises(ValueError, match="bogus"):  # keys checked now, not at reset
        venv.set_options({"bogus": 1})
    for bad in (1.5, "abc", True):
        with pytest.raises(TypeError, match="seed"):
            venv.seed(bad)
    with pytest.raises(ValueError, match="seed"):
        venv.seed(-3)
    with pytest.raises(ValueError, match="3 seeds"):
        venv.seed([1, 2])
    assert venv.seed(5) == [5, 6, 7]
    assert len(venv.seed()) == 3
    venv.set_options([{"load": 0.5}, None, {"load": 2.0}])
    venv.seed([9, 10, 11])
    venv.reset()
    assert venv.get_attr("load")[0] == 0.5 and venv.get_attr("load")[2] == 2.0
    single = PiezoLegsEnv()
    assert single.reset(seed=10)[1]["load_n"] == venv.reset_infos[1]["load_n"]


# --- render modes listed are the ones that work ---
def test_metadata_lists_working_render_modes():
    sb3 = make_sb3_vec_env(1)
    for meta in (PiezoLegsEnv.metadata, PiezoLegsVectorEnv.metadata, sb3.metadata):
        assert sorted(meta["render_modes"]) == ["human", "rgb_array"]
        assert meta["render_fps"] == 30
    for mode in ("rgb_array",):
        assert PiezoLegsEnv(render_mode=mode).render_mode == mode
        assert make_sb3_vec_env(1, render_mode=mode).get_attr("render_mode") == [mode]
    with pytest.raises(ValueError, match="render_mode"):
        PiezoLegsVectorEnv(1, render_mode="ansi")
    with pytest.raises(TypeError, match="render_speed"):
        make_sb3_vec_env(1, render_speed="fast")


# --- drives ---
@pytest.mark.parametrize("make, field, exc", [
    (lambda: Trapezoid(frequency="925"), "frequency", TypeError),
    (lambda: Trapezoid(frequency=True), "frequency", TypeError),
    (lambda: Trapezoid(frequency=None), "frequency", TypeError),
    (lambda: Trapezoid(frequency=0), "frequency", ValueError),
    (lambda: Trapezoid(frequency=0.0), "frequency", ValueError),
    (lambda: Trapezoid(frequency=2e6), "frequency", ValueError),
    (lambda: Trapezoid(amplitude="24"), "amplitude", TypeError),
    (lambda: Trapezoid(amplitude=-1.0), "amplitude", ValueError),
    (lambda: Trapezoid(offset=1j), "offset", TypeError),
    (lambda: Trapezoid(ramp_fraction="0.25"), "ramp_fraction", TypeError),
    (lambda: Trapezoid(phase_shift_deg=False), "phase_shift_deg", TypeError),
    (lambda: Trapezoid(pair_shift_deg="180"), "pair_shift_deg", TypeError),
    (lambda: Trapezoid(pair_shift_deg=720.0), "pair_shift_deg", ValueError),
    (lambda: Trapezoid(direction=1), "direction", TypeError),
    (lambda: Sinusoid(amplitude=float("inf")), "amplitude", ValueError),
    (lambda: Sinusoid(frequency=-5), "frequency", ValueError),
    (lambda: WaveformTable(), "samples", TypeError),
    (lambda: WaveformTable(samples="0123"), "samples", TypeError),
    (lambda: WaveformTable(samples=["1", "2", "3"]), "samples", TypeError),
    (lambda: WaveformTable(samples=np.array([1j, 2, 3])), "samples", TypeError),
    (lambda: WaveformTable(samples=[True, False, True]), "samples", TypeError),
    (lambda: WaveformTable(samples=[1.0, None, 2.0]), "samples", TypeError),
    (lambda: WaveformTable(samples=[[1.0, 2.0], [3.0]]), "samples", ValueError),
    (lambda: WaveformTable(samples=np.zeros((2, 2))), "samples", ValueError),
    (lambda: WaveformTable(samples=[0.0, 1.0], frequency=0), "frequency", ValueError),
])
def test_bad_drive_fields(make, field, exc):
    with pytest.raises(exc, match=field):
        make()


def test_good_drive_fields():
    assert Trapezoid(frequency=np.float32(925)).frequency == np.float32(925)
    assert Trapezoid(frequency=1000, amplitude=np.int64(20)).channels(0.0).shape == (4,)
    w = WaveformTable(samples=np.arange(8, dtype=np.int16))
    assert w.samples.dtype == float and w.samples.shape == (8,)
    assert WaveformTable(samples=[0, 12, 24, 12]).voltage(np.array([0.25])) == 12.0
