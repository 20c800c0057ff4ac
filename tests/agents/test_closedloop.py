"""The closed-loop baselines (agents.closedloop): the PMD loops against closed forms on
linear plants, the limits, the action map against the env, the jog heuristic, a batched
evaluation on the env, and a tiny tuning run.

Sources of the reference values: the first-order response of an integrating plant under
proportional control, e(t) = e0 exp(-t / tau) with tau = 1 / (k kp) (and its exact
discretisation e_n = e0 (1 - k kp T)^n for a rate held over each period T); the stopping
distance of a constant deceleration, v = sqrt(2 a d); and the env's microstep map
rate = sign(a) |a|^rate_curve x max_rate (piezo_env.core).
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import piezo_env  # noqa: F401
from agents.closedloop import (
    FINE,
    JOG,
    MAX_RATE,
    POSITION_METRICS,
    STOP,
    TRACKING_METRICS,
    JogMicrostep,
    MoveCase,
    PMDController,
    PMDGains,
    PMDSpeedController,
    PMDSpeedGains,
    TrackCase,
    action_to_rate,
    baseline,
    held_out_cases,
    load_gains,
    load_tuned,
    rate_to_action,
    run_cases,
    tune_pmd,
)

ELL = PMDGains().microstep_length
T = 1e-4
OPEN = dict(ki=0.0, kd=0.0, a_max=1e12, v_max=1.0, fine_window=0.0, deadband=0.0)
"""Gains with every limit out of the way (the driver's rate cap aside)."""


def integrator_run(ctl, x0, target, steps, k=ELL):
    """x' = k r on an integrating plant, the rate held over each period (exact)."""
    x = np.array(x0, float)
    errs = [target - x]
    for _ in range(steps):
        r = ctl.rate_from(target - x, np.zeros_like(x))
        x = x + k * r * ctl.dt
        errs.append(target - x)
    return np.array(errs)


def test_p_control_on_an_integrator_decays_with_time_constant_one_over_k_kp():
    kp = 10.0  # 1/s on the velocity command: k kp' = kp with kp' = kp / ell per m
    ctl = PMDController(PMDGains(kp=kp, **OPEN), num_envs=3, dt=T)
    e0 = np.array([1e-6, -2e-6, 3e-7])
    errs = integrator_run(ctl, [0.0, 0.0, 0.0], e0, 3000)
    tau = 1.0 / kp
    n = np.arange(errs.shape[0])
    np.testing.assert_allclose(errs, e0 * (1.0 - kp * T) ** n[:, None], rtol=1e-9)
    for m in (1, 2, 3):  # the continuous formula to 1 % at tau, 2 tau, 3 tau
        i = round(m * tau / T)
        np.testing.assert_allclose(errs[i] / e0, math.exp(-m), rtol=1e-2)


def test_p_control_time_constant_scales_with_the_plant_gain():
    ctl = PMDController(PMDGains(kp=20.0, **OPEN), num_envs=1, dt=T)
    k = 0.5 * ELL  # the motor walks half as far per microstep as the nominal number
    errs = integrator_run(ctl, [0.0], np.array([1e-6]), 2000, k=k)
    tau = 1.0 / (20.0 * k / ELL)  # 1 / (k kp'), kp' = 20 / ELL
    np.testing.assert_allclose(errs[round(tau / T)] / 1e-6, math.exp(-1.0), rtol=1e-2)


def test_pi_control_removes_a_constant_slide():
    """A plant that slides at s under its load at rate 0 (x' = k r - s): P alone leaves the
    error s / kp, the integral takes it to 0."""
    s = 1e-4
    out = {}
    for ki in (0.0, 2e4):
        ctl = PMDController(PMDGains(kp=200.0, ki=ki, kd=0.0, a_max=1e12, v_max=1.0,
                                     fine_window=0.0, integral_zone=1.0), dt=T)
        x = np.zeros(1)
        for _ in range(20000):
            x = x + (ELL * ctl.rate_from(-x, np.zeros(1)) - s) * T
        out[ki] = -x[0]
    assert out[0.0] == pytest.approx(s / 200.0, rel=1e-6)
    assert abs(out[2e4]) < 1e-12


def test_anti_windup_bounds_the_integral():
    lim = 1e-3
    g = PMDGains(kp=0.0, ki=1e4, integral_limit=lim, integral_zone=1e-5, a_max=1e12,
                 fine_window=0.0)
    ctl = PMDController(g, num_envs=2, dt=T)
    e = np.array([2e-6, -2e-6])  # a stuck plant: the error never changes
    for _ in range(5000):
        r = ctl.rate_from(e, np.zeros(2))
    np.testing.assert_allclose(g.ki * ctl.integral, [lim, -lim], rtol=1e-12)
    np.testing.assert_allclose(r * ELL, [lim, -lim], rtol=1e-12)
    # outside the integration zone the integral keeps its value
    before = ctl.integral.copy()
    ctl.rate_from(np.array([-2e-5, 2e-5]), np.zeros(2))
    np.testing.assert_array_equal(ctl.integral, before)


def test_anti_windup_stops_integrating_while_the_limit_holds_the_output():
    g = PMDGains(kp=1e6, ki=1e4, integral_limit=1.0, integral_zone=1.0, v_max=1e-3,
                 a_max=1e12, fine_window=0.0)
    ctl = PMDController(g, dt=T, limit_integral=True)
    for _ in range(100):
        r = ctl.rate_from(np.array([1e-6]), np.zeros(1))
    assert ctl.integral[0] == 0.0  # kp e = 1 m/s is held at v_max: nothing integrates
    assert r[0] * ELL == pytest.approx(1e-3, rel=1e-12)


def test_deceleration_limit_caps_the_rate_at_sqrt_2_a_e():
    a = 1.5
    g = PMDGains(kp=1e9, ki=0.0, a_max=a, v_max=1.0, fine_window=0.0)
    e = np.concatenate([np.logspace(-9, -5, 9), -np.logspace(-9, -5, 9)])
    ctl = PMDController(g, num_envs=e.size, dt=T)
    r = ctl.rate_from(e, np.zeros(e.size))
    want = np.sign(e) * np.minimum(np.sqrt(2.0 * a * np.abs(e)), MAX_RATE * ELL) / ELL
    np.testing.assert_allclose(r, want, rtol=1e-12)
    # the same in microstep units: |r| <= sqrt(2 a' |e'|), a' = a / ell, e' = e / ell
    small = np.abs(e) < 1e-5
    np.testing.assert_allclose(np.abs(r[small]),
                               np.sqrt(2.0 * (a / ELL) * np.abs(e[small]) / ELL), rtol=1e-12)


def test_final_approach_window_and_deadband():
    g = PMDGains(kp=1e9, ki=0.0, a_max=1e12, v_max=1.0, fine_window=100e-9, v_fine=20e-6,
                 deadband=2e-9)
    e = np.array([150e-9, 99e-9, -50e-9, 2e-9, -1e-9])
    ctl = PMDController(g, num_envs=e.size, dt=T)
    r = ctl.rate_from(e, np.zeros(e.size))
    np.testing.assert_allclose(r[:3] * ELL, [min(1e9 * 150e-9, MAX_RATE * ELL), 20e-6,
                                             -20e-6], rtol=1e-12)
    np.testing.assert_array_equal(r[3:], 0.0)


def test_derivative_on_the_measurement_and_its_filter():
    g = PMDGains(kp=0.0, ki=0.0, kd=0.5, a_max=1e12, v_max=1.0, fine_window=0.0,
                 d_filter=1e-3)
    ctl = PMDController(g, dt=T)
    v = np.array([1e-3])
    for n in range(1, 4):
        r = ctl.rate_from(np.array([1e-6]), v)
        alpha = T / (1e-3 + T)
        np.testing.assert_allclose(r * ELL, -0.5 * 1e-3 * (1.0 - (1.0 - alpha) ** n),
                                   rtol=1e-12)


@pytest.mark.parametrize("curve", [1.0, 3.0, 4.5])
def test_action_map_inverts_the_rate_curve(curve):
    r = np.concatenate([np.linspace(-MAX_RATE, MAX_RATE, 101), [1.0, -3.0, 0.0]])
    a = rate_to_action(r, MAX_RATE, curve)
    assert np.all(np.abs(a) <= 1.0)
    np.testing.assert_allclose(action_to_rate(a, MAX_RATE, curve), r, rtol=1e-12, atol=1e-6)
    # beyond the cap the action saturates, as the driver clips the rate
    assert rate_to_action(np.array([2 * MAX_RATE]), MAX_RATE, curve)[0] == 1.0


@pytest.mark.parametrize("curve", [2.0, 3.0])
def test_action_map_matches_the_env(curve):
    env = gym.make_vec("PiezoLegsPosition-v0", num_envs=5, rate_curve=curve)
    env.reset(seed=0)
    ctl = PMDController().bind(env)
    assert ctl.max_rate == env.unwrapped.core.player.max_rate
    r = np.array([3e6, -1e5, 0.0, 123.0, -ctl.max_rate])
    env.step(ctl.to_action(r))
    np.testing.assert_allclose(env.unwrapped.core.rate, r, rtol=1e-12, atol=1e-6)
    env.close()


def test_observation_entries_are_found_by_name():
    names = ("prev_action", "velocity_mm_s", "position_error_um")
    g = PMDGains(kp=100.0, ki=0.0, kd=1.0, a_max=1e12, v_max=1.0, fine_window=0.0)
    ctl = PMDController(g, observation_names=names, num_envs=1, dt=T)
    a = ctl.act(np.array([[0.9, 0.002, 0.5]]))  # 0.5 um error, 0.002 mm/s
    want = rate_to_action((100.0 * 0.5e-6 - 1.0 * 2e-6) / ELL)
    np.testing.assert_allclose(a, [[want]], rtol=1e-12)
    with pytest.raises(ValueError, match="position_error_um"):
        PMDController(observation_names=("velocity_mm_s",))


def test_batched_reset_of_a_subset():
    ctl = PMDController(PMDGains(kp=0.0, ki=1e4, integral_zone=1.0), num_envs=3, dt=T)
    ctl.rate_from(np.full(3, 1e-6), np.zeros(3))
    ctl.reset(idx=[1])
    assert ctl.integral[1] == 0.0 and ctl.integral[0] > 0.0 and ctl.integral[2] > 0.0
    ctl.reset(5)
    assert ctl.integral.shape == (5,) and not ctl.integral.any()


def test_jog_heuristic_switches_at_the_window():
    d, tol, fine = 2e-6, 5e-9, 1e5
    jog = JogMicrostep(jog_window=d, tolerance=tol, fine_rate=fine, num_envs=2, dt=T)
    e = np.linspace(5e-6, 0.0, 5001)  # one error sequence, both signs
    phases, rates = [], []
    for x in e:
        rates.append(jog.rate_from(np.array([x, -x])).copy())
        phases.append(jog.phase.copy())
    phases, rates = np.array(phases), np.array(rates)
    np.testing.assert_array_equal(phases[:, 0], phases[:, 1])
    np.testing.assert_array_equal(rates[:, 0], -rates[:, 1])
    want = np.where(e > d, JOG, np.where(e > tol, FINE, STOP))
    np.testing.assert_array_equal(phases[:, 0], want)
    np.testing.assert_array_equal(rates[:, 0], np.select([want == JOG, want == FINE],
                                                         [MAX_RATE, fine], 0.0))
    # stopped stays stopped (no rearm); with rearm it microsteps again past the band
    assert jog.rate_from(np.array([1e-6, 1e-6]))[0] == 0.0
    jr = JogMicrostep(jog_window=d, tolerance=tol, fine_rate=fine, rearm=20e-9, dt=T)
    jr.rate_from(np.array([0.0]))
    assert jr.rate_from(np.array([10e-9]))[0] == 0.0
    assert jr.rate_from(np.array([-30e-9]))[0] == -fine


def test_speed_mode_feeds_the_reference_forward_and_integrates_the_error():
    g = PMDSpeedGains(kp=0.0, ki=0.0, ff=1.0)
    ctl = PMDSpeedController(g, num_envs=2, dt=T)
    r = ctl.rate_from(np.array([1e-3, -2e-3]), np.zeros(2))
    np.testing.assert_allclose(r, np.array([1e-3, -2e-3]) / ELL, rtol=1e-12)
    # a plant that gives half the nominal speed: PI (ki) drives the error to 0
    ctl = PMDSpeedController(PMDSpeedGains(kp=0.2, ki=500.0, ff=1.0), dt=T)
    v = np.zeros(1)
    for _ in range(4000):
        v = 0.5 * ELL * ctl.rate_from(np.array([1e-3]), v)
    assert v[0] == pytest.approx(1e-3, rel=1e-6)
    assert abs(ctl.gains.ki * ctl.integral[0]) <= ctl.gains.integral_limit


def test_batched_evaluation_returns_the_metrics_of_every_case():
    cases = [MoveCase(1e-6, 0.0), MoveCase(-1e-6, 2.0), MoveCase(5e-6, 6.0)]
    from agents.closedloop.tuning import baseline

    res = run_cases(baseline("position"), "PiezoLegsPosition-v0", cases,
                    env_kwargs={"episode_duration": 0.005}, record=True)
    assert len(res.rows) == len(cases)
    for row, c in zip(res.rows, cases, strict=True):
        assert row["move_m"] == c.move and row["load_n"] == c.load
        for k in POSITION_METRICS:
            assert k in row and not math.isnan(row[k])
        assert row["direction"] == ("lift" if c.move > 0 else "lower")
    assert res.trace["position_m"].shape == (50, 3)
    # the tuned loop takes the unloaded 1 um move most of the way within 5 ms
    assert res.rows[0]["final_error_m"] < 0.5e-6
    # a callable policy runs through the same path: rate 0 leaves the unloaded rod put
    zero = run_cases(lambda obs: np.zeros((obs.shape[0], 1)), "PiezoLegsPosition-v0",
                     cases[:1], env_kwargs={"episode_duration": 0.002})
    assert zero.rows[0]["final_error_m"] == pytest.approx(1e-6, rel=1e-3)

    class Model:  # an SB3-style model: predict(obs, deterministic=True) -> (actions, state)
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((obs.shape[0], 1), np.float32), None

    same = run_cases(Model(), "PiezoLegsPosition-v0", cases[:1],
                     env_kwargs={"episode_duration": 0.002})
    assert same.rows == zero.rows


def test_batched_tracking_evaluation():
    cases = [TrackCase((1e-3, -1e-3), (False, True), 0.0, ((0.5, 2.0),), "x"),
             TrackCase((2e-3, 0.5e-3), (True, False), 4.0, ((0.5, 0.0),), "y")]
    kw = {"episode_duration": 0.01,
          "task_options": {"segments": 2, "load_steps": 1, "settle_window": 1e-3}}
    res = run_cases(PMDSpeedController(), "PiezoLegsSpeed-v0", cases, env_kwargs=kw,
                    record=True)
    for row in res.rows:
        for k in TRACKING_METRICS:
            assert k in row and math.isfinite(row[k])
    np.testing.assert_allclose(res.trace["reference_mps"][-1], [-1e-3, 0.5e-3])
    np.testing.assert_allclose(res.trace["load_n"][-1], [2.0, 0.0])


def test_held_out_sets():
    pos = held_out_cases("position")
    assert len(pos) == 32
    assert {c.load for c in pos} == {0.0, 2.0, 4.0, 6.0}
    assert sorted({abs(c.move) for c in pos}) == [1e-6, 10e-6, 100e-6, 200e-6]
    assert sum(c.move > 0 for c in pos) == 16
    assert len(held_out_cases("tracking")) == 8


def test_tiny_tuning_run_does_not_worsen_the_objective():
    cases = [MoveCase(2e-6, 0.0), MoveCase(-2e-6, 2.0)]
    start = PMDGains(kp=300.0, ki=1e5)
    r = tune_pmd("position", cases=cases, start=start, method="nelder-mead", budget=4,
                 env_kwargs={"episode_duration": 0.006})
    assert r.objective <= r.start_objective
    assert r.batches == r.evaluations >= 2
    # the reported objective is that of the returned gains (the runs are deterministic)
    again = tune_pmd("position", cases=cases, start=r.gains, method="nelder-mead", budget=1,
                     env_kwargs={"episode_duration": 0.006})
    assert again.start_objective == pytest.approx(r.objective, rel=1e-12)


def test_stored_gains_are_the_baselines():
    for task in ("position", "tracking"):
        data = load_tuned(task)
        assert data["objective"] <= data["untuned_objective"]
        assert data["tuned_on"]["loads"] == [0.0, 2.0, 4.0, 6.0]
        g = load_gains(task)
        assert baseline(task).gains == g
    assert isinstance(baseline("position", "jog"), JogMicrostep)
