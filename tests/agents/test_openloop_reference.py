"""The open-loop baselines' sweep against the drives it found before it was cut into modules.

``tests/reference/reference.npz`` holds ``baseline_lift_drives``: the JSON drives of every
baseline that a quick-budget lifting sweep at the reference loads found (written by
``tests/reference/make_reference.py``). The sweep now must find the same drives, every
number to 1e-12 relative: the same random draws, scipy calls and options, the same
candidates and selections.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from agents.openloop import baselines as bl
from piezo_env.physics.params import calibrated_params

REF = np.load(Path(__file__).parents[1] / "reference" / "reference.npz")
LOADS = (0.0, 2.0, 4.0, 6.0)
RTOL = 1e-12


def _assert_same(got, want, where: str = "") -> None:
    """Equal structure and strings; numbers to RTOL relative."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), where
        for k in want:
            _assert_same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_same(g, w, f"{where}[{i}]")
    elif isinstance(want, (int, float)) and not isinstance(want, bool):
        assert isinstance(got, (int, float)), where
        assert math.isclose(got, want, rel_tol=RTOL, abs_tol=0.0) or got == want, \
            f"{where}: {got!r} != {want!r}"
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def test_quick_lift_sweep_finds_the_reference_drives():
    want = json.loads(str(REF["baseline_lift_drives"]))
    s = bl.SweepSettings(loads=LOADS, direction="lift", budget=bl.Budget.quick(),
                         friction="slip")  # the reference was written under the slip law
    data = bl.compute_sweep(calibrated_params(), s, log=lambda *a: None)
    assert list(data["baselines"]) == list(bl.BASELINES) == list(want)
    got = {name: [r["drive"] for r in rows] for name, rows in data["baselines"].items()}
    _assert_same(got, want, "drives")
