"""The stall search: stall loads measured at the stall, against curves whose zero crossing
is known in closed form, and in piezo-eval's results."""

from __future__ import annotations

import json

import pytest

from agents.evaluation import stall
from agents.evaluation.evaluate import main


def test_crossing_of_known_curves():
    # a straight line through zero at 2.5 N: the interpolation is exact
    assert stall.crossing([0, 1, 2, 3], [5.0, 3.0, 1.0, -1.0]) == pytest.approx(2.5, abs=1e-12)
    # unsorted input is sorted by load first
    assert stall.crossing([3, 0, 2, 1], [-1.0, 5.0, 1.0, 3.0]) == pytest.approx(2.5, abs=1e-12)
    assert stall.crossing([1, 2], [-0.5, -1.0]) == 1.0  # stalled already at the lightest
    assert stall.crossing([1, 2], [0.5, 0.1]) is None  # never stalls


def _curve(ls: float, start: float):
    """v(L) = (ls - L) (1 + 0.5 (L - start)) [mm/s]: positive above ``start`` up to its root
    ``ls``, concave (v'' = -1 per N^2), like a speed-load curve bending down to the stall."""
    return lambda x: (ls - x) * (1.0 + 0.5 * (x - start))


def test_search_finds_known_stall_loads():
    start = 7.0
    calls: dict[str, list[list[float]]] = {"a": [], "b": []}
    curves = {"fast": _curve(11.537, start), "slow": _curve(8.24, start),
              "strong": _curve(14.05, start)}

    def group(tag, names):
        def evaluate(loads):
            calls[tag].append(list(loads))
            return {n: [curves[n](x) for x in loads] for n in names}
        return stall.Group(tuple(names), evaluate)

    res = stall.search([group("a", ["fast", "slow"]), group("b", ["strong"])], start,
                       log=lambda *a: None)
    # Linear interpolation over a 0.1 N bracket of a curve with |v''| = 1 and slope
    # |v'| = 1 + 0.5 (ls - 7) >= 1.62 at the roots errs by at most
    # |v''| h^2 / (8 |v'|) = 7.7e-4 N.
    for name, ls in (("fast", 11.537), ("slow", 8.24), ("strong", 14.05)):
        r = res[name]
        assert r["stall_load_n"] == pytest.approx(ls, abs=7.7e-4)
        assert min(r["loads_n"]) <= ls <= max(r["loads_n"])
        assert max(r["loads_n"]) - min(r["loads_n"]) == pytest.approx(stall.STALL_STEP)
    # coarse loads 1 N apart above the sweep, in chunks of four; "fast" still lifts at
    # 11 N, so group "a" needs the second chunk, as "strong" (group "b") does
    assert calls["a"][0] == [8.0, 9.0, 10.0, 11.0] and calls["a"][1] == [12.0, 13.0, 14.0,
                                                                          15.0]
    assert calls["b"][:2] == calls["a"][:2]
    coarse_a = [c for c in calls["a"] if len(c) == stall.CHUNK]
    assert len(coarse_a) == 2
    # one fine sweep per bracket, 0.1 N apart: [8, 9] for slow, [11, 12] for fast
    fine_a = sorted(c[0] for c in calls["a"] if len(c) == 11)
    assert fine_a == [8.0, 11.0]


def test_search_reports_a_drive_that_never_stalls():
    g = stall.Group(("strong",), lambda loads: {"strong": [1.0 for _ in loads]})
    res = stall.search([g], 7.0, max_load=12.0, log=lambda *a: None)
    assert res["strong"]["stall_load_n"] is None
    assert res["strong"]["loads_n"] == [8.0, 9.0, 10.0, 11.0, 12.0]


@pytest.mark.parametrize("kw, field", [({"step": 0.0}, "step"), ({"fine": 2.0}, "fine"),
                                       ({"start": float("nan")}, "start")])
def test_search_refuses_bad_steps(kw, field):
    args = {"start": 7.0, **kw}
    start = args.pop("start")
    with pytest.raises(ValueError, match=field):
        stall.search([], start, **args)


def test_eval_measures_the_stall_above_the_sweep(trained_run, tmp_path):
    out = tmp_path / "eval"
    assert main([str(trained_run), "--loads", "0,4", "--seeds", "1", "--out", str(out),
                 "--quick-baselines", "--no-plots", "--direction", "lift"]) == 0
    res = json.loads((out / "results.json").read_text())
    summ = res["summary"]["lift"]
    searched = res["stall_search"]
    # the tuned trapezoid still lifts at 4 N on the calibrated motor: searched above it
    assert "tuned" in searched and summ["tuned"]["stall_source"] == "search"
    for name, s in searched.items():
        assert summ[name]["stall_load_n"] == pytest.approx(s["stall_load_n"])
        assert not summ[name]["stall_extrapolated"]
        assert s["stall_load_n"] == pytest.approx(stall.crossing(s["loads_n"],
                                                                 s["speeds_mm_s"]))
        assert s["stall_load_n"] > 4.0
    rows = [r for r in res["rows"] if r["drive"] == "tuned"]
    assert all(r["stall_load_n"] == pytest.approx(summ["tuned"]["stall_load_n"]) for r in rows)
    # a drive that stops inside the sweep keeps the sweep's interpolation
    for name, s in summ.items():
        if name not in searched:
            assert s["stall_source"] == "sweep" and s["stall_load_n"] <= 4.0


def test_a_fine_sweep_that_misses_the_zero_is_widened():
    # a baseline tuned anew at each sweep's loads: the coarse sweeps see the root at
    # 11.5 N, every fine sweep (more than four loads) at 12.3 N
    seen = []

    def evaluate(loads):
        seen.append(list(loads))
        f = _curve(12.3 if len(loads) > stall.CHUNK else 11.5, 7.0)
        return {"tuned": [f(x) for x in loads]}

    res = stall.search([stall.Group(("tuned",), evaluate)], 7.0, log=lambda *a: None)
    assert seen[:2] == [[8.0, 9.0, 10.0, 11.0], [12.0, 13.0, 14.0, 15.0]]  # coarse
    assert seen[2][0] == 11.0 and seen[2][-1] == 12.0  # the bracket of the coarse sweep
    assert seen[3][0] == 11.0 and seen[3][-1] == 13.0  # widened by one step, one sweep
    assert len(seen) == 4
    assert res["tuned"]["stall_load_n"] == pytest.approx(12.3, abs=7.7e-4)
    assert res["tuned"]["loads_n"] == seen[3]
