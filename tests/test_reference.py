"""The restructured code against reference outputs stored before the restructuring.

``tests/reference/reference.npz`` was written by ``tests/reference/make_reference.py`` on the
commit before the core was cut into config, tasks, driver, kernel, backends and rollout.
Each comparison is to 1e-12 relative (the arithmetic is the same; only the order of a few
sums may differ), with an absolute floor far below any physical scale of the field.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "reference"))
import make_reference as ref  # noqa: E402

REF = np.load(Path(__file__).parent / "reference" / "reference.npz")
RTOL = 1e-12


def _close(key: str, got, atol: float = 1e-300):
    want = REF[key]
    got = np.asarray(got, float)
    assert got.shape == want.shape, f"{key}: shape {got.shape} != {want.shape}"
    scale = np.max(np.abs(want)) if want.size else 0.0
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=max(atol, 1e-13 * scale),
                               err_msg=key)


@pytest.mark.parametrize("case", list(ref.ENV_CASES))
def test_env_trajectories_match_the_reference(case):
    spec = ref.ENV_CASES[case]
    for seed in ref.SEEDS:
        got = ref.env_case(spec["kwargs"], spec["steps"], seed)
        prefix = f"env_{case}_{seed}_"
        stored = {k[len(prefix):] for k in REF.files if k.startswith(prefix)}
        assert stored <= set(got), f"{case}: missing {stored - set(got)}"
        for k in stored:
            _close(prefix + k, got[k])


def test_simulate_outputs_match_the_reference():
    got = ref.simulate_cases()
    for k, v in got.items():
        _close(k, v)


@pytest.mark.parametrize("direction", ["lift", "lower"])
def test_baseline_drives_give_the_reference_speeds(direction):
    """The drives a quick sweep found before the restructuring, evaluated now, run at the
    stored speeds, powers and slew use."""
    from agents.openloop import baselines as bl
    from piezo_env.physics.params import calibrated_params

    drives = json.loads(str(REF[f"baseline_{direction}_drives"]))
    s = bl.SweepSettings(loads=ref.LOADS, direction=direction, budget=bl.Budget.quick(),
                         friction="slip")
    p = calibrated_params()
    specs = [bl.DriveSpec.from_dict(d) for n in bl.BASELINES for d in drives[n]]
    loads = np.tile(ref.LOADS, len(bl.BASELINES))
    res = bl._evaluate_specs(p, specs, loads, s, duration=s.duration,
                             measure_from=s.measure_from)
    rows = bl.metrics_rows(res, loads, s.limits, s.limits.slew_rate(p))
    n = len(ref.LOADS)
    for key in ("speed_mm_s", "electrical_power_w", "current_limit_use"):
        got = np.array([r[key] for r in rows]).reshape(len(bl.BASELINES), n)
        _close(f"baseline_{direction}_{key}", got)
