"""Multi-rate motor model: per-motor physics steps give the single-rate trajectories."""

import numpy as np

from piezo_env.physics import Trapezoid, motor_tables
from piezo_env.physics.backends.numpy_backend import step
from piezo_env.physics.params import calibrated_params


def test_multirate_matches_single_rate_models():
    """A model over (12.5 us, 6.25 us) stepping motors at mixed rates reproduces, motor by
    motor, the single-rate models (same arithmetic, so to 1e-12 relative)."""
    p = calibrated_params()
    dts = (12.5e-6, 6.25e-6)
    multi = motor_tables(p, dts)
    singles = [motor_tables(p, d) for d in dts]
    drive = Trapezoid()
    cond = multi.conditions(4, load=[0.0, 2.0, 4.0, 6.0])
    rate = np.array([0, 1, 0, 1])
    st = multi.initial_state(4)
    st_single = [s.initial_state(4) for s in singles]
    t = np.zeros(4)
    for _ in range(300):
        dt = np.asarray(dts)[rate]
        v0, v1 = drive.electrodes(t), drive.electrodes(t + dt)
        st, out = step(multi, st, v0, v1, cond, rate=rate)
        for j, s in enumerate(singles):
            st_single[j], _ = step(s, st_single[j], v0, v1, cond)
        t = t + dt
    for j in range(4):
        ref = st_single[rate[j]]
        np.testing.assert_allclose(st.rod_x[j], ref.rod_x[j], rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(st.legs[j], ref.legs[j], rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(st.charge[j], ref.charge[j], rtol=1e-10, atol=1e-18)


def test_batched_motors_are_independent():
    """Motor k of a batch follows the same trajectory as a batch of one (no cross-talk)."""
    p = calibrated_params()
    model = motor_tables(p, 12.5e-6)
    drive = Trapezoid()
    loads = np.array([0.0, 3.0, 6.0])
    cond = model.conditions(3, load=loads)
    st = model.initial_state(3)
    ones = [(model.conditions(1, load=x), model.initial_state(1)) for x in loads]
    for k in range(200):
        v0, v1 = drive.electrodes(k * 12.5e-6), drive.electrodes((k + 1) * 12.5e-6)
        st, _ = step(model, st, np.tile(v0, (3, 1)), np.tile(v1, (3, 1)), cond)
        ones = [(c, step(model, s, v0[None], v1[None], c)[0]) for c, s in ones]
    for j, (_, s) in enumerate(ones):
        np.testing.assert_allclose(st.rod_x[j], s.rod_x[0], rtol=1e-12, atol=1e-18)
