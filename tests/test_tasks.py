"""The task seam: a task added in one module runs in every front-end unchanged.

The test task below (hold the rod still; reward -|v| in mm/s) is registered for the test
only; its trajectories come from the same core, driver and physics as the speed task.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import piezo_env  # noqa: F401
from piezo_env import tasks
from piezo_env.tasks import ObsField, SpeedTask, Task


class HoldStill(Task):
    name = "hold_still"
    step_info_keys = ("reward_still", "time_s")

    def observation_spec(self):
        return (ObsField("rod_velocity_mm_s", "mm/s", -1e5, 1e5, lambda k: k.v_meas * 1e3),
                ObsField("rod_displacement_um", "um", -1e6, 1e6, lambda k: k.x_meas * 1e6))

    def reset_load(self, rng):
        return 2.0

    def reward(self, core, rec):
        r = -np.abs(rec.rod_speed) * 1e3
        return r, {"reward_still": r}

    def terminated(self, core):
        return np.zeros(core.num_envs, bool)

    def step_info(self, core, rec, reward_info):
        return {**reward_info, "time_s": core.t}


@pytest.fixture
def hold_still(monkeypatch):
    monkeypatch.setitem(tasks.TASKS, "hold_still", HoldStill)


def test_speed_task_is_registered():
    assert tasks.TASKS["speed"] is SpeedTask


def test_unknown_task_is_rejected_naming_the_field():
    with pytest.raises(ValueError, match="task"):
        gym.make("PiezoLegs-v0", task="no_such_task")


def test_a_new_task_runs_in_every_front_end(hold_still):
    from piezo_env.sb3 import make_sb3_vec_env

    env = gym.make("PiezoLegs-v0", task="hold_still", episode_duration=0.001)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (2,)
    obs, info = env.reset(seed=3)
    assert info["load_n"] == 2.0
    a = np.array([1.0, -1.0, 1.0, -1.0], np.float32)
    single = [env.step(a)[1] for _ in range(5)]
    vec = gym.make_vec("PiezoLegs-v0", num_envs=3, task="hold_still",
                       episode_duration=0.001)
    vec.reset(seed=3)
    rv = [vec.step(np.tile(a, (3, 1)))[1][0] for _ in range(5)]
    sb = make_sb3_vec_env(2, seed=3, task="hold_still", episode_duration=0.001)
    sb.reset()
    for _ in range(5):
        sb.step_async(np.tile(a, (2, 1)))
        _, rs, _, infos = sb.step_wait()
        assert set(HoldStill.step_info_keys) <= set(infos[0])
    np.testing.assert_array_equal(single, rv)  # the same core under every front-end
    assert all(r <= 0 for r in single)


def test_load_skew_shapes_the_load_draw():
    """L0 = low + (high - low) u**s: with s = 2 the draws below low + (high - low) / 16
    are those with u < 1/4, a quarter (binomial, 4000 draws: 6 sigma = 0.041); s = 1 is
    numpy's uniform draw itself, value for value; an out-of-range skew names the field."""
    from piezo_env.config import PiezoLegsConfig
    task = SpeedTask(PiezoLegsConfig(load_range=(1.0, 5.0), load_skew=2.0))
    rng = np.random.default_rng(3)
    loads = np.array([task.reset_load(rng) for _ in range(4000)])
    assert loads.min() >= 1.0 and loads.max() < 5.0
    assert abs(np.mean(loads < 1.0 + 4.0 / 16) - 0.25) < 0.041
    uniform = SpeedTask(PiezoLegsConfig(load_range=(1.0, 5.0)))
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    assert [uniform.reset_load(a) for _ in range(5)] == list(b.uniform(1.0, 5.0, 5))
    with pytest.raises(ValueError, match=r"load_skew = 0.0 is invalid.*\[0.1, 10\]"):
        PiezoLegsConfig(load_skew=0.0)


def test_load_beta_shapes_the_load_draw():
    """load_beta (a, b): L0 = low + (high - low) X, X ~ Beta(a, b). Against scipy's Beta
    CDF: the fractions of 8000 draws below 1/8 and above 7/8 of the range (binomial, 6
    sigma <= 0.034); a Kolmogorov-Smirnov test at p > 1e-3; the draw is numpy's beta, value
    for value. It refuses a bad pair and a load_skew other than 1, naming the field."""
    from scipy import stats

    from piezo_env.config import PiezoLegsConfig
    a, b = 1.0 / 3.0, 0.5
    task = SpeedTask(PiezoLegsConfig(load_range=(0.0, 7.0), load_beta=[a, b]))
    assert task.config.load_beta == (a, b)
    rng = np.random.default_rng(5)
    x = np.array([task.reset_load(rng) for _ in range(8000)]) / 7.0
    assert x.min() >= 0.0 and x.max() <= 1.0
    for frac, ref in ((np.mean(x < 1 / 8), stats.beta.cdf(1 / 8, a, b)),
                      (np.mean(x > 7 / 8), stats.beta.sf(7 / 8, a, b))):
        assert abs(frac - ref) < 0.034
    assert stats.kstest(x, stats.beta(a, b).cdf).pvalue > 1e-3
    r1, r2 = np.random.default_rng(6), np.random.default_rng(6)
    assert [task.reset_load(r1) for _ in range(5)] == list(7.0 * r2.beta(a, b, 5))
    for bad, field in (((0.0, 1.0), r"load_beta\[0\]"), ((1.0, 30.0), r"load_beta\[1\]"),
                       ((1.0,), "load_beta")):
        with pytest.raises(ValueError, match=field):
            PiezoLegsConfig(load_beta=bad)
    with pytest.raises(ValueError, match="load_skew must be 1"):
        PiezoLegsConfig(load_beta=(0.5, 0.5), load_skew=3.0)


def test_load_tail_adds_a_uniform_tail_to_the_shape():
    """load_tail (share, start) over load_range (0, 12) with Beta(1/4, 1/2): the draw is the
    mixture share x U(start, 12) + (1 - share) x start x Beta. Against its CDF: the fraction
    of 8000 draws above start is the share (binomial, 6 sigma = 0.024 at 0.15), those above
    start are uniform (KS p > 1e-3), those below it, over start, are the Beta (KS p >
    1e-3). A bad share or start names the field and its range."""
    from scipy import stats

    from piezo_env.config import PiezoLegsConfig
    share, start = 0.15, 7.0
    task = SpeedTask(PiezoLegsConfig(load_range=(0.0, 12.0), load_beta=(0.25, 0.5),
                                     load_tail=[share, start]))
    assert task.config.load_tail == (share, start)
    rng = np.random.default_rng(7)
    x = np.array([task.reset_load(rng) for _ in range(8000)])
    assert x.min() >= 0.0 and x.max() <= 12.0
    tail = x >= start
    assert abs(tail.mean() - share) < 0.024
    assert stats.kstest(x[tail], stats.uniform(start, 12.0 - start).cdf).pvalue > 1e-3
    assert stats.kstest(x[~tail] / start, stats.beta(0.25, 0.5).cdf).pvalue > 1e-3
    skew = SpeedTask(PiezoLegsConfig(load_range=(1.0, 5.0), load_skew=2.0,
                                     load_tail=(0.5, 3.0)))
    y = np.array([skew.reset_load(np.random.default_rng(i)) for i in range(4000)])
    # below the start: 1 + 2 u**2, so a quarter of those fall below 1 + 2 / 16
    low = y[y < 3.0]
    assert abs(np.mean(low < 1.0 + 2.0 / 16) - 0.25) < 6 * np.sqrt(0.25 * 0.75 / low.size)
    for bad, field in (((0.0, 7.0), r"load_tail\[0\] = 0.0 is invalid.*\(0, 1\)"),
                       ((1.0, 7.0), r"load_tail\[0\] = 1.0 is invalid.*\(0, 1\)"),
                       ((0.2, 12.0), r"load_tail\[1\] = 12.0 N is invalid.*\(0, 12\) N"),
                       ((0.2, 0.0), r"load_tail\[1\] = 0.0 N is invalid"),
                       ((0.2,), "load_tail = ")):
        with pytest.raises(ValueError, match=field):
            PiezoLegsConfig(load_range=(0.0, 12.0), load_tail=bad)


@pytest.mark.parametrize("env_id", ["PiezoLegs-v0", "PiezoLegsPosition-v0", "PiezoLegsSpeed-v0"])
def test_sqrt_load_feature(env_id):
    """load_feature='sqrt' observes sqrt(L0) (closed form) in the last entry of every task;
    its bound is sqrt(50 N); an unknown feature names the field."""
    env = gym.make(env_id, observe_load=True, load_feature="sqrt")
    obs, info = env.reset(seed=2, options={"load": 2.25})
    names = env.unwrapped.core.task.observation_names
    assert names[-1] == "load_sqrt_n" and obs[-1] == pytest.approx(1.5, rel=1e-6)
    assert env.observation_space.high[-1] == pytest.approx(50.0 ** 0.5, rel=1e-6)
    with pytest.raises(ValueError, match="load_feature = 'log' is invalid"):
        gym.make(env_id, observe_load=True, load_feature="log")


def test_observations_clip_to_the_bounds_at_every_batch_size():
    """A batch of 40 (bounds repeated per motor) and of 1 (bounds per column) clip the same
    way: readings beyond the bounds come out at the bound (HoldStill's +/- 1e5 mm/s and
    +/- 1e6 um), others unchanged, and motor j of the batch reads as motor j alone."""
    from piezo_env.config import PiezoLegsConfig

    task = HoldStill(PiezoLegsConfig())
    v = np.linspace(-300.0, 300.0, 40)  # [m/s]: up to 3e5 mm/s
    x = np.linspace(-2.0, 2.0, 40)  # [m]: up to 2e6 um

    class Core:  # just what the two readers take
        def __init__(self, idx):
            self.num_envs, self.v_meas, self.x_meas = len(idx), v[idx], x[idx]

    batch = task.observe(Core(np.arange(40)))
    want = np.stack([np.clip(v * 1e3, -1e5, 1e5), np.clip(x * 1e6, -1e6, 1e6)], 1)
    np.testing.assert_array_equal(batch, want.astype(np.float32))
    for j in (0, 7, 39):
        np.testing.assert_array_equal(task.observe(Core(np.array([j])))[0], batch[j])


def test_clock_lookup_equals_the_computed_clock():
    """The speed task's clock (sin, cos of 2 pi f t) from its table is bit for bit
    np.sin / np.cos of the core's own times: across episodes and autoresets (motors at
    different step counts), with a time the table does not hold (computed instead), in
    waveform mode (no table) and for a single env (computed)."""
    from piezo_env.tasks import speed

    def computed(core):
        a = speed._omega(core) * core.t
        return np.stack([np.sin(a), np.cos(a)], axis=1)

    venv = gym.make_vec("PiezoLegs-v0", num_envs=speed.CLOCK_TABLE_MIN_ENVS,
                        vectorization_mode="vector_entry_point", episode_duration=0.001)
    venv.reset(seed=0)
    core = venv.unwrapped.core
    venv.action_space.seed(0)
    for k in range(130):  # 40-step episodes, three autoresets
        if k == 50:
            core.reset(np.array([1, 4]))  # two motors start over mid-episode
        venv.step(venv.action_space.sample())
        np.testing.assert_array_equal(speed._clock(core), computed(core))
    assert core.task._clock_rows is not None and len(set(core.steps.tolist())) > 1
    core.t = core.t + 1e-9  # times off the table: computed
    np.testing.assert_array_equal(speed._clock(core), computed(core))
    venv.close()

    for env_id in ("PiezoLegsWaveform-v0", "PiezoLegs-v0"):  # no table; a single env
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        core = env.unwrapped.core
        np.testing.assert_array_equal(speed._clock(core), computed(core))
        assert core.task._clock_rows is None
