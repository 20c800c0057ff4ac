"""The speed-tracking task (PiezoLegsSpeed-v0): reference profile, load steps, speed estimate,
metrics, front-ends."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy import stats

import piezo_env
from piezo_env.env import PiezoLegsEnv
from piezo_env.tasks import TASKS, TrackingTask
from piezo_env.tasks.tracking import TrackingOptions, TrackingState

ID = "PiezoLegsSpeed-v0"
KW = piezo_env.ENV_IDS[ID]["kwargs"]
SHORT = 0.012  # 120 control periods of 100 us


def make(**kw):
    return PiezoLegsEnv(**{**KW, **kw})


def test_registered_with_the_microstep_drive_and_encoder():
    assert TASKS["tracking"] is TrackingTask
    assert KW == {"task": "tracking", "action_mode": "microstep", "microstep_table": "delta",
                  "control_period": 1e-4, "encoder_resolution": 1.22e-9,
                  "episode_duration": 0.1}
    env = gym.make(ID)
    assert gym.spec(ID).reward_threshold is None
    assert env.unwrapped.observation_names == ("speed_error_mm_s", "reference_mm_s",
                                               "speed_estimate_mm_s", "prev_action")
    assert env.unwrapped.core.episode_steps == 1000


@pytest.mark.parametrize("options,field", [
    ({"speed_min": 0.0}, "speed_min"),
    ({"speed_min": 1e-3, "speed_max": 1e-4}, "speed_max"),
    ({"segments": 0}, "segments"),
    ({"segments": 2.5}, "segments"),
    ({"ramp_fraction": 1.5}, "ramp_fraction"),
    ({"ramp_probability": -0.1}, "ramp_probability"),
    ({"load_steps": 21}, "load_steps"),
    ({"estimate_window": 0}, "estimate_window"),
    ({"metric_window": 0.0}, "metric_window"),
    ({"settle_window": -1.0}, "settle_window"),
    ({"error_weight": float("inf")}, "error_weight"),
    ({"observe_window": 1}, "observe_window"),
    ({"error_floor": 0.0}, "error_floor"),
    ({"window_weight": 1e4}, "window_weight"),
])
def test_bad_options_raise_naming_the_field(options, field):
    with pytest.raises(ValueError, match=field):
        gym.make(ID, task_options=options)


def test_waveform_mode_is_rejected():
    with pytest.raises(ValueError, match="waveform"):
        PiezoLegsEnv(task="tracking", action_mode="waveform")


def test_level_draws_follow_the_options():
    """4000 episodes x 4 segments from the defaults. Expected: |v| within [5e-5, 1e-2] m/s
    and log|v| uniform (Kolmogorov-Smirnov p > 1e-3 on this fixed seed); the positive
    fraction and the ramp fraction 1/2 within 4 binomial standard deviations
    (4 x 0.5 / sqrt(16000) = 0.016); load step steps within the middle 80 % of the 1000
    steps [100, 900]; same seed, same draws."""
    task = make().core.task
    rng = np.random.default_rng(0)
    draws = [task.draw(rng) for _ in range(4000)]
    v = np.array([[d[f"level_{k}"] for k in range(4)] for d in draws]).ravel()
    ramps = np.array([[d[f"ramp_{k}"] for k in range(4)] for d in draws]).ravel()
    steps = np.array([d["load_step_0"] for d in draws])
    m = np.abs(v)
    lo, hi = 5e-5, 1e-2
    assert m.min() >= lo and m.max() <= hi
    u = (np.log(m) - math.log(lo)) / (math.log(hi) - math.log(lo))
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    tol = 4 * 0.5 / math.sqrt(v.size)
    assert abs(np.mean(v > 0) - 0.5) < tol and abs(np.mean(ramps) - 0.5) < tol
    assert steps.min() >= 100 and steps.max() <= 900 and np.all(steps == np.round(steps))
    again = task.draw(np.random.default_rng(0))
    assert again == draws[0]


@pytest.mark.parametrize("ramp_probability", [0.0, 1.0, 0.5])
def test_reference_profile_is_what_the_options_say(ramp_probability):
    """3 segments of 40 steps over 120 steps, ramps of ramp_fraction 0.5 x 40 = 20 steps.
    Expected, by hand from the drawn levels: at t = n T in segment k = min(n // 40, 2),
    with j = n - 40 k, the reference is v_{k-1} + (v_k - v_{k-1}) j / 20 while a ramp runs
    (j < 20), else v_k (v_{-1} = 0); to 1e-12 relative (float rounding)."""
    env = make(episode_duration=SHORT, load=0.0,
               task_options={"segments": 3, "ramp_fraction": 0.5,
                             "ramp_probability": ramp_probability, "load_steps": 0})
    obs, _ = env.reset(seed=4)
    sch = env.core.task.schedule(env.core, 0)
    lv, ramps = sch["levels"], sch["ramps"]
    np.testing.assert_allclose(sch["segment_start_s"], [0.0, 4e-3, 8e-3], rtol=1e-12)
    assert sch["ramp_s"] == pytest.approx(2e-3)
    if ramp_probability in (0.0, 1.0):
        assert ramps.tolist() == [bool(ramp_probability)] * 3

    def expected(n):
        k = min(n // 40, 2)  # the last sample, at the episode's end, is in segment 2
        j = n - 40 * k
        prev = lv[k - 1] if k > 0 else 0.0
        return prev + (lv[k] - prev) * j / 20 if ramps[k] and j < 20 else lv[k]

    assert obs[1] == pytest.approx(expected(0) * 1e3, rel=1e-6)  # float32 observation
    for n in range(1, 121):
        _, _, _, tr, info = env.step(np.zeros(1, np.float32))
        assert info["reference_mps"] == pytest.approx(expected(n), rel=1e-12, abs=1e-18)
        assert info["time_s"] == pytest.approx(n * 1e-4)
    assert tr


def test_load_steps_change_the_load_at_the_drawn_time():
    """Two load steps: core.cond.load is the reset load up to the first drawn step time
    and each new drawn load from its step time on (set after the physics of the step that
    ends there, so the next step runs under it), exactly."""
    env = make(episode_duration=SHORT, task_options={"load_steps": 2})
    _, info = env.reset(seed=9)
    core = env.core
    sch = core.task.schedule(core, 0)
    (t1, t2), (l1, l2) = sch["load_step_s"], sch["load_to_n"]
    assert 0.1 * SHORT - 1e-12 <= t1 <= t2 <= 0.9 * SHORT + 1e-12
    loads = [info["load_n"]]
    for _ in range(120):
        _, _, _, _, info = env.step(np.zeros(1, np.float32))
        assert info["load_n"] == core.cond.load[0]
        loads.append(core.cond.load[0])
    n1, n2 = round(t1 / 1e-4), round(t2 / 1e-4)
    assert loads[:n1] == [loads[0]] * n1
    assert loads[n1:n2] == [l1] * (n2 - n1) or n1 == n2
    assert loads[n2:] == [l2] * (121 - n2)
    assert core.cond.mass[0] == pytest.approx(
        core.config.motor_params.rod_mass + l2 / 9.80665, rel=1e-9)


def test_speed_estimate_is_a_window_difference_of_the_encoder():
    """Estimate after step n = (x_n - x_{n-w}) / (w T) over the encoder readings x (x = the
    reset reading before step 0), w = estimate_window = 4; to 1e-12 relative."""
    env = make(episode_duration=SHORT, load=0.0, task_options={"estimate_window": 4})
    env.reset(seed=0)
    core = env.core
    xs = [core.x_meas[0]]
    rng = np.random.default_rng(3)
    for n in range(1, 30):
        obs, _, _, _, info = env.step(rng.uniform(0.3, 1.0, 1).astype(np.float32))
        xs.append(core.x_meas[0])
        want = (xs[n] - xs[max(n - 4, 0)]) / (4 * 1e-4)
        assert info["speed_estimate_mps"] == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert info["speed_error_mps"] == info["reference_mps"] - info["speed_estimate_mps"]
        np.testing.assert_allclose(obs[:3], np.array([info["speed_error_mps"],
                                                      info["reference_mps"], want]) * 1e3,
                                   rtol=1e-6, atol=1e-9)


def test_observed_window_is_the_estimate_s_period_speeds():
    """observe_window: the entries after prev_action are (x_j - x_{j-1}) / T for the last
    w - 1 periods, oldest first (x = the reset reading before step 0), w = 4; so the
    estimate is their sum plus the period leaving next, over w. To 1e-6 relative (float32
    observations)."""
    env = make(episode_duration=SHORT, load=0.0,
               task_options={"estimate_window": 4, "observe_window": True})
    names = env.observation_names
    assert names[:4] == ("speed_error_mm_s", "reference_mm_s", "speed_estimate_mm_s",
                         "prev_action")
    assert names[4:] == tuple(f"window_speed_mm_s_{j}" for j in range(3))
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[4:], 0.0)  # at rest since before the reset
    core = env.core
    xs = [core.x_meas[0]]
    rng = np.random.default_rng(5)
    for n in range(1, 20):
        obs, *_ = env.step(rng.uniform(0.3, 1.0, 1).astype(np.float32))
        xs.append(core.x_meas[0])
        x = [xs[max(j, 0)] for j in range(n - 3, n + 1)]  # x_{n-3} .. x_n
        want = np.diff(x) / 1e-4 * 1e3
        np.testing.assert_allclose(obs[4:], want, rtol=1e-6, atol=1e-6)
    assert env.observation_space.shape == (7,)


def test_reward_parts():
    """reward = the sum of its parts exactly; reward_error = -ln(1 + |r - v| / (|r| +
    speed_min)) by hand; energy_weight per mJ."""
    env = make(episode_duration=SHORT, energy_weight=2.0)
    env.reset(seed=1)
    energy = 0.0
    for _ in range(20):
        _, r, _, _, info = env.step(np.array([0.7], np.float32))
        assert r == info["reward_error"] + info["reward_energy"] + info["reward_clip"]
        ref, est = info["reference_mps"], info["speed_estimate_mps"]
        assert info["reward_error"] == pytest.approx(
            -math.log1p(abs(ref - est) / (abs(ref) + 5e-5)), rel=1e-12)
        de, energy = info["electrical_energy_j"] - energy, info["electrical_energy_j"]
        assert info["reward_energy"] == pytest.approx(-2.0 * de * 1e3, rel=1e-9)
        assert set(TrackingTask.step_info_keys) <= set(info)


def test_error_floor_sets_the_reward_s_relative_error():
    """error_floor F: reward_error = -ln(1 + |r - v| / (|r| + F)), to 1e-12 relative."""
    env = make(episode_duration=SHORT, task_options={"error_floor": 1e-2})
    env.reset(seed=1)
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0.7], np.float32))
        ref, est = info["reference_mps"], info["speed_estimate_mps"]
        assert info["reward_error"] == pytest.approx(
            -math.log1p(abs(ref - est) / (abs(ref) + 1e-2)), rel=1e-12)


def test_window_weight_weighs_the_metric_windows():
    """window_weight W: reward_error is (1 + W) x the plain env's inside the metric window
    after a change (c < n <= c + round(metric_window / T), c every segment start and load
    step, by hand from the drawn schedule) and equal to it outside, on the same seed and
    actions (to 1e-12 relative); both cases occur."""
    opts = {"segments": 4, "metric_window": 1e-3, "load_steps": 1}
    plain = make(episode_duration=SHORT, task_options=opts)
    heavy = make(episode_duration=SHORT, task_options={**opts, "window_weight": 3.0})
    plain.reset(seed=4)
    heavy.reset(seed=4)
    st = heavy.unwrapped.core.task.state(heavy.unwrapped.core)
    changes = st.change_steps()[0]
    seen = set()
    for n in range(1, 100):
        a = np.array([0.6 if n < 50 else -0.4], np.float32)
        _, _, _, _, ip = plain.step(a)
        _, _, _, _, ih = heavy.step(a)
        inside = bool(np.any((n > changes) & (n <= changes + 10)))
        seen.add(inside)
        assert ih["reward_error"] == pytest.approx((4.0 if inside else 1.0)
                                                   * ip["reward_error"], rel=1e-12)
    assert seen == {True, False}
    with pytest.raises(ValueError, match="window_weight"):
        make(task_options={"window_weight": -1.0})


# --- the metrics against closed forms, on a made-up schedule and speed trajectory ---
def test_metrics_of_a_made_up_trajectory():
    """40 steps, 2 segments (starts 0 and 20) entered by steps, one load step at step 30,
    metric window 5 steps, settle window 3 steps. Changes at 0, 20, 30; by hand:
    * RMS error after a change c over samples c < n <= c + 5; reported: their mean;
    * ripple: the constant stretches start at 0, 20 and 30 (the load step); samples with
      n - start >= 3, i.e. [3, 19], [23, 29], [33, 40]; pooled std = sqrt(sum of squared
      deviations from each stretch's mean / number of samples).
    Compared to 1e-12 relative."""
    o = TrackingOptions(segments=2, ramp_fraction=0.0, load_steps=1, metric_window=5e-4,
                        settle_window=3e-4)
    st = TrackingState(1, o, 40, 1e-4)
    st.reset(np.array([0]), {"level_0": 1e-3, "ramp_0": 0.0, "level_1": -2e-3,
                             "ramp_1": 0.0, "load_step_0": 30.0, "load_to_0": 5.0},
             np.array([0.0]))
    n = np.arange(1, 41)
    ref = np.where(n < 20, 1e-3, -2e-3)
    rng = np.random.default_rng(0)
    est = ref + rng.normal(0.0, 1e-4, n.size) + np.where(n >= 30, 3e-4, 0.0)
    for k in range(n.size):
        st.update_metrics(n[k:k + 1], ref[k:k + 1], est[k:k + 1])
        if k == 0:
            assert st.ripple[0] == math.inf  # before any settled sample
    e = ref - est
    rms = [math.sqrt(np.mean(e[(n > c) & (n <= c + 5)] ** 2)) for c in (0, 20, 30)]
    assert st.rms_after_change[0] == pytest.approx(np.mean(rms), rel=1e-12)
    ss, cnt = 0.0, 0
    for a, b in ((3, 19), (23, 29), (33, 40)):
        x = est[(n >= a) & (n <= b)]
        ss += np.sum((x - x.mean()) ** 2)
        cnt += x.size
    assert st.ripple[0] == pytest.approx(math.sqrt(ss / cnt), rel=1e-12)


def test_ripple_skips_ramps():
    """A ramp segment: the samples while the ramp runs are not constant-reference samples.
    One segment of 20 steps entered by a 10-step ramp, settle window 0: the ripple is the
    std of the estimate over the samples n in [10, 20]."""
    o = TrackingOptions(segments=1, ramp_fraction=0.5, load_steps=0, settle_window=0.0)
    st = TrackingState(1, o, 20, 1e-4)
    st.reset(np.array([0]), {"level_0": 1e-3, "ramp_0": 1.0}, np.array([0.0]))
    est = np.random.default_rng(1).normal(0.0, 1.0, 21)
    for k in range(1, 21):
        st.update_metrics(np.array([k]), np.array([0.0]), est[k:k + 1])
    assert st.ripple[0] == pytest.approx(np.std(est[10:21]), rel=1e-12)


# --- front-ends ---
def test_check_env():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID).unwrapped, skip_render_check=True)


def test_single_vector_and_sb3_give_the_same_trajectories():
    """Sub-env i of the native vector env and of the SB3 VecEnv (seed s) follow the single
    env seeded s + i, through a load step: observations, rewards, flags and metrics bit
    for bit."""
    from piezo_env.sb3 import make_sb3_vec_env

    kw = {**KW, "episode_duration": 3e-3}
    steps = 30
    acts = np.random.default_rng(2).uniform(-1, 1, (steps, 2, 1)).astype(np.float32)
    keys = ("reference_mps", "speed_estimate_mps", "rms_error_after_change_mps", "load_n")
    single = []
    for i in range(2):
        env = PiezoLegsEnv(**kw)
        obs, _ = env.reset(seed=5 + i)
        rows = [obs]
        for a in acts[:, i]:
            obs, r, te, tr, info = env.step(a)
            rows.append(np.concatenate([obs, [r, te, tr], [info[k] for k in keys]]))
        single.append(rows)
    vec = gym.make_vec(ID, num_envs=2, episode_duration=3e-3)
    obs, _ = vec.reset(seed=5)
    sb = make_sb3_vec_env(2, seed=5, **kw)
    np.testing.assert_array_equal(sb.reset(), obs)
    for i in range(2):
        np.testing.assert_array_equal(obs[i], single[i][0])
    for k in range(steps):
        obs, r, te, tr, info = vec.step(acts[k])
        sb.step_async(acts[k])
        sobs, sr, _, sinfos = sb.step_wait()
        for i in range(2):
            row = np.concatenate([obs[i], [r[i], te[i], tr[i]], [info[q][i] for q in keys]])
            np.testing.assert_array_equal(row, single[i][k + 1])
            assert np.float32(r[i]) == sr[i]
            assert [sinfos[i][q] for q in keys] == [info[q][i] for q in keys]
    assert tr.all()
    assert len({row[-1] for row in single[0][1:]}) == 2  # the load stepped once


def test_pickle_keeps_the_episode():
    env = make(episode_duration=SHORT)
    env.reset(seed=3)
    for _ in range(15):
        env.step(np.array([0.9], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        a = np.array([-0.4], np.float32)
        o1, r1, _, _, i1 = env.step(a)
        o2, r2, _, _, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1["reference_mps"] == i2["reference_mps"]
        assert i1["velocity_ripple_mps"] == i2["velocity_ripple_mps"]
