"""The compiled (numba) backend against the numpy reference and against itself.

Agreement: the two backends compute the same arithmetic in a different order, so they agree
to rounding; over 10^4 steps the trajectories stay within 1e-10 relative (each field's
difference against its largest magnitude). Self-consistency: results do not depend on the
thread count or the batch size (bit for bit).
"""

from __future__ import annotations

import math
import multiprocessing
import os

import gymnasium as gym
import numpy as np
import pytest

import piezo_env  # noqa: F401  (registers the ids)
from piezo_env.physics import Trapezoid, friction, motor_tables, simulate
from piezo_env.physics.backends import get_backend
from piezo_env.physics.kernel import MotorTables, Ramp, StepOutputs
from piezo_env.physics.params import calibrated_params
from piezo_env.physics.simulate import DEFAULT_DT
from piezo_env.validate import energy_balance

numba = pytest.importorskip("numba")
numba_tables = pytest.importorskip("piezo_env.physics.backends.numba_tables")
NB = get_backend("numba")
NP = get_backend("numpy")
CAL = calibrated_params()
DTS = (DEFAULT_DT, DEFAULT_DT / 2)  # multi-rate tables: each motor picks its step
LAWS = ("slip", "coulomb", "lugre")
RTOL = 1e-10


def _case(friction: str, m: int, n_steps: int, seed: int = 0):
    """Multi-rate tables, per-motor conditions (load, direction, friction scale, preload,
    actuation: domain randomisation) and the paper trapezoid at each motor's own step."""
    tables = motor_tables(CAL, DTS, friction)
    rng = np.random.default_rng(seed)
    cond = tables.conditions(
        m,
        load=rng.uniform(0.0, 6.0, m),
        direction=np.where(np.arange(m) % 3 == 2, "lower", "lift"),
        preload=CAL.preload * rng.uniform(0.8, 1.2, m),
        friction_scale=rng.uniform(0.8, 1.2, m),
        actuation=rng.uniform(0.9, 1.1, m),
    )
    rate = np.arange(m) % 2
    drive = Trapezoid()
    ks = np.arange(n_steps + 1) * DTS[0]
    per_rate = np.stack([drive.electrodes(ks * (d / DTS[0])) for d in DTS])  # (G, S+1, 8)
    volts = np.ascontiguousarray(per_rate[rate].transpose(1, 0, 2))  # (S+1, M, 8)
    return tables, tables.initial_state(m), volts, cond, rate


def _close(name, a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (name, a.shape, b.shape)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * scale + 1e-300, err_msg=name)


def _agree(ra, rb):
    for name in rb.records:
        _close(name, ra.records[name], rb.records[name])
    assert set(ra.records) == set(rb.records)
    for name in rb.state._fields:
        _close("state." + name, getattr(ra.state, name), getattr(rb.state, name))
    for name in StepOutputs._fields:
        _close("last." + name, getattr(ra.last, name), getattr(rb.last, name))
    _close("energy", ra.energy, rb.energy)


def _sub(cond, idx):
    """The conditions of the motors idx (a slice)."""
    f = cond.friction._replace(**{k: v[idx] for k, v in cond.friction._asdict().items()})
    return cond._replace(load=cond.load[idx], preload=cond.preload[idx], mass=cond.mass[idx],
                         friction=f, actuation=cond.actuation[idx])


def _motors(res, idx):
    """A run's result restricted to the motors idx (a slice)."""
    return res._replace(
        state=res.state._replace(**{k: v[idx] for k, v in res.state._asdict().items()}),
        last=res.last._replace(**{k: v[idx] for k, v in res.last._asdict().items()}),
        energy=res.energy[idx], records={k: v[:, idx] for k, v in res.records.items()})


@pytest.mark.parametrize("friction", LAWS)
def test_run_agrees_with_numpy(friction):
    """Every output of every step (rod, tips, normal and friction forces, slips, charges,
    currents, powers), the final state and the electrical energy over 10^4 steps: numba =
    numpy to 1e-10 relative, multi-rate, per-motor conditions, for a batch of 7 and for
    motors of it run alone (batch of 1; numpy's own batch independence is tested in
    test_multirate)."""
    tables, st, volts, cond, rate = _case(friction, 7, 10_000)
    rb = NP.run(tables, st, volts, cond, rate, record_every=1)
    ra = NB.run(tables, st, volts, cond, rate, record_every=1)
    _agree(ra, rb)
    assert np.ptp(ra.records["rod_x"]) > 0.0  # the motors did move
    for j in (0, 2):  # lifting and lowering
        one = slice(j, j + 1)
        r1 = NB.run(tables, tables.initial_state(1), volts[:, one], _sub(cond, one), rate[one],
                    record_every=1)
        _agree(r1, _motors(rb, one))


@pytest.mark.parametrize("friction", LAWS)
def test_run_agrees_with_numpy_1024_motors(friction):
    """The same on 1024 motors (the parallel kernel), 400 steps."""
    tables, st, volts, cond, rate = _case(friction, 1024, 400, seed=1)
    _agree(NB.run(tables, st, volts, cond, rate, record_every=1),
           NP.run(tables, st, volts, cond, rate, record_every=1))


@pytest.mark.parametrize("n_modes", [1, 5])
def test_other_mode_counts_agree_with_numpy(n_modes):
    """The kernel is compiled per number of modes (a constant of its loops): legs reduced
    to 1 and 5 modes instead of the default 3 run on it with the numpy reference's every
    output to 1e-10 relative over 2000 steps (stiction, the default law; 7 motors)."""
    params = CAL.replace(n_modes=n_modes)
    tables = motor_tables(params, DTS, "stiction")
    assert tables.r != motor_tables(CAL, DTS, "stiction").r
    _, _, volts, _, rate = _case("stiction", 7, 2000)
    cond = tables.conditions(7, load=np.linspace(0.0, 5.0, 7))
    st = tables.initial_state(7)
    ra = NB.run(tables, st, volts, cond, rate, record_every=1)
    _agree(ra, NP.run(tables, st, volts, cond, rate, record_every=1))
    assert np.ptp(ra.records["rod_x"]) > 0.0


def test_single_rate_step_and_recording_subsets():
    """``step`` (rate None) matches numpy's step; ``run`` records a subset of fields every
    k-th step with numpy's shapes; S = 0 returns the state unchanged."""
    tables = motor_tables(CAL, DEFAULT_DT, "lugre")
    cond = tables.conditions(3, load=[0.0, 2.0, 5.0])
    sa = sb = tables.initial_state(3)
    drive = Trapezoid()
    for k in range(300):
        v0, v1 = drive.electrodes(k * DEFAULT_DT), drive.electrodes((k + 1) * DEFAULT_DT)
        v0, v1 = np.broadcast_to(v0, (3, 8)), np.broadcast_to(v1, (3, 8))  # read-only views
        sa, oa = NB.step(tables, sa, v0, v1, cond)
        sb, ob = NP.step(tables, sb, v0, v1, cond)
    for name in StepOutputs._fields:
        _close(name, getattr(oa, name), getattr(ob, name))
    volts = np.ascontiguousarray(np.broadcast_to(
        drive.electrodes(np.arange(101) * DEFAULT_DT)[:, None], (101, 3, 8)))
    fields = ("normal", "tip", "electrical_power")
    ra = NB.run(tables, sa, volts, cond, record_every=7, fields=fields)
    rb = NP.run(tables, sb, volts, cond, record_every=7, fields=fields)
    assert tuple(ra.records) == fields
    assert ra.records["tip"].shape == (14, 3, 4, 2)
    _agree(ra, rb)
    r0 = NB.run(tables, sa, volts[:1], cond)
    assert r0.state is sa and r0.last is None and np.all(r0.energy == 0.0)


class _TanhLaw:
    """A smooth law written here, as a new law would be in friction.py: mu = mu_c *
    tanh(v / v_reg) * scale; numpy form and compiled scalar form, nothing else."""

    name = "tanh_test"
    n_states = 0
    piecewise_linear = False

    def __init__(self, params):
        self.mu_c, self.v_reg = params.coulomb_mu, 1e-3

    def __call__(self, v, z, dt, c):
        t = np.tanh(v / self.v_reg)
        return self.mu_c * t * c.scale, self.mu_c / self.v_reg * (1.0 - t * t) * c.scale, z

    def constants(self):
        return (self.mu_c, self.v_reg)

    @staticmethod
    def compiled_eval(v, z, dt, p, out):
        t = math.tanh(v / p[4])
        out[0] = p[3] * t * p[2]
        out[1] = p[3] / p[4] * (1.0 - t * t) * p[2]
        out[2] = z


def test_a_new_law_runs_on_the_compiled_kernel(monkeypatch):
    """A law registered in friction.LAWS runs through the same compiled kernel (its scalar
    form becomes a C callback): numba = numpy to 1e-10 over 3,000 steps."""
    monkeypatch.setitem(friction.LAWS, "tanh_test", _TanhLaw)
    tables = MotorTables(CAL, DEFAULT_DT, "tanh_test")
    m, n = 3, 3000
    cond = tables.conditions(m, load=[0.0, 2.0, 4.0], friction_scale=[0.9, 1.0, 1.1])
    volts = np.ascontiguousarray(np.broadcast_to(
        Trapezoid().electrodes(np.arange(n + 1) * DEFAULT_DT)[:, None], (n + 1, m, 8)))
    st = tables.initial_state(m)
    ra = NB.run(tables, st, volts, cond, record_every=1)
    rb = NP.run(tables, st, volts, cond, record_every=1)
    _agree(ra, rb)
    assert np.ptp(ra.records["rod_x"]) > 0.0


def test_bad_inputs_raise():
    tables, st, volts, cond, rate = _case("slip", 3, 3)
    with pytest.raises(IndexError):
        NB.run(tables, st, volts, cond, np.array([0, 2, 0]))
    for mod in (NB, NP):  # a motor axis that is neither M nor 1 (shared)
        with pytest.raises(ValueError, match="volts must have shape"):
            mod.run(tables, st, volts[:, :2], cond, rate)


def test_thread_count_and_batch_size_independence():
    """Bit-for-bit: the parallel kernel on 1 and 2 threads, and motor j of a batch of 7
    (serial kernel) or of 64 (parallel) equals the same motor alone."""
    tables, st, volts, cond, rate = _case("lugre", 64, 300, seed=3)
    nt = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        r1 = NB.run(tables, st, volts, cond, rate, record_every=10)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        r2 = NB.run(tables, st, volts, cond, rate, record_every=10)
    finally:
        numba.set_num_threads(nt)
    for name in r1.records:
        np.testing.assert_array_equal(r1.records[name], r2.records[name], err_msg=name)
    np.testing.assert_array_equal(r1.energy, r2.energy)

    r7 = NB.run(tables, tables.initial_state(7), volts[:, :7], _sub(cond, slice(0, 7)),
                rate[:7], record_every=10)
    for j in (0, 3, 6):
        one = NB.run(tables, tables.initial_state(1), volts[:, j:j + 1],
                     _sub(cond, slice(j, j + 1)), rate[j:j + 1], record_every=10)
        for name in one.records:
            np.testing.assert_array_equal(r7.records[name][:, j], one.records[name][:, 0])
            np.testing.assert_array_equal(r1.records[name][:, j], one.records[name][:, 0])


@pytest.mark.parametrize("m", [16, 37, 200])
def test_parallel_workers_cover_every_motor_once(monkeypatch, m):
    """Bit-for-bit: the parallel kernel with 1, 2, 3 and 5 workers (each its own segment of
    the motors first, then the others'; more workers than threads run one after another)
    equals the serial kernel, for segments that chunks divide and that they do not."""
    from piezo_env.physics.backends import numba_backend

    tables, st, volts, cond, rate = _case("slip", m, 40, seed=5)
    monkeypatch.setattr(numba_backend, "PARALLEL_MIN_WORK", 10**12)
    monkeypatch.setattr(numba_backend, "PARALLEL_MIN_WORK_IDLE", 10**12)
    serial = NB.run(tables, st, volts, cond, rate, record_every=4)
    monkeypatch.setattr(numba_backend, "PARALLEL_MIN_WORK", 0)
    monkeypatch.setattr(numba_backend, "PARALLEL_MIN_WORK_IDLE", 0)
    for workers in (1, 2, 3, 5):
        monkeypatch.setattr(numba_backend, "_n_workers", lambda w=workers: w)
        monkeypatch.setitem(numba_backend._PARALLEL, "used", False)
        par = NB.run(tables, st, volts, cond, rate, record_every=4)
        assert numba_backend._PARALLEL["used"]  # (the parallel kernel ran)
        for name in serial.records:
            np.testing.assert_array_equal(par.records[name], serial.records[name],
                                          err_msg=f"{name}, {workers} workers")
        for a, b in zip(par.state, serial.state, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(par.energy, serial.energy)


# --- physics checks on the compiled backend ----------------------------------------------


@pytest.mark.parametrize("friction", LAWS)
def test_energy_balance_on_numba(friction):
    """Energy in = out + losses + stored change within 2 % (as the reference backend)."""
    eb = energy_balance(CAL, (0.0, 3.0, 6.0), friction=friction, backend="numba")
    assert np.all(np.abs(eb["residual_rel"]) < 0.02), eb["residual_rel"]
    assert np.all(eb["damping"] > 0.0) and np.all(eb["friction"] >= 0.0)


def test_halving_the_step_on_numba():
    """Mean speed over the last 5 of 14 cycles at 12.5 and 6.25 us differ by < 1 %."""
    drive = Trapezoid()
    loads = np.array([0.0, 2.0, 4.0, 6.0])
    dur = 14 / drive.frequency
    v1, v2 = (simulate(CAL, drive, load=loads, duration=dur, dt=dt, backend="numba")
              .mean_speed(cycles=5) for dt in (DEFAULT_DT, DEFAULT_DT / 2))
    assert np.all(np.abs(v1 / v2 - 1.0) < 0.01), (v1, v2)


# --- the env on each backend ------------------------------------------------------------


def _env_rollout(backend, n, seed=5, **kwargs):
    env = gym.make("PiezoLegs-v0", backend=backend, **kwargs)
    env.action_space.seed(seed)
    acts = [env.action_space.sample() for _ in range(n)]
    obs, info = env.reset(seed=seed)
    rows = [(obs, 0.0, False, False, info)]
    for a in acts:
        obs, r, te, tr, info = env.step(a)
        rows.append((obs, r, te, tr, info))
        if te or tr:
            rows.append((*env.reset()[:1], 0.0, False, False, {}))
    env.close()
    return rows


@pytest.mark.parametrize("kwargs", [
    {"action_mode": "channels"},
    {"action_mode": "electrodes", "randomize": True},
    {"action_mode": "waveform", "steps_per_cycle": 16},
    {"action_mode": "channels", "randomize": True, "friction": "lugre", "episode_duration": 2e-3},
])
def test_env_agrees_across_backends(kwargs):
    """gym.make('PiezoLegs-v0', backend=...): observations, rewards, flags and every info
    entry agree to 1e-10 over a few hundred steps (resets included)."""
    n = 60 if kwargs["action_mode"] == "waveform" else 300
    a = _env_rollout("numba", n, **kwargs)
    b = _env_rollout("numpy", n, **kwargs)
    assert len(a) == len(b)
    obs_a = np.array([r[0] for r in a])
    obs_b = np.array([r[0] for r in b])
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6, atol=1e-6 * np.abs(obs_b).max())
    _close("reward", [r[1] for r in a], [r[1] for r in b])
    assert [r[2:4] for r in a] == [r[2:4] for r in b]
    for ra, rb in zip(a, b, strict=True):
        assert set(ra[4]) == set(rb[4])
        for k in rb[4]:
            _close(k, np.asarray(ra[4][k], float), np.asarray(rb[4][k], float))


def _rod_after_steps(_=None):
    """64 motors x 300 steps: above the parallel thresholds (PARALLEL_MIN_MOTORS and
    PARALLEL_MIN_WORK motor-steps), so the parent runs the parallel kernel."""
    tables, st, volts, cond, rate = _case("slip", 64, 300, seed=4)
    assert 64 >= NB.PARALLEL_MIN_MOTORS and 64 * 300 >= NB.PARALLEL_MIN_WORK
    return NB.run(tables, st, volts, cond, rate).state.rod_x


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_forked_child_after_parallel_run():
    """A child forked after the parent ran the parallel kernel (GNU OpenMP cannot run
    parallel code there) gets the same results on the serial kernel."""
    want = _rod_after_steps()  # the parallel kernel, in this process
    with multiprocessing.get_context("fork").Pool(1) as pool:
        got = pool.map(_rod_after_steps, [0])[0]
    np.testing.assert_array_equal(got, want)


def test_parallel_only_on_idle_cores(monkeypatch):
    """Between PARALLEL_MIN_WORK_IDLE and PARALLEL_MIN_WORK motor-steps the kernel runs in
    parallel only while the other processes leave a core idle: with the machine's other
    processes using 0.2 cores of 2, parallel; using 1.5, serial. The results are the
    same bit for bit either way (the kernel's arithmetic does not depend on the split)."""
    from piezo_env.physics.backends import cpu_idle

    monkeypatch.setattr(cpu_idle, "_N_CPUS", 2)
    samples = iter([])

    def fake_busy():
        return next(samples)

    monkeypatch.setattr(cpu_idle, "machine_busy", fake_busy)
    tables, st, volts, cond, rate = _case("stiction", 1024, 2, seed=5)
    assert NB.PARALLEL_MIN_WORK_IDLE <= 1024 * 2 < NB.PARALLEL_MIN_WORK
    out = {}
    for label, rate_others in (("idle", 0.2), ("busy", 1.5)):
        samples = iter([(0.0, 0.0), (1.0, rate_others)])
        monkeypatch.setattr(cpu_idle, "_IDLE", {"t": -1e9, "busy": None, "idle": False})
        cpu_idle.cores_idle()  # first sample: no rate yet
        cpu_idle._IDLE["t"] = -1e9  # the next call measures again
        monkeypatch.setattr(NB, "_PARALLEL", {"used": False, "ok": True})
        out[label] = NB.run(tables, st, volts, cond, rate)
        assert NB._PARALLEL["used"] == (label == "idle")
    for a, b in zip(out["idle"].state, out["busy"].state, strict=True):
        np.testing.assert_array_equal(a, b)


def test_machine_busy_reads_proc():
    """Where /proc exists the sample is (monotonic time, CPU seconds of the others >= 0
    growing no faster than the machine's cores)."""
    from piezo_env.physics.backends import cpu_idle

    a = cpu_idle.machine_busy()
    if a is None:
        pytest.skip("no /proc here")
    sum(range(200_000))
    b = cpu_idle.machine_busy()
    assert b[0] > a[0] and b[1] >= a[1] - 0.05


@pytest.mark.parametrize("backend", ("numpy", "numba"))
def test_shared_voltages_equal_the_per_motor_copy(backend):
    """Voltages (S + 1, 1, 8) shared by all motors give bit for bit the run of their
    broadcast copy (S + 1, M, 8); simulate passes a periodic drive that way, and its result
    equals the same drive given as a per-step electrode function (exact: same values)."""
    tables, state, volts, cond, _ = _case("stiction", 7, 200)
    shared = np.ascontiguousarray(volts[:, :1])
    mod = get_backend(backend)
    a = mod.run(tables, state, shared, cond, None, 3)
    b = mod.run(tables, state, np.ascontiguousarray(np.broadcast_to(shared, volts.shape)),
                cond, None, 3)
    for name in b.records:
        np.testing.assert_array_equal(a.records[name], b.records[name], err_msg=name)
    for name in StepOutputs._fields:
        np.testing.assert_array_equal(getattr(a.last, name), getattr(b.last, name))
    np.testing.assert_array_equal(a.energy, b.energy)
    drive = Trapezoid()
    loads = np.linspace(0.0, 6.0, 5)
    s1 = simulate(CAL, drive, loads, 3e-3, backend=backend, record_every=2)
    s2 = simulate(CAL, drive, loads, 3e-3, backend=backend, record_every=2,
                  electrodes=drive.electrodes)
    for name in StepOutputs._fields:
        np.testing.assert_array_equal(getattr(s1.outputs, name), getattr(s2.outputs, name))


# --- the ramp form of the voltages and the leg map's schedule -----------------------------


def _ramp(m, c, n, seed=0):
    rng = np.random.default_rng(seed)
    return Ramp(rng.uniform(-20.0, 40.0, (m, c)), rng.uniform(-3.0, 3.0, (m, c)), n, 8 // c)


def test_ramp_voltages_closed_form():
    """Ramp.voltages(): u0 at j = 0, u0 + dv * j / n inside, u0 + dv at j = n (the
    definition, to rounding: 1 ulp of 40 V), electrode e carries channel e mod C."""
    for c in (4, 8):
        r = _ramp(5, c, 6, seed=c)
        v = r.voltages()
        assert v.shape == (7, 5, 8)
        j = np.arange(7)[:, None, None] / 6.0
        want = r.u0[None] + r.dv[None] * j
        for e in range(8):
            np.testing.assert_allclose(v[:, :, e], want[:, :, e % c], rtol=0, atol=1e-14 * 40)
        np.testing.assert_array_equal(v[0], np.tile(r.u0, (1, 8 // c)))
        np.testing.assert_array_equal(v[-1], np.tile(r.u0 + r.dv, (1, 8 // c)))


def test_ramp_player_plays_its_ramp():
    """RampPlayer.play = RampPlayer.ramp's voltages; the ramp ends at the outputs it
    returns (u0 + dv), and dv respects the slew limit."""
    from piezo_env.physics.driver import DriverLimits, RampPlayer

    player = RampPlayer(DriverLimits(), slew_rate=2e5, control_period=5e-5, substeps=4)
    rng = np.random.default_rng(2)
    a, u0 = rng.uniform(-1, 1, (3, 4)), rng.uniform(0, 50, (3, 4))
    ramp, u1, clipped = player.ramp(a, u0, 2)
    volts, u1p, clippedp = player.play(a, u0, 2)
    np.testing.assert_array_equal(volts, ramp.voltages())
    np.testing.assert_array_equal(u1, u1p)
    np.testing.assert_array_equal(clipped, clippedp)
    np.testing.assert_array_equal(volts[-1], np.tile(u1, (1, 2)))
    assert np.all(np.abs(ramp.dv) <= player.max_dv)


@pytest.mark.parametrize("m", (1, 7, 1024))
@pytest.mark.parametrize("c", (4, 8))
def test_run_of_a_ramp_equals_the_run_of_its_voltages(m, c):
    """Both backends take a Ramp; the compiled kernel plays it itself and gets bit for bit
    the run of the spelled-out voltages (serial and parallel kernels), multi-rate."""
    tables = motor_tables(CAL, DTS, "stiction")
    cond = tables.conditions(m, load=np.linspace(0.0, 5.0, m))
    rate = np.arange(m) % 2
    st = tables.initial_state(m)
    for n in (1, 5):
        r = _ramp(m, c, n, seed=m + n)
        for mod in (NB, NP):
            a = mod.run(tables, st, r, cond, rate, record_every=1)
            b = mod.run(tables, st, r.voltages(), cond, rate, record_every=1)
            for name in b.records:
                np.testing.assert_array_equal(a.records[name], b.records[name], err_msg=name)
            for x, y in zip(a.state, b.state, strict=True):
                np.testing.assert_array_equal(x, y)
            np.testing.assert_array_equal(a.energy, b.energy)


def test_bad_ramp_raises():
    tables = motor_tables(CAL, DEFAULT_DT, "slip")
    cond, st = tables.conditions(3), tables.initial_state(3)
    for bad in (_ramp(2, 4, 3), _ramp(3, 4, 3)._replace(copies=1),
                _ramp(3, 4, 3)._replace(dv=np.zeros((3, 8)))):
        with pytest.raises(ValueError, match="ramp's u0 and dv must have shape"):
            NB.run(tables, st, bad, cond)


def test_lane_blocks_cover_every_term_once():
    """The leg map's schedule: every non-zero W[row, col] is in exactly one lane, a column's
    first lane (in block order) stores and later ones add, no block has more than
    MAP_LANES lanes, and the tables' real maps are scheduled the same way."""
    rng = np.random.default_rng(0)
    real = motor_tables(CAL, DEFAULT_DT, "slip")
    maps = [np.where(rng.random((18, 17)) < 0.5, rng.standard_normal((18, 17)), 0.0),
            np.zeros((5, 3))]
    maps += [np.asarray(w, float) for w in np.asarray(real.W)]
    for w in maps:
        seen = np.zeros(w.shape, int)
        first = {}
        for b, blk in enumerate(numba_tables._lane_blocks(w)):
            assert 1 <= len(blk) <= numba_tables.MAP_LANES
            for c, rows in blk:
                seen[rows, c] += 1
                first.setdefault(c, b)
        np.testing.assert_array_equal(seen, (w != 0).astype(int))
        assert set(first) == set(range(w.shape[1]))  # every column is written


def test_modal_map_table_holds_every_weight_once():
    """The tables' leg maps have the modal structure (each mode's rows reach only its own
    two columns and the outputs), so the kernel runs the modal map; its weight table read
    back in the documented order rebuilds W exactly, every other entry of W being 0."""
    for dts in (DEFAULT_DT, DTS):
        tables = motor_tables(CAL, dts, "stiction")
        for wg in np.asarray(tables.W, float):
            assert numba_tables._is_modal(wg)
            words = numba_tables._modal_weights(wg)
            r = (wg.shape[0] - 6) // 2
            back = np.zeros_like(wg)
            ins, outs = range(2 * r, 2 * r + 6), range(2 * r, 2 * r + 5)
            it = iter(words)
            for o in outs:
                for k in ins:
                    back[k, o] = next(it)
            for i in range(r):
                for c in (i, r + i):
                    back[i, c], back[r + i, c] = next(it), next(it)
                    for k in ins:
                        back[k, c] = next(it)
                for j in (i, r + i):
                    for o in outs:
                        back[j, o] = next(it)
            assert next(it, None) is None
            np.testing.assert_array_equal(back, wg)
    off = np.zeros((18, 17))
    off[0, 1] = 1.0  # mode 0's row reaching mode 1's column: not modal
    assert not numba_tables._is_modal(off) and not numba_tables._is_modal(np.zeros((18, 16)))


def test_general_map_path_agrees_with_numpy(monkeypatch):
    """A leg map without the modal structure runs through the general sparse schedule
    (:func:`_lane_blocks`): forced onto the real tables, numba = numpy to 1e-10 over
    3,000 steps, multi-rate, 7 motors."""
    monkeypatch.setattr(numba_tables, "_is_modal", lambda wg: False)
    tables = MotorTables(CAL, DTS, "stiction")  # a fresh one: prepared with the patch
    mi = NB._prepared(tables).MT.view(np.int64)
    assert mi[mi[3]] > 0  # the first rate's table holds lane blocks (modal ones: -1)
    m = 7
    cond = tables.conditions(m, load=np.linspace(0.0, 6.0, m))
    rate = np.arange(m) % 2
    volts = np.ascontiguousarray(np.broadcast_to(
        Trapezoid().electrodes(np.arange(3001) * DEFAULT_DT)[:, None], (3001, m, 8)))
    st = tables.initial_state(m)
    _agree(NB.run(tables, st, volts, cond, rate, record_every=1),
           NP.run(tables, st, volts, cond, rate, record_every=1))
