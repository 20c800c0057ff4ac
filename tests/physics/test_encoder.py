"""The linear encoder against closed forms: quantisation, noise statistics, latency, velocity.

Sources: the quantiser's definition count = floor(x / res + 0.5) (exact integers; inputs
kept at least 0.01 count from a rounding edge, or exactly on one with a power-of-two
resolution, so float rounding cannot decide); the normal distribution's sampling errors
(mean within 5 sigma / sqrt(N), standard deviation within 5 sigma / sqrt(2N)); the ring
buffer's definition (a reading reported exactly `latency` calls later, exact integers).
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_env.physics.sensors import Encoder, EncoderState, count_velocity, counter_normal

RES = 1.22e-9


def test_default_is_the_mercury_resolution_without_noise_or_delay():
    e = Encoder()
    assert (e.resolution, e.noise, e.latency) == (1.22e-9, 0.0, 0)


def test_position_within_half_a_count_reads_that_count():
    """x = k res + d, |d| <= 0.49 res -> count k (exact), for k across +-1e6 counts."""
    rng = np.random.default_rng(0)
    k = rng.integers(-10**6, 10**6, 5000)
    d = rng.uniform(-0.49, 0.49, k.size) * RES
    np.testing.assert_array_equal(Encoder().quantise(k * RES + d), k)


def test_halves_round_up():
    """With res = 2**-30 m, (k + 1/2) res is exact and reads k + 1; (k - 1/2) res reads k."""
    e = Encoder(resolution=2.0**-30)
    k = np.arange(-50, 51)
    np.testing.assert_array_equal(e.quantise((k + 0.5) * 2.0**-30), k + 1)
    np.testing.assert_array_equal(e.quantise((k - 0.5) * 2.0**-30), k)


def test_counts_are_monotone_in_position():
    x = np.sort(np.random.default_rng(1).uniform(-1e-5, 1e-5, 20000))
    assert np.all(np.diff(Encoder().quantise(x)) >= 0)


def test_counts_are_int64_and_convert_back_within_half_a_count():
    e = Encoder()
    x = np.linspace(-3e-6, 3e-6, 1001)
    c = e.quantise(x)
    assert c.dtype == np.int64
    assert np.max(np.abs(e.to_length(c) - x)) <= 0.5 * RES * (1 + 1e-9)


def test_noise_has_zero_mean_and_the_set_deviation():
    """Noise 5 nm on a 1 pm count (quantisation error 3e-4 sigma, negligible), N = 20000
    draws with fixed keys: mean within 5 sigma/sqrt(N), std within 5 sigma/sqrt(2N)."""
    sigma, n = 5e-9, 20000
    e = Encoder(resolution=1e-12, noise=sigma)
    x = np.full(n, 1e-6)
    keys = np.arange(n, dtype=np.uint64) * np.uint64(7919) + np.uint64(12345)
    c, _ = e.read(e.init(n, 1e-6), x, keys, np.zeros(n, np.int64))
    err = e.to_length(c) - x
    assert abs(err.mean()) < 5 * sigma / np.sqrt(n)
    assert abs(err.std() - sigma) < 5 * sigma / np.sqrt(2 * n)


def test_noise_is_the_counter_normal_draw_and_independent_of_the_batch():
    """Each motor's reading is floor((x + noise z) / res + 0.5) with z = counter_normal of
    its own (key, counter), whether it is read alone or among others."""
    e = Encoder(noise=3e-9)
    keys = np.array([11, 22, 33, 44, 55], np.uint64)
    ctr = np.array([0, 5, 9, 2, 7])
    x = np.linspace(0.0, 4e-6, 5)
    c, _ = e.read(e.init(5), x, keys, ctr)
    z = counter_normal(keys, ctr)
    np.testing.assert_array_equal(c, np.floor((x + 3e-9 * z) / RES + 0.5).astype(np.int64))
    sub = [1, 3]
    c_sub, _ = e.read(e.init(2), x[sub], keys[sub], ctr[sub])
    np.testing.assert_array_equal(c_sub, c[sub])


def test_noise_needs_keys_and_counters():
    e = Encoder(noise=1e-9)
    with pytest.raises(ValueError, match="keys and counters"):
        e.read(e.init(2), np.zeros(2))


@pytest.mark.parametrize("latency", [0, 1, 3, 7])
def test_a_reading_appears_exactly_latency_calls_later(latency):
    """Positions k x 10 counts at call k (k = 1..); call k reports call k - L's count, and
    the reset count (5) before that."""
    e = Encoder(latency=latency)
    st = e.init(2, 5 * RES)
    got = []
    for k in range(1, 16):
        c, st = e.read(st, np.array([10 * k * RES, -10 * k * RES]))
        got.append(c)
    got = np.array(got)
    for k in range(1, 16):
        want = 5 if k - latency < 1 else 10 * (k - latency)
        assert got[k - 1, 0] == want
        assert got[k - 1, 1] == (5 if k - latency < 1 else -want)


def test_reset_restarts_only_the_given_motors_and_leaves_the_state_untouched():
    e = Encoder(latency=2)
    st = e.init(3)
    for _ in range(3):
        _, st = e.read(st, np.full(3, 100 * RES))
    before = st.buffer.copy()
    st2 = e.reset(st, np.array([1]), 7 * RES)
    np.testing.assert_array_equal(st.buffer, before)  # value semantics
    np.testing.assert_array_equal(st2.buffer[1], [7, 7, 7])
    np.testing.assert_array_equal(st2.buffer[[0, 2]], before[[0, 2]])
    c, _ = e.read(st2, np.full(3, 200 * RES))
    np.testing.assert_array_equal(c, [100, 7, 100])
    st3 = e.reset(st2, np.array([True, False, True]), np.array([1 * RES, 2 * RES]))
    np.testing.assert_array_equal(st3.buffer[:, 0], [1, 7, 2])
    assert isinstance(e.reset(st3, 0, 0.0), EncoderState)


def test_read_checks_the_batch_shape():
    e = Encoder()
    with pytest.raises(ValueError, match=r"x_true must have shape \(3,\)"):
        e.read(e.init(3), np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        e.quantise(np.array([np.nan]))


def test_velocity_is_the_count_difference_over_the_window():
    """(c1 - c0) res / elapsed: 250 counts of 1.22 nm in 1 ms -> 305 um/s."""
    e = Encoder()
    v = e.velocity(np.array([1250, -3]), np.array([1000, 7]), 1e-3)
    np.testing.assert_allclose(v, [250 * RES / 1e-3, -10 * RES / 1e-3], rtol=1e-15)
    np.testing.assert_allclose(count_velocity(3, 1, 1e-9, 2e-3), 1e-6, rtol=1e-15)
    with pytest.raises(ValueError, match="elapsed"):
        count_velocity(1, 0, RES, 0.0)


@pytest.mark.parametrize("field,value,rng", [
    ("resolution", 1e-13, r"\[1e-12, 0.001\]"), ("resolution", 2e-3, r"\[1e-12, 0.001\]"),
    ("noise", -1e-9, r"\[0, 0.001\]"), ("noise", 1.0, r"\[0, 0.001\]"),
    ("latency", -1, r"\[0, 100\]"), ("latency", 101, r"\[0, 100\]"),
    ("latency", 1.5, r"\[0, 100\]"),
    ("resolution", float("nan"), r"\[1e-12, 0.001\]"),
])
def test_out_of_range_fields_are_named(field, value, rng):
    with pytest.raises(ValueError, match=f"{field}.*{rng}"):
        Encoder(**{field: value})


def test_non_numbers_are_type_errors():
    with pytest.raises(TypeError, match="latency"):
        Encoder(latency=True)
    with pytest.raises(TypeError, match="resolution"):
        Encoder(resolution="1e-9")
    assert Encoder(latency=3.0).latency == 3
