"""The position task (PiezoLegsPosition-v0): target draws, move metrics, reward, front-ends."""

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
from piezo_env.tasks import TASKS, PositionTask
from piezo_env.tasks.position import MoveMetrics, PositionOptions, draw_target

ID = "PiezoLegsPosition-v0"
SHORT = 3e-3  # 30 control periods of 100 us: enough for the front-end comparisons


def test_registered_with_the_microstep_drive_and_encoder():
    assert TASKS["position"] is PositionTask
    kw = piezo_env.ENV_IDS[ID]["kwargs"]
    assert kw == {"task": "position", "action_mode": "microstep", "microstep_table": "delta",
                  "control_period": 1e-4, "encoder_resolution": 1.22e-9,
                  "episode_duration": 0.08}
    spec = gym.spec(ID)
    assert spec.max_episode_steps is None and spec.reward_threshold is None
    env = gym.make(ID)
    assert env.action_space.shape == (1,)
    assert env.unwrapped.observation_names == ("position_error_um", "velocity_mm_s",
                                               "prev_action")
    assert env.unwrapped.core.episode_steps == 800
    with_load = gym.make(ID, observe_load=True)
    assert with_load.unwrapped.observation_names[-1] == "load_n"


def test_target_draw_is_log_uniform_with_both_signs():
    """20000 draws from the default bounds [1e-6, 2e-4] m. Expected: every |d| within the
    bounds; log|d| uniform on [ln 1e-6, ln 2e-4] (Kolmogorov-Smirnov p > 1e-3: a false
    alarm once in a thousand seeds, and this seed is fixed); the positive fraction 1/2
    within 4 binomial standard deviations (4 x 0.5 / sqrt(20000) = 0.014)."""
    lo, hi = 1e-6, 2e-4
    rng = np.random.default_rng(0)
    d = np.array([draw_target(rng, lo, hi) for _ in range(20000)])
    m = np.abs(d)
    assert m.min() >= lo and m.max() <= hi
    u = (np.log(m) - math.log(lo)) / (math.log(hi) - math.log(lo))
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    assert abs(np.mean(d > 0) - 0.5) < 4 * 0.5 / math.sqrt(d.size)
    # reproducible: the same generator state gives the same draws
    rng2 = np.random.default_rng(0)
    assert [draw_target(rng2, lo, hi) for _ in range(5)] == d[:5].tolist()


def test_env_draws_are_reproducible_with_the_seed():
    env = gym.make(ID)
    t1 = env.reset(seed=11)[1]["target_m"]
    t2 = env.reset(seed=11)[1]["target_m"]
    t3 = env.reset(seed=12)[1]["target_m"]
    assert t1 == t2 != t3
    assert 1e-6 <= abs(t1) <= 2e-4
    obs, _ = env.reset(seed=11)
    assert obs[0] == pytest.approx(t1 * 1e6, rel=1e-6)  # error = target - reading (0)


def test_fixed_target_and_load_for_evaluation():
    env = gym.make(ID, task_options={"target": -5e-5}, episode_duration=SHORT)
    for seed in range(3):
        _, info = env.reset(seed=seed, options={"load": 4.0})
        assert info["target_m"] == -5e-5 and info["load_n"] == 4.0


@pytest.mark.parametrize("options,field", [
    ({"target_min": 0.0}, "target_min"),
    ({"target_min": 1e-5, "target_max": 1e-6}, "target_max"),
    ({"tolerance": -1e-9}, "tolerance"),
    ({"tolerance": float("nan")}, "tolerance"),
    ({"target": 2.0}, "target"),
    ({"target": True}, "target"),
    ({"error_weight": -1.0}, "error_weight"),
    ({"tolerance_bonus": "1"}, "tolerance_bonus"),
    ({"observe_log_error": 1}, "observe_log_error"),
    ({"observe_log_velocity": "yes"}, "observe_log_velocity"),
    ({"progress_weight": -1.0}, "progress_weight"),
    ({"progress_weight": float("inf")}, "progress_weight"),
    ({"error_clip": 0.0}, "error_clip"),
    ({"error_clip": 2.0}, "error_clip"),
    ({"no_such": 1}, "no_such"),
])
def test_bad_options_raise_naming_the_field(options, field):
    with pytest.raises(ValueError, match=field):
        gym.make(ID, task_options=options)


def test_targets_beyond_the_travel_are_rejected():
    with pytest.raises(ValueError, match="travel"):
        gym.make(ID, travel=1e-4)  # target_max 2e-4 m
    with pytest.raises(ValueError, match="travel"):
        gym.make(ID, task_options={"target": -0.02})


def test_options_dataclass_documents_its_defaults():
    o = PositionOptions()
    assert (o.target_min, o.target_max, o.tolerance, o.target) == (1e-6, 2e-4, 1e-8, None)


# --- the metrics against closed forms, on made-up error trajectories ---
TOL = 1e-8
T = 1e-4
#            0      1      2     3     4      5     6     7     8      9
ERRORS = [5e-7, -3e-8, 2e-8, 5e-9, -4e-9, 3e-9, 2e-8, 6e-9, -2e-9, 1e-9]


def feed(target, errors, energy=0.0):
    m = MoveMetrics(1, TOL)
    m.reset(np.array([0]), [target])
    out = []
    for k, e in enumerate(errors):
        m.update(np.array([(k + 1) * T]), np.array([e]), energy)
        out.append((m.settle_time[0], m.overshoot[0], m.final_error[0], m.hold_rms[0],
                    m.energy[0]))
    return out


def test_metrics_of_a_made_up_move():
    """Positive target; the error enters the band at sample 3, leaves at 6, re-enters at 7
    and stays. By hand: settle time = t_7 = 8 T; hold RMS = sqrt((6^2 + 2^2 + 1^2)/3) nm;
    overshoot = the largest -e (x past the target) = 3e-8 m; final error |e_9| = 1e-9 m;
    energy 10 x 2e-3 J. Compared to 1e-12 relative (float rounding only)."""
    out = feed(1e-6, ERRORS, 2e-3)
    settle, over, final, hold, energy = out[-1]
    assert settle == pytest.approx(8 * T, rel=1e-12)
    assert hold == pytest.approx(math.sqrt((36 + 4 + 1) / 3) * 1e-9, rel=1e-12)
    assert over == pytest.approx(3e-8, rel=1e-12)
    assert final == 1e-9
    assert energy == pytest.approx(20e-3, rel=1e-12)
    # values so far: settled from sample 3 up to 5, then not settled at 6
    assert out[5][0] == pytest.approx(4 * T, rel=1e-12)
    assert out[5][3] == pytest.approx(math.sqrt((25 + 16 + 9) / 3) * 1e-9, rel=1e-12)
    assert out[6][0] == math.inf and out[6][3] == math.inf
    assert out[0][1] == 0.0 and out[0][0] == math.inf  # short of the target: no overshoot


def test_overshoot_follows_the_move_direction():
    """Negative target: past the target means x < target, i.e. e > 0. By hand from ERRORS:
    the largest positive e is 5e-7 m (sample 0); the settle time and hold RMS do not
    depend on the sign. A zero target counts any excursion: max |e| = 5e-7 m."""
    settle, over, _, hold, _ = feed(-1e-6, ERRORS)[-1]
    assert over == pytest.approx(5e-7, rel=1e-12)
    assert settle == pytest.approx(8 * T, rel=1e-12)
    assert hold == pytest.approx(math.sqrt(41 / 3) * 1e-9, rel=1e-12)
    assert feed(0.0, ERRORS)[-1][1] == pytest.approx(5e-7, rel=1e-12)


def test_never_settled_and_settled_at_the_end():
    out = feed(1e-6, [5e-7, 2e-7, 1e-7])
    assert out[-1][0] == math.inf and out[-1][3] == math.inf
    out = feed(1e-6, [5e-7, 2e-7, 1e-9])
    assert out[-1][0] == pytest.approx(3 * T) and out[-1][3] == pytest.approx(1e-9)


# --- the env ---
def test_reward_parts_and_metrics_in_the_info():
    """reward = the sum of its parts exactly; reward_error = -log10(1 + |e| / tol) with e
    the info's error (the rod's true displacement: error_m = target - rod_x to 1e-15 m);
    the bonus only inside the tolerance; energy_weight per mJ of the cumulative energy's
    increment."""
    env = gym.make(ID, energy_weight=0.5, load=1.0, task_options={"target": 3e-6})
    env.reset(seed=0)
    core = env.unwrapped.core
    rng = np.random.default_rng(1)
    energy = 0.0
    for _ in range(40):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        parts = (info["reward_error"], info["reward_bonus"], info["reward_energy"],
                 info["reward_clip"])
        assert r == sum(parts)
        assert info["error_m"] == pytest.approx(3e-6 - core.state.rod_x[0], abs=1e-15)
        assert info["reward_error"] == pytest.approx(
            -math.log10(1.0 + abs(info["error_m"]) / 1e-8), rel=1e-12)
        assert info["reward_bonus"] == (1.0 if abs(info["error_m"]) <= 1e-8 else 0.0)
        de = info["electrical_energy_j"] - energy
        energy = info["electrical_energy_j"]
        assert info["reward_energy"] == pytest.approx(-0.5 * de * 1e3, rel=1e-9, abs=1e-15)
        assert info["target_m"] == 3e-6 and info["load_n"] == 1.0
        assert set(PositionTask.step_info_keys) <= set(info)


def test_observation_is_error_velocity_and_previous_action():
    """Observation = ((target - encoder reading) [um], reading difference / period [mm/s],
    previous action), from the core's encoder reading (1.22 nm counts), to float32."""
    env = gym.make(ID, load=0.0, task_options={"target": 1e-5})
    env.reset(seed=0)
    core = env.unwrapped.core
    prev = core.x_meas[0]
    for a in (0.8, 0.8, -0.5):
        obs, *_ = env.step(np.array([a], np.float32))
        x = core.x_meas[0]
        assert x == core.counts[0] * 1.22e-9
        np.testing.assert_allclose(obs, [(1e-5 - x) * 1e6, (x - prev) / 1e-4 * 1e3, a],
                                   rtol=1e-6)
        prev = x


def test_progress_term_telescopes():
    """reward_progress = w (|e| one step before - |e| now) (closed form from the info's
    errors, 1e-9 relative) and sums over an episode to w (|d| - |e_end|) (telescoping, to
    1e-9 of w |d|); with the default weight 0 it is exactly 0 and the reward unchanged."""
    w, d = 1e6, 3e-6
    env = gym.make(ID, load=1.0, task_options={"target": d, "progress_weight": w})
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    prev, total = d, 0.0
    for _ in range(60):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        e = info["error_m"]
        assert info["reward_progress"] == pytest.approx(w * (abs(prev) - abs(e)), rel=1e-9,
                                                        abs=1e-12)
        assert r == pytest.approx(info["reward_error"] + info["reward_bonus"]
                                  + info["reward_progress"] + info["reward_energy"]
                                  + info["reward_clip"], rel=1e-12, abs=1e-12)
        prev, total = e, total + info["reward_progress"]
    assert total == pytest.approx(w * (d - abs(prev)), abs=1e-9 * w * d)
    plain = gym.make(ID, load=1.0, task_options={"target": d})
    plain.reset(seed=0)
    _, _, _, _, info = plain.step(np.array([0.5], np.float32))
    assert info["reward_progress"] == 0.0


def test_log_error_observation():
    """observe_log_error adds sign(e) log10(1 + |e| / tolerance) after the linear error
    (closed form on the encoder reading); 10 nm of error reads log10(2) at the default
    tolerance, and the observation space gets the matching entry and bound."""
    env = gym.make(ID, load=0.0, task_options={"target": 1e-5, "observe_log_error": True})
    assert env.observation_space.shape == (4,)
    assert env.observation_space.high[1] == pytest.approx(math.log10(1 + 1 / 1e-8))
    obs, _ = env.reset(seed=0)
    core = env.unwrapped.core
    for a in (0.0, 0.9, -0.7):
        if a:
            obs, *_ = env.step(np.array([a], np.float32))
        e = 1e-5 - core.x_meas[0]
        np.testing.assert_allclose(obs[:2], [e * 1e6, math.copysign(
            math.log10(1 + abs(e) / 1e-8), e)], rtol=1e-6)
    assert PositionTask.Options(observe_log_error=True) is not None
    k = env.unwrapped.core
    k.task.state(k).target[:] = k.x_meas + 1e-8
    from piezo_env.tasks.position import _log_error

    assert _log_error(k)[0] == pytest.approx(math.log10(2.0))


def test_log_velocity_observation():
    """observe_log_velocity adds sign(v) log10(1 + |v| / 1e-5 m/s) right after the linear
    velocity (closed form on the encoder's velocity estimate, rtol 1e-6, float32), with the
    velocity bound's log as its bound; one count of 1.22 nm per 100 us period reads
    log10(1 + 1.22) = 0.346, and the PMD loop still finds its entries by name."""
    from piezo_env.tasks.position import LOG_VELOCITY_SCALE, _log_velocity

    opts = {"target": 1e-5, "observe_log_error": True, "observe_log_velocity": True}
    env = gym.make(ID, load=2.0, task_options=opts)
    core = env.unwrapped.core
    names = core.task.observation_names
    assert names[:5] == ("position_error_um", "log_error", "velocity_mm_s", "log_velocity",
                         "prev_action")
    assert env.observation_space.high[3] == pytest.approx(
        math.log10(1 + 1e5 * 1e-3 / LOG_VELOCITY_SCALE))
    env.reset(seed=0)
    for a in (0.9, 0.9, -0.7, 0.0):
        obs, *_ = env.step(np.array([a], np.float32))
        v = core.v_meas[0]
        assert obs[2] == pytest.approx(v * 1e3, rel=1e-6)
        assert obs[3] == pytest.approx(math.copysign(math.log10(1 + abs(v) / 1e-5), v),
                                       rel=1e-6, abs=1e-7)
    core.v_meas[:] = -1.22e-9 / 1e-4
    assert _log_velocity(core)[0] == pytest.approx(-math.log10(2.22))
    from agents.closedloop.pmd import PMDController

    pmd = PMDController.from_env(env)
    assert pmd.observation_names[pmd._index["velocity"]] == "velocity_mm_s"


def test_error_clip_saturates_the_observed_error_only():
    """error_clip saturates the linear error entry at +/- the clip (in um) and sets its
    bounds; the log-scaled error, the reward and the metrics keep the true error. 50 um
    from the target with a 20 um clip: the entry reads 20, the log error
    log10(1 + 50 um / 10 nm)."""
    opts = {"target": 5e-5, "observe_log_error": True}
    clipped = gym.make(ID, load=0.0, task_options={**opts, "error_clip": 2e-5})
    plain = gym.make(ID, load=0.0, task_options=opts)
    assert clipped.observation_space.high[0] == pytest.approx(20.0)
    assert clipped.observation_space.low[0] == pytest.approx(-20.0)
    oc, _ = clipped.reset(seed=0)
    op, _ = plain.reset(seed=0)
    assert oc[0] == pytest.approx(20.0)
    assert op[0] == pytest.approx(50.0, rel=1e-3)
    assert oc[1] == op[1] == pytest.approx(math.log10(1 + 5e-5 / 1e-8), rel=1e-4)
    a = np.array([0.9], np.float32)
    _, rc, *_, ic = clipped.step(a)
    _, rp, *_, ip = plain.step(a)
    assert rc == rp and ic["error_m"] == ip["error_m"]
    far = gym.make(ID, load=0.0, task_options={"target": -5e-5, "error_clip": 2e-5})
    assert far.reset(seed=0)[0][0] == pytest.approx(-20.0)


def test_phase_observation():
    """observe_phase=True appends (cos, sin) of the table phase; after n steps at a constant
    action a the table has advanced by sign(a) |a|^3 x max_rate x T x n microsteps (the
    action map's closed form), of which the phase is the part within one 8192-microstep
    full step. The field needs the microstep action mode."""
    env = gym.make(ID, load=0.0, observe_phase=True)
    names = env.unwrapped.observation_names
    assert names[-2:] == ("table_phase_cos", "table_phase_sin")
    assert env.observation_space.shape == (5,)
    np.testing.assert_array_equal(env.observation_space.low[-2:], [-1.0, -1.0])
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[-2:], [1.0, 0.0])  # the table starts at phase 0
    core = env.unwrapped.core
    max_rate = core.player.max_rate
    for a, n in ((0.7, 13), (-0.9, 29)):
        p0 = float(core.table_position[0])
        for _ in range(n):
            obs, *_ = env.step(np.array([a], np.float32))
        rate = math.copysign(abs(float(np.float32(a))) ** 3, a) * max_rate
        p = p0 + rate * 1e-4 * n
        assert float(core.table_position[0]) == pytest.approx(p, rel=1e-9)
        angle = 2 * math.pi * (p % 8192) / 8192
        np.testing.assert_allclose(obs[-2:], [math.cos(angle), math.sin(angle)], atol=1e-6)
    for bad in ({"action_mode": "waveform"}, {"action_mode": "channels"}):
        with pytest.raises(ValueError, match="observe_phase"):
            gym.make(ID, observe_phase=True, **bad)
    with pytest.raises(ValueError, match="observe_phase"):
        gym.make(ID, observe_phase="yes")
    # the driver's state, not the task's: the tracking task observes it the same way
    track = gym.make("PiezoLegsSpeed-v0", observe_phase=True)
    assert track.unwrapped.observation_names[-2:] == ("table_phase_cos", "table_phase_sin")


def test_settle_time_starts_the_episode_from_the_loaded_equilibrium():
    """settle_time holds the motor at rest for whole control periods before the episode:
    the result is the state that n steps of the action of rest reach from a plain reset
    (the core's own step path as the reference, to rounding), with the rod's position
    counted from there. Without it the weight sags the rod to an elastic equilibrium,
    linear in the load (sag(6 N) = 3 sag(2 N) to 1e-6 once the transient has died out);
    with 10 ms of it the rod then
    stays within 1 nm over an 80 ms episode at every load up to 6 N (the holding
    requirement)."""
    from piezo_env.config import PiezoLegsConfig
    from piezo_env.core import PiezoLegsCore

    loads = [0.0, 2.0, 4.0, 6.0]
    n = 100  # 10 ms of 100 us periods
    kw = piezo_env.ENV_IDS[ID]["kwargs"]
    plain = PiezoLegsCore(PiezoLegsConfig(**{**kw, "settle_time": 0.0}), 4)
    held = PiezoLegsCore(PiezoLegsConfig(**{**kw, "settle_time": n * 1e-4}), 4)
    for core in (plain, held):
        for i, load in enumerate(loads):
            core.reset([i], {"load": load})
    rest = np.zeros((4, 1))
    for _ in range(n):
        plain.step(rest)
    a, b = plain.state, held.state
    np.testing.assert_allclose(b.legs, a.legs, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(b.rod_v, a.rod_v, rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(b.rod_x, 0.0)
    np.testing.assert_array_equal(held.t, 0.0)
    np.testing.assert_array_equal(held.u, plain.u)
    for _ in range(n):  # the static equilibrium: the transient has died out by 20 ms
        plain.step(rest)
    sag = plain.state.rod_x
    assert abs(sag[0]) < 1e-15 and sag[3] < -3e-6  # none unloaded, micrometres under 6 N
    assert sag[3] == pytest.approx(3 * sag[1], rel=1e-6)
    assert sag[2] == pytest.approx(2 * sag[1], rel=1e-6)
    for _ in range(800):
        _, _, _, _, info = held.step(rest)
    assert np.abs(held.state.rod_x).max() < 1e-9
    assert np.all(info["electrical_energy_j"] < 1e-12)  # a powered hold draws no current


def test_under_load_the_rod_follows_within_a_step_and_slips_at_handovers():
    """From a held start, a tenth of a step played slowly (a = 0.1 for 40 ms, no handover)
    moves the rod by the same distance at 6 N as unloaded (the leg tips carry it; within
    2 %); several steps at a moderate rate (a = 0.4: 6.4 steps) lift the unloaded rod by
    some 20 um but let 6 N slide down (docs/closedloop.md, "Position under load")."""
    from piezo_env.config import PiezoLegsConfig
    from piezo_env.core import PiezoLegsCore

    kw = piezo_env.ENV_IDS[ID]["kwargs"]
    core = PiezoLegsCore(PiezoLegsConfig(**{**kw, "settle_time": 0.01}), 4)
    for i, load in enumerate((0.0, 6.0, 0.0, 6.0)):
        core.reset([i], {"load": load})
    a = np.array([[0.1], [0.1], [0.4], [0.4]])
    for _ in range(400):
        core.step(a)
    x = core.state.rod_x
    assert x[0] > 4e-7 and x[1] == pytest.approx(x[0], rel=0.02)
    assert x[2] > 1.5e-5 and x[3] < 0.0


def test_settle_time_in_the_channels_mode_holds_at_zero_volts():
    """In the channels mode the action of rest is 0 V: after 5 ms of settling under 4 N
    the rod position counts from 0 and the rod is at rest (stiction), where a plain reset
    lets the weight sag it by micrometres over the first steps."""
    held = gym.make("PiezoLegs-v0", load=4.0, settle_time=5e-3)
    plain = gym.make("PiezoLegs-v0", load=4.0)
    for env in (held, plain):
        env.reset(seed=0)
    assert held.unwrapped.core.state.rod_x[0] == 0.0
    assert abs(held.unwrapped.core.state.rod_v[0]) < 1e-5  # m/s, from -1e-3 mid-sag
    rest = held.unwrapped.core._action_of_rest().astype(np.float32)
    for _ in range(40):  # 1 ms of 25 us periods
        held.step(rest)
        plain.step(rest)
    assert abs(held.unwrapped.core.state.rod_x[0]) < 1e-9
    assert plain.unwrapped.core.state.rod_x[0] < -1e-7


@pytest.mark.parametrize("kw,field", [
    ({"settle_time": -1e-3}, "settle_time"),
    ({"settle_time": 2.0}, "settle_time"),
    ({"settle_time": 1e-3, "action_mode": "waveform"}, "settle_time"),
])
def test_bad_settle_time_raises_naming_it(kw, field):
    with pytest.raises(ValueError, match=field):
        gym.make(ID, **kw)


def test_zero_action_holds_the_table_still():
    """Action 0 commands microstep rate 0: the table position stays 0 and the driver
    outputs stay at the table's voltages there (0, 0, 12, 12 V on the Delta at phase 0),
    step after step. Unloaded the rod then stays put to within one encoder count."""
    env = gym.make(ID, load=0.0, episode_duration=SHORT)
    env.reset(seed=0)
    core = env.unwrapped.core
    for _ in range(20):
        env.step(np.zeros(1, np.float32))
        assert core.rate[0] == 0.0 and core.table_position[0] == 0.0
        np.testing.assert_array_equal(core.u[0], [0.0, 0.0, 12.0, 12.0])
    assert abs(core.state.rod_x[0]) < 1.22e-9 and core.counts[0] == 0


def test_hold_action_holds_the_rate_at_zero():
    """hold_action=True adds a second action entry: > 0 holds (rate 0) whatever the first
    entry commands, so the step is bit for bit the plain env's step at action 0; <= 0 plays
    the first entry as the plain env does. The reference is the plain (one-entry) env on
    the same seed and load, step by step."""
    kw = {"load_range": (4.0, 4.0), "observe_load": True, "episode_duration": 8e-3}
    held = gym.make(ID, hold_action=True, **kw)
    plain = gym.make(ID, **kw)
    assert held.action_space.shape == (2,)
    # the previous action is observed whole: one entry more
    assert held.observation_space.shape[0] == plain.observation_space.shape[0] + 1
    held.reset(seed=3)
    plain.reset(seed=3)
    hc, pc = held.unwrapped.core, plain.unwrapped.core
    for k in range(60):
        a0 = 0.8 if k < 30 else -0.6
        hold = 1.0 if k % 7 in (3, 4) else -0.5
        held.step(np.array([a0, hold], np.float32))
        plain.step(np.array([0.0 if hold > 0 else a0], np.float32))
        assert hc.state.rod_x[0] == pc.state.rod_x[0]
        assert hc.table_position[0] == pc.table_position[0]
        if hold > 0:
            assert hc.rate[0] == 0.0
    for bad in ({"action_mode": "waveform"}, {"action_mode": "channels"}):
        with pytest.raises(ValueError, match="hold_action"):
            gym.make(ID, hold_action=True, **bad)
    with pytest.raises(ValueError, match="hold_action"):
        gym.make(ID, hold_action=1)


def test_pmd_loop_drives_a_hold_action_env_unheld():
    """The PMD loop bound to a hold_action env appends a hold entry of -1 (not held) to
    every action: its moves are bit for bit those it makes in the plain env."""
    from agents.closedloop import PMDController
    from agents.closedloop.tuning import load_gains

    kw = {"load_range": (2.0, 2.0), "observe_load": True, "episode_duration": SHORT}
    runs = []
    for hold in (False, True):
        env = gym.make(ID, hold_action=hold, **kw)
        ctl = PMDController(load_gains("position")).bind(env)
        obs, _ = env.reset(seed=5)
        xs = []
        for _ in range(40):
            a = ctl.act(obs[None].astype(float))
            assert a.shape == (1, 2 if hold else 1)
            if hold:
                assert a[0, 1] == -1.0
            obs, *_ = env.step(a[0].astype(np.float32))
            xs.append(env.unwrapped.core.state.rod_x[0])
        runs.append(xs)
    assert runs[0] == runs[1]


def test_check_env():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID).unwrapped, skip_render_check=True)


def trajectory_single(seed, actions, **kw):
    env = PiezoLegsEnv(**{**piezo_env.ENV_IDS[ID]["kwargs"], **kw})
    obs, info = env.reset(seed=seed)
    rows = [np.concatenate([obs, [info["target_m"]]])]
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        rows.append(np.concatenate([obs, [r, te, tr, info["overshoot_m"],
                                          info["electrical_energy_j"]]]))
        if te or tr:
            break
    return rows


def test_single_vector_and_sb3_give_the_same_trajectories():
    """Sub-env i of the native vector env and of the SB3 VecEnv (seed s) follow the single
    env seeded s + i: observations, rewards, flags and metrics bit for bit (one core under
    every front-end); the cumulative energy to 1e-12 relative (summation order)."""
    from piezo_env.sb3 import make_sb3_vec_env

    steps = round(SHORT / 1e-4)
    acts = np.random.default_rng(2).uniform(-1, 1, (steps, 2, 1)).astype(np.float32)
    single = [trajectory_single(5 + i, acts[:, i], episode_duration=SHORT) for i in range(2)]
    vec = gym.make_vec(ID, num_envs=2, episode_duration=SHORT)
    obs, info = vec.reset(seed=5)
    sb = make_sb3_vec_env(2, seed=5, **{**piezo_env.ENV_IDS[ID]["kwargs"],
                                        "episode_duration": SHORT})
    sobs = sb.reset()
    np.testing.assert_array_equal(obs, sobs)
    for i in range(2):
        np.testing.assert_array_equal(np.concatenate([obs[i], [info["target_m"][i]]]),
                                      single[i][0])
        assert sb.reset_infos[i]["target_m"] == info["target_m"][i]
    for k in range(steps):
        obs, r, te, tr, info = vec.step(acts[k])
        sb.step_async(acts[k])
        sobs, sr, sdone, sinfos = sb.step_wait()
        for i in range(2):
            row = np.concatenate([obs[i], [r[i], te[i], tr[i], info["overshoot_m"][i],
                                           info["electrical_energy_j"][i]]])
            np.testing.assert_array_equal(row[:-1], single[i][k + 1][:-1])
            # the backend sums the energy in a batch-size dependent order: last-bit only
            assert row[-1] == pytest.approx(single[i][k + 1][-1], rel=1e-12)
            assert np.float32(r[i]) == sr[i]
            assert sinfos[i]["overshoot_m"] == info["overshoot_m"][i]
            last = sinfos[i].get("terminal_observation", sobs[i])
            np.testing.assert_array_equal(last, obs[i])
    assert tr.all() and sdone.all()  # the episode ends after SHORT in every front-end


def test_pickle_keeps_the_episode():
    env = PiezoLegsEnv(**piezo_env.ENV_IDS[ID]["kwargs"])
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.array([0.9], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    a = np.array([-0.4], np.float32)
    o1, r1, _, _, i1 = env.step(a)
    o2, r2, _, _, i2 = clone.step(a)
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2 and i1["target_m"] == i2["target_m"]
    assert i1["overshoot_m"] == i2["overshoot_m"]
