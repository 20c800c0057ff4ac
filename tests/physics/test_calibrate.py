"""Calibration (piezo_env.calibrate): the stored fit, its provenance and its residuals.

Expected values: the paper's experimental lines (eq. 22, and eq. 23 with the text's
rising trend, docs/model.md#friction) and a fresh evaluation of the model at the stored values.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_env.calibrate import (
    FITTED,
    HOLDING_OVER_STALL,
    PAPER_DATA,
    STICTION_FITTED,
    fit,
    model_speeds,
)
from piezo_env.physics.params import (
    TABLE1,
    calibrated_params,
    calibration_record,
    params_from_record,
)


@pytest.fixture(scope="module")
def record():
    return calibration_record()


def test_calibrated_params_have_provenance(record):
    """The default set is named 'calibrated', carries one provenance note per fitted
    field (the slip fit's and the stiction fit's) naming the data it was fitted to,
    holds exactly the stored values, and differs from Table 1 only in the fitted fields
    (plus name/provenance)."""
    p = calibrated_params()
    assert p.name == "calibrated"
    prov = dict(p.provenance)
    stiction = record["stiction"]
    assert set(FITTED) == set(record["values"])
    assert set(STICTION_FITTED) == set(stiction["values"]) == set(stiction["fitted_to"])
    assert set(prov) == set(FITTED) | set(STICTION_FITTED)
    for f in FITTED:
        assert "eq. 22" in prov[f] and "rms residual" in prov[f]
        assert getattr(p, f) == record["values"][f]
    assert "eq. 22" in prov["stiction_stiffness"] and "stall" in prov["stiction_mu"]
    for f in STICTION_FITTED:
        assert getattr(p, f) == stiction["values"][f]
    for f in FITTED + STICTION_FITTED:
        assert getattr(p, f) != getattr(TABLE1, f)
    assert p.replace(**{f: getattr(TABLE1, f) for f in FITTED + STICTION_FITTED},
                     name=TABLE1.name) == TABLE1


def test_stiction_record_is_consistent(record):
    """The stiction fit keeps the slip fit's actuation scale and the saturation; its
    holding force is mu_c N, HOLDING_OVER_STALL times its stored stall load (1e-6), and
    its rms is that of its residuals (1e-12)."""
    st = record["stiction"]
    p = calibrated_params()
    assert st["fixed"]["actuation_scale"] == record["values"]["actuation_scale"]
    assert st["fixed"]["stiction_mu_max"] == p.stiction_mu_max
    assert st["holding_force_n"] == pytest.approx(p.stiction_mu * p.preload, rel=1e-12)
    assert st["holding_over_stall"] == pytest.approx(HOLDING_OVER_STALL, rel=1e-6)
    r = np.concatenate([st["residuals_mm_per_s"]["lift"], st["residuals_mm_per_s"]["lower"]])
    assert st["rms_residual_mm_per_s"] == pytest.approx(np.sqrt(np.mean(r**2)), abs=1e-12)


def test_stored_data_are_the_paper_lines(record):
    """The stored data are eq. 22 (lift: 5.072 - 0.64 L0 mm/s) and eq. 23 with the text's
    trend (lower: 5.223 + 0.49 L0 mm/s) at L0 = 0..7 N, to 1e-12 m/s."""
    d = record["data"]
    loads = np.arange(8.0)
    np.testing.assert_allclose(d["lift_load"], loads)
    np.testing.assert_allclose(d["lower_load"], loads)
    np.testing.assert_allclose(d["lift_speed"], (5.072 - 0.64 * loads) * 1e-3, atol=1e-12)
    np.testing.assert_allclose(d["lower_speed"], (5.223 + 0.49 * loads) * 1e-3, atol=1e-12)
    np.testing.assert_allclose(d["lift_speed"], PAPER_DATA.lift_speed, atol=1e-15)
    np.testing.assert_allclose(d["lower_speed"], PAPER_DATA.lower_speed, atol=1e-15)


def test_stored_rms_matches_residuals(record):
    """rms_residual_mm_per_s is the rms of the stored residuals (1e-12)."""
    r = np.concatenate([record["residuals_mm_per_s"]["lift"],
                        record["residuals_mm_per_s"]["lower"]])
    assert record["rms_residual_mm_per_s"] == pytest.approx(np.sqrt(np.mean(r**2)), abs=1e-12)


def test_stored_residuals_match_fresh_model(record):
    """A fresh model_speeds at the stored values and step reproduces the stored residuals
    (model - data) within 0.02 mm/s at every load, lifting and lowering. Fails when the
    physics changed after the fit: then refit (python -m piezo_env.calibrate --write)."""
    p = calibrated_params()
    lift, lower = model_speeds(p, PAPER_DATA, dt=record["dt_s"], friction="slip")  # its fit
    res_lift = (lift - np.array(PAPER_DATA.lift_speed)) * 1e3
    res_lower = (lower - np.array(PAPER_DATA.lower_speed)) * 1e3
    np.testing.assert_allclose(res_lift, record["residuals_mm_per_s"]["lift"], atol=0.02)
    np.testing.assert_allclose(res_lower, record["residuals_mm_per_s"]["lower"], atol=0.02)


def test_params_from_record_roundtrip(record):
    """params_from_record on the stored record gives calibrated_params() (equality of
    all compared fields)."""
    assert params_from_record(record) == calibrated_params()


@pytest.mark.slow
def test_full_refit_reproduces_stored_fit(record):
    """A full least-squares refit from Table 1 (slow: ~100 model evaluations) lands on
    the stored values within 1 % and an rms residual no worse than stored + 0.005 mm/s."""
    rec = fit(PAPER_DATA, TABLE1, dt=record["dt_s"])
    for f in FITTED:
        assert rec["values"][f] == pytest.approx(record["values"][f], rel=0.01)
    assert rec["rms_residual_mm_per_s"] <= record["rms_residual_mm_per_s"] + 0.005
