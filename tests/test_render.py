"""Rendering: the frame's content, render_speed (frame skipping), the 'human' pygame window
(skipped without pygame), the pygame-missing error, and recording a video of a policy."""

import importlib.util
import sys

import gymnasium as gym
import numpy as np
import pytest

import piezo_env  # noqa: F401  (registers the ids)
from piezo_env import render
from piezo_env.env import PiezoLegsEnv
from piezo_env.inputs import FrameClock
from piezo_env.physics import Trapezoid
from piezo_env.sb3 import make_sb3_vec_env
from piezo_env.vector_env import PiezoLegsVectorEnv

HAS_PYGAME = importlib.util.find_spec("pygame") is not None
HAS_MOVIEPY = importlib.util.find_spec("moviepy") is not None
WHITE = np.array([255, 255, 255])


def frame_after(steps=0, **kwargs):
    env = PiezoLegsEnv(render_mode="rgb_array", **kwargs)
    env.reset(seed=0)
    drive = Trapezoid()
    for n in range(1, steps + 1):
        env.step(2.0 * drive.channels(n * 25e-6) / 24.0 - 1.0)
    return env.render()


def test_frame_text_weight_gravity_and_outlined_legs():
    f0 = frame_after(load=2.0)
    assert f0.shape == (render.HEIGHT, render.WIDTH, 3) and f0.dtype == np.uint8
    text = f0[:45]
    assert (text < 128).all(axis=2).sum() > 500  # two lines of dark text
    # a leg at 0 V: its stack is not white, and its outline is dark
    xc = render.LEG_X[0] - 7
    mid = (render.BASE_Y + render.TIP_Y) // 2
    assert not np.array_equal(f0[mid, xc], WHITE)
    row = f0[mid, xc - 10:xc + 1]
    assert (row.sum(axis=1) < 3 * 100).any()  # the outline
    # the gravity arrow (red) under the weight
    red = (f0[..., 0] > 150) & (f0[..., 1] < 80) & (f0[..., 2] < 80)
    assert red[:, :80].sum() > 50
    # the numbers change: time, speed and position after 200 steps
    f1 = frame_after(200, load=2.0)
    assert not np.array_equal(f0[:45], f1[:45])
    # a heavier weight is a bigger block; lowering flips the task arrow
    assert not np.array_equal(frame_after(load=6.0)[100:230, :80], f0[100:230, :80])
    assert not np.array_equal(frame_after(load=2.0, direction="lower")[50:70], f0[50:70])


def test_text_mask_is_cached_and_fast():
    mask, descent = render._text_mask("t = 1.000 ms", 9.5)
    assert mask.ndim == 2 and mask.max() > 0.9 and descent >= 0
    assert render._text_mask("t = 1.000 ms", 9.5)[0] is mask


def test_frame_clock():
    clock = FrameClock(None)
    assert all(clock.due(t) for t in (0.0, 1e-6, 2e-6))
    clock = FrameClock(1e-3, 30)  # one frame every 33.3 us simulated
    clock.reset()
    frames = sum(clock.due(k * 25e-6) for k in range(0, 401))  # 0 to 10 ms
    assert frames == pytest.approx(10e-3 / (1e-3 / 30) + 1, abs=1)


@pytest.mark.parametrize("speed", [None, 1e-3, 1e-2])
def test_render_speed_skips_frames(speed):
    env = PiezoLegsEnv(render_mode="rgb_array", render_speed=speed, episode_duration=0.01)
    venv = PiezoLegsVectorEnv(2, render_mode="rgb_array", render_speed=speed,
                              episode_duration=0.01)
    sb3 = make_sb3_vec_env(2, render_mode="rgb_array", render_speed=speed,
                           episode_duration=0.01, info_keys=())
    env.reset(seed=0)
    venv.reset(seed=0)
    sb3.reset()
    counts = np.array([[env.frame_due, venv.frame_due, sb3.frame_due]], int)
    for _ in range(400):
        env.step(np.zeros(4))
        venv.step(np.zeros((2, 4)))
        sb3.step(np.zeros((2, 4)))
        counts = np.vstack([counts, [env.frame_due, venv.frame_due, sb3.frame_due]])
    n = counts.sum(axis=0)
    assert n[0] == n[1] == n[2]  # one convention for every front-end
    expect = 401 if speed is None else 0.01 / (speed / 30) + 1
    assert n[0] == pytest.approx(expect, abs=1)
    assert env.render().shape == (320, 480, 3)  # rgb_array still renders on every call


def test_record_frames_of_a_policy(tmp_path):
    """The README's recipe without a video writer: a saved SB3 policy, the frames of one
    episode at a chosen slow-down (render_speed=1e-3: 1000 x; 30 frames per simulated ms)."""
    from stable_baselines3 import PPO

    PPO("MlpPolicy", PiezoLegsEnv(), n_steps=8, batch_size=8, device="cpu").save(
        tmp_path / "model.zip")
    model = PPO.load(tmp_path / "model.zip", device="cpu")
    env = gym.make("PiezoLegs-v0", render_mode="rgb_array", render_speed=1e-3,
                   episode_duration=2e-3, load=1.0)
    obs, _ = env.reset(seed=0)
    frames = [env.render()]
    done = False
    while not done:
        obs, r, te, tr, info = env.step(model.predict(obs, deterministic=True)[0])
        done = te or tr
        if env.unwrapped.frame_due:
            frames.append(env.render())
    assert len(frames) == pytest.approx(2e-3 / (1e-3 / 30) + 1, abs=1)
    assert all(f.shape == (320, 480, 3) for f in frames)
    env.close()


@pytest.mark.skipif(not HAS_MOVIEPY, reason="moviepy is not installed")
def test_record_video_wrapper(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("PiezoLegs-v0", render_mode="rgb_array", episode_duration=1e-3),
                      str(tmp_path), episode_trigger=lambda ep: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, te, tr, _ = env.step(env.action_space.sample())
        done = te or tr
    env.close()
    assert list(tmp_path.glob("*.mp4"))


@pytest.mark.skipif(not HAS_PYGAME, reason="pygame is not installed (pip install pygame)")
def test_human_mode_window(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    env = gym.make("PiezoLegs-v0", render_mode="human", render_speed=1e-2, load=1.0)
    assert env.unwrapped.render_mode == "human"
    env.reset(seed=0)
    shown = []
    window = env.unwrapped._window
    orig = window.show
    monkeypatch.setattr(window, "show", lambda f: (shown.append(f.shape), orig(f)))
    monkeypatch.setattr(window, "fps", 1e4)  # do not wait in the test
    for _ in range(40):  # 1 ms simulated: 3 frames at 10 ms per real second
        env.step(np.zeros(4, np.float32))
    assert env.render() is None
    assert len(shown) == 3 + 1 and shown[0] == (320, 480, 3)
    env.close()
    venv = PiezoLegsVectorEnv(2, render_mode="human")
    venv._window.fps = 1e4
    venv.reset(seed=0)
    venv.step(np.zeros((2, 4)))
    assert venv.render() is None
    venv.close()
    sb3 = make_sb3_vec_env(2, render_mode="human")
    sb3._window.fps = 1e4
    sb3.reset()
    sb3.step(np.zeros((2, 4)))
    assert sb3.render() is None and sb3.render("human") is None
    sb3.close()
    tiled = make_sb3_vec_env(2, render_mode="rgb_array")  # SB3's human view of rgb_array
    tiled.reset()
    assert tiled.render().shape == (640, 480, 3)  # SB3 tiles 2 frames in a 2 x 1 grid
    assert tiled.render("human") is None
    tiled.close()


def test_human_mode_without_pygame(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame raises ImportError
    with pytest.raises(gym.error.DependencyNotInstalled, match="pip install pygame"):
        PiezoLegsEnv(render_mode="human")
    with pytest.raises(gym.error.DependencyNotInstalled, match="pip install pygame"):
        PiezoLegsVectorEnv(2, render_mode="human")
    with pytest.raises(gym.error.DependencyNotInstalled, match="pip install pygame"):
        make_sb3_vec_env(2, render_mode="human")
