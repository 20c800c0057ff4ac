"""The on-disk model cache: a fresh process loads the tables another built, bit for bit and
without scipy; keys follow the inputs; damaged files and unwritable folders fall back to a
build. Oracle: a fresh build of the same tables (exact equality)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from piezo_env.physics import model_cache
from piezo_env.physics.friction import LAWS
from piezo_env.physics.kernel import MotorTables, motor_tables
from piezo_env.physics.params import TABLE1, calibrated_params

CAL = calibrated_params()
DT = 25e-6
ARRAYS = ("W", "E", "cap", "damping", "dts", "contact_step_stiffness",
          "transverse_step_mobility", "axial_step_compliance")

# a fresh interpreter: build (or load) the default tables, report whether scipy.linalg was
# imported and a digest of the arrays
_CHILD = f"""
import hashlib, json, sys
import numpy as np
ARRAYS = {ARRAYS!r}
from piezo_env.physics.kernel import motor_tables
from piezo_env.physics.params import calibrated_params
t = motor_tables(calibrated_params(), 25e-6, "stiction")
h = hashlib.sha256()
for name in ARRAYS:
    h.update(np.ascontiguousarray(getattr(t, name)).tobytes())
print(json.dumps({{"scipy_linalg": "scipy.linalg" in sys.modules, "digest": h.hexdigest()}}))
"""


def _child(cache: str) -> dict:
    env = dict(os.environ, **{model_cache.CACHE_ENV: cache})
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _digest(t: MotorTables) -> str:
    import hashlib

    h = hashlib.sha256()
    for name in ARRAYS:
        h.update(np.ascontiguousarray(getattr(t, name)).tobytes())
    return h.hexdigest()


def _fresh(params=CAL, dt=DT, friction="stiction") -> MotorTables:
    return MotorTables(params, dt, friction)


def test_second_process_loads_without_scipy_bit_for_bit(tmp_path):
    first = _child(str(tmp_path))
    assert first["scipy_linalg"]  # built: needed scipy
    files = list(tmp_path.glob("tables-*.pkl"))
    assert len(files) == 1
    second = _child(str(tmp_path))
    assert not second["scipy_linalg"]  # loaded: no eigenproblem, no expm
    assert second["digest"] == first["digest"] == _digest(_fresh())
    assert list(tmp_path.glob("*.tmp")) == []  # nothing half-written left behind


def test_loaded_tables_step_like_fresh_ones(tmp_path, monkeypatch):
    monkeypatch.setenv(model_cache.CACHE_ENV, str(tmp_path))
    motor_tables.cache_clear()
    try:
        motor_tables(CAL, DT, "slip")  # writes
        motor_tables.cache_clear()
        loaded = motor_tables(CAL, DT, "slip")  # reads
    finally:
        motor_tables.cache_clear()
    fresh = _fresh(friction="slip")
    from piezo_env.physics.backends import get_backend

    be = get_backend("numpy")
    out = []
    for t in (loaded, fresh):
        state, cond = t.initial_state(3), t.conditions(3, load=[0.0, 2.0, 5.0])
        v = np.full((3, 8), 24.0) * np.array([1, 0, 1, 0, 0, 1, 0, 1])
        for _ in range(50):
            state, outs = be.step(t, state, v, v[:, ::-1].copy(), cond)
        out.append((state.rod_x, state.rod_v, outs.normal))
    for a, b in zip(*out, strict=True):
        np.testing.assert_array_equal(a, b)


def test_key_follows_every_input():
    law = LAWS["stiction"]
    base = model_cache.cache_key(CAL, np.array([DT]), "stiction", law)
    assert base == model_cache.cache_key(CAL, np.array([DT]), "stiction", law)
    others = [
        model_cache.cache_key(CAL.replace(preload=CAL.preload * (1 + 1e-15)), np.array([DT]),
                              "stiction", law),
        model_cache.cache_key(TABLE1, np.array([DT]), "stiction", law),
        model_cache.cache_key(CAL, np.array([12.5e-6]), "stiction", law),
        model_cache.cache_key(CAL, np.array([DT, 12.5e-6]), "stiction", law),
        model_cache.cache_key(CAL, np.array([DT]), "slip", LAWS["slip"]),
    ]
    assert len({base, *others}) == len(others) + 1


def test_damaged_file_is_rebuilt_and_replaced(tmp_path, monkeypatch):
    monkeypatch.setenv(model_cache.CACHE_ENV, str(tmp_path))
    key = model_cache.cache_key(CAL, np.array([DT]), "stiction", LAWS["stiction"])
    path = tmp_path / f"tables-{key[:40]}.pkl"
    path.write_bytes(b"\x80\x05truncated")
    built = []

    def build():
        built.append(1)
        return _fresh()

    t = model_cache.load_or_build(key, build)
    assert built == [1] and _digest(t) == _digest(_fresh())
    t2 = model_cache.load_or_build(key, build)  # the replaced file now loads
    assert built == [1] and _digest(t2) == _digest(t)


def test_wrong_key_in_file_is_not_used(tmp_path, monkeypatch):
    monkeypatch.setenv(model_cache.CACHE_ENV, str(tmp_path))
    key = model_cache.cache_key(CAL, np.array([DT]), "stiction", LAWS["stiction"])
    model_cache.load_or_build("0" * 40 + "other", lambda: "stale")
    (tmp_path / f"tables-{'0' * 40}.pkl").rename(tmp_path / f"tables-{key[:40]}.pkl")
    assert model_cache.load_or_build(key, lambda: "fresh") == "fresh"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_unwritable_folder_still_builds(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    monkeypatch.setenv(model_cache.CACHE_ENV, str(ro / "cache"))
    try:
        assert model_cache.load_or_build("k" * 64, lambda: 42) == 42
    finally:
        ro.chmod(0o700)


def test_folder_under_a_file_still_builds(tmp_path, monkeypatch):
    f = tmp_path / "file"
    f.write_text("x")
    monkeypatch.setenv(model_cache.CACHE_ENV, str(f / "cache"))
    assert model_cache.load_or_build("k" * 64, lambda: 42) == 42


@pytest.mark.parametrize("value", ["off", "0", "", "OFF"])
def test_cache_off(tmp_path, monkeypatch, value):
    monkeypatch.setenv(model_cache.CACHE_ENV, value)
    assert model_cache.cache_dir() is None
    assert model_cache.load_or_build("k" * 64, lambda: 7) == 7


def test_default_folder(monkeypatch, tmp_path):
    monkeypatch.delenv(model_cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert model_cache.cache_dir() == tmp_path / "piezo_env"


def test_bad_inputs_fail_before_any_cache_work(tmp_path, monkeypatch):
    monkeypatch.setenv(model_cache.CACHE_ENV, str(tmp_path))
    with pytest.raises(ValueError, match="friction must be one of"):
        motor_tables(CAL, DT, "nonsense")
    with pytest.raises(ValueError, match="outside the allowed range"):
        motor_tables(CAL, 1.0, "stiction")
    assert list(tmp_path.iterdir()) == []
