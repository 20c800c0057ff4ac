"""PiezoLegsVectorEnv: make_vec, next-step autoreset, identity with the single env,
random-action robustness."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import piezo_env  # noqa: F401  (registers the ids)
from piezo_env.env import PiezoLegsEnv
from piezo_env.vector_env import PiezoLegsVectorEnv

# short episodes so that resets (and their generator draws) are part of the trajectories
KWARGS = [
    {"episode_duration": 5e-4, "randomize": True, "position_noise": 3e-8, "observe": "full",
     "observe_load": True},
    {"action_mode": "electrodes", "episode_duration": 4e-4, "load_range": (0.0, 3.0)},
    {"action_mode": "waveform", "steps_per_cycle": 8, "episode_duration": 3e-3,
     "randomize": True},
]


def vector_events(venv, seed, actions):
    """Per sub-env: the list of what happened, in the single env's terms."""
    n = venv.num_envs
    obs, _ = venv.reset(seed=seed)
    events = [[("reset", None, obs[i])] for i in range(n)]
    done = np.zeros(n, bool)
    for a in actions:
        obs, r, te, tr, info = venv.step(a)
        for i in range(n):
            if done[i]:
                assert r[i] == 0.0 and not te[i] and not tr[i]
                assert not info["_reward_speed"][i] and info["_load_n"][i]
                events[i].append(("reset", None, obs[i]))
            else:
                events[i].append(("step", a[i], obs[i], r[i], te[i], tr[i]))
        done = te | tr
    return events


def replay_single(kwargs, seed, events):
    env = PiezoLegsEnv(**kwargs)
    for k, ev in enumerate(events):
        if ev[0] == "reset":
            obs, _ = env.reset(seed=seed if k == 0 else None)
            np.testing.assert_array_equal(obs, ev[2])
        else:
            obs, r, te, tr, _ = env.step(ev[1])
            np.testing.assert_array_equal(obs, ev[2])
            assert r == ev[3] and te == ev[4] and tr == ev[5]


@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize("kwargs", KWARGS)
def test_vector_matches_single_envs(n, kwargs):
    venv = PiezoLegsVectorEnv(n, **kwargs)
    steps = 14 if kwargs.get("action_mode") == "waveform" else 45
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1.2, 1.2, (steps, n, venv.single_action_space.shape[0]))
    if kwargs.get("action_mode") == "waveform":
        actions[..., 0] = rng.uniform(-1, 1, (steps, n))  # frequencies differ per sub-env
    events = vector_events(venv, 11, actions)
    assert any(ev[0] == "reset" for ev in events[0][1:])  # autoresets happened
    for i in range(n):
        replay_single(kwargs, 11 + i, events[i])


def test_make_vec_returns_native_vector_env():
    venv = gym.make_vec("PiezoLegs-v0", num_envs=4)
    assert isinstance(venv, PiezoLegsVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.max_episode_steps is None  # the env truncates by episode_duration
    venv = gym.make_vec("PiezoLegs-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        max_episode_steps=3, load=1.0)
    venv.reset(seed=0)
    for _ in range(3):
        _, _, te, tr, info = venv.step(np.zeros((2, 4), np.float32))
    assert tr.all() and not te.any()
    np.testing.assert_array_equal(info["load_n"], [1.0, 1.0])
    w = gym.make_vec("PiezoLegsWaveform-v0", num_envs=3)
    assert w.single_action_space.shape == (17,)
    assert w.observation_space.shape == (3, 21)


def test_reset_seeds_and_options():
    venv = PiezoLegsVectorEnv(3)
    obs_a, info_a = venv.reset(seed=[4, 5, 6])
    obs_b, info_b = venv.reset(seed=4)
    np.testing.assert_array_equal(info_a["load_n"], info_b["load_n"])
    single = PiezoLegsEnv()
    for i in range(3):
        assert single.reset(seed=4 + i)[1]["load_n"] == info_a["load_n"][i]
    _, info = venv.reset(options={"load": 2.0})
    np.testing.assert_array_equal(info["load_n"], 2.0)
    with pytest.raises(ValueError, match="nope"):
        venv.reset(options={"nope": 0})
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])


def test_bad_vector_actions_raise():
    venv = PiezoLegsVectorEnv(4)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        venv.step(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="action"):
        venv.step(np.zeros(4))
    a = np.zeros((4, 4))
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match="action"):
        venv.step(a)
    with pytest.raises(ValueError, match="num_envs"):
        PiezoLegsVectorEnv(0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        PiezoLegsVectorEnv(2, max_episode_steps=0)


def test_vector_render():
    venv = PiezoLegsVectorEnv(2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (320, 480, 3)


def random_rollout(num_envs, steps, seed=0, **kwargs):
    venv = PiezoLegsVectorEnv(num_envs, **kwargs)
    obs, _ = venv.reset(seed=seed)
    venv.action_space.seed(seed)
    lo, hi = venv.single_observation_space.low, venv.single_observation_space.high
    core = venv.core
    worst = {"x": 0.0, "v": 0.0, "tip": 0.0, "normal": 0.0, "power": 0.0}
    for _ in range(steps):
        obs, r, te, tr, info = venv.step(venv.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        assert (obs >= lo).all() and (obs <= hi).all()
        st = core.state
        for f in st:
            assert np.isfinite(f).all()
        worst["x"] = max(worst["x"], np.abs(st.rod_x).max())
        worst["v"] = max(worst["v"], np.abs(st.rod_v).max())
        worst["tip"] = max(worst["tip"], np.abs(core.tip).max())
        worst["normal"] = max(worst["normal"], core.normal.max())
        worst["power"] = max(worst["power"], np.abs(info["electrical_power_w"]).max())
    p = core.config.motor_params
    assert worst["x"] < 1e-3  # m: under a millimetre in 0.02 s episodes
    assert worst["v"] < 0.1  # m/s
    assert worst["tip"] < 1e-5  # m
    assert worst["normal"] <= p.preload * 1.1 * (1 + 1e-9)  # the preload is shared
    assert worst["power"] < 100.0  # W
    return worst


def test_random_actions_100k_steps():
    """64 envs x 1600 steps = 102 400 steps of random actions (two episodes each, ~1 s):
    no NaN or inf, observations inside their space, the state bounded."""
    random_rollout(64, 1600, seed=1, randomize=True, observe="full")


def test_random_actions_other_modes():
    random_rollout(16, 200, action_mode="electrodes", direction="lower", friction="lugre")
    random_rollout(8, 20, action_mode="waveform", steps_per_cycle=16, randomize=True)
