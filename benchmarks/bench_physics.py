"""Physics-core speed: simulated seconds per wall-clock second, 1 motor and 1024 batched.

Run: python benchmarks/bench_physics.py [--json PATH] [--backend numpy,numba] [--repeats R].
Prints a table; no assertions. The reference is the drive itself: real time = 1 simulated
second per second. Every row is measured for each backend named in ``--backend``, side by
side in the same run, and the ratios to the first backend are printed:

* ``run``: the paper trapezoid through the backend's ``run`` in chunks of ``CHUNK_STEPS``
  steps (as :func:`~piezo_env.physics.simulate.simulate` does), without recording;
* ``simulate``: :func:`~piezo_env.physics.simulate.simulate` itself (voltages built per
  chunk, every 10th step recorded), 1024 motors.

Timing: ``--repeats`` rounds, each running every backend once in turn (numpy, numba,
numpy, ...); the best round counts (on a shared machine the least disturbed one). The
compiled backend runs 10 x the simulated time of numpy's rows (similar wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from piezo_env.physics import DEFAULT_DT, Trapezoid, motor_tables, simulate
from piezo_env.physics.backends import available_backends, get_backend
from piezo_env.physics.friction import DEFAULT_FRICTION
from piezo_env.physics.params import calibrated_params
from piezo_env.physics.rollout import CHUNK_STEPS

# (kind, motors, simulated time of the numpy rows [s], friction): the default law at 1, 64,
# 256 and 1024 motors and through simulate(); the slip and LuGre laws at 1 and 1024
ROWS = (("run", 1, 0.02, DEFAULT_FRICTION), ("run", 64, 0.005, DEFAULT_FRICTION),
        ("run", 256, 0.002, DEFAULT_FRICTION), ("run", 1024, 0.002, DEFAULT_FRICTION),
        ("simulate", 1024, 0.002, DEFAULT_FRICTION),
        *((("run", 1, 0.02, "slip"), ("run", 1024, 0.002, "slip"))
          if DEFAULT_FRICTION != "slip" else ()),
        ("run", 1, 0.02, "lugre"), ("run", 1024, 0.001, "lugre"))
SPEEDUP = {"numba": 10.0}  # simulated time of a backend's rows, x numpy's


def _run_case(backend: str, n_motors: int, sim_time: float, friction: str, dt: float):
    """A callable running sim_time of n_motors on backend (``run`` in chunks)."""
    be = get_backend(backend)
    model = motor_tables(calibrated_params(), dt, friction)
    cond = model.conditions(n_motors, load=np.linspace(0, 6, n_motors))
    state0 = model.initial_state(n_motors)
    n = int(round(sim_time / dt))
    volts = Trapezoid().electrodes(np.arange(n + 1) * dt)
    chunks = [np.ascontiguousarray(np.broadcast_to(volts[k:k + CHUNK_STEPS + 1, None],
                                                   (min(CHUNK_STEPS, n - k) + 1, n_motors, 8)))
              for k in range(0, n, CHUNK_STEPS)]
    be.run(model, state0, chunks[0][:3], cond)  # compiled (or loaded) before timing

    def go():
        state = state0
        for v in chunks:
            state = be.run(model, state, v, cond).state

    return go, n


def _simulate_case(backend: str, n_motors: int, sim_time: float, friction: str, dt: float):
    n = int(round(sim_time / dt))
    loads = np.linspace(0, 6, n_motors)
    simulate("calibrated", load=loads, duration=2 * dt, dt=dt, friction=friction,
             backend=backend)  # compiled before timing

    def go():
        simulate("calibrated", load=loads, duration=sim_time, dt=dt, friction=friction,
                 record_every=10, backend=backend)

    return go, n


def bench(kind: str, n_motors: int, sim_time: float, friction: str, backends, repeats: int,
          dt: float = DEFAULT_DT) -> dict:
    """{backend: row} for one case, backends interleaved, best of ``repeats`` rounds."""
    make = _run_case if kind == "run" else _simulate_case
    cases = {b: make(b, n_motors, sim_time * SPEEDUP.get(b, 1.0), friction, dt)
             for b in backends}
    best = {b: float("inf") for b in backends}
    for _ in range(repeats):
        for b, (go, _) in cases.items():
            t0 = time.perf_counter()
            go()
            best[b] = min(best[b], time.perf_counter() - t0)
    out = {}
    for b, (_, n) in cases.items():
        wall, sim = best[b], n * dt
        out[b] = {"kind": kind, "backend": b, "n_motors": n_motors, "friction": friction,
                  "dt_s": dt, "steps": n, "wall_s": wall, "sim_s_per_wall_s": sim / wall,
                  "motor_sim_s_per_wall_s": n_motors * sim / wall,
                  "us_per_step": wall / n * 1e6, "us_per_motor_step": wall / n / n_motors * 1e6}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--backend", default="numpy,numba",
                    help="physics backends, comma-separated (default: numpy,numba)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved rounds per row")
    args = ap.parse_args(argv)
    have = available_backends()
    backends = [b for b in dict.fromkeys(x.strip() for x in args.backend.split(",")) if b]
    for b in [b for b in backends if b not in have]:
        print(f"backend {b!r} is not available here (have {have}); skipped")
    backends = [b for b in backends if b in have]
    if not backends:
        raise SystemExit(f"no backend to measure (have {have})")
    ref = backends[0]
    results = [bench(*row, backends, max(1, args.repeats)) for row in ROWS]
    print(f"load average: {tuple(round(x, 2) for x in os.getloadavg())}; "
          f"best of {args.repeats} interleaved rounds")
    print(f"{'kind':>8} {'motors':>7} {'friction':>8} {'backend':>8} {'us/step':>10} "
          f"{'us/motor-step':>14} {'sim s/wall s':>13} {'x motors':>10} {'ratio':>8}")
    for res in results:
        for b, r in res.items():
            ratio = "" if b == ref else \
                f"x{r['motor_sim_s_per_wall_s'] / res[ref]['motor_sim_s_per_wall_s']:.2f}"
            print(f"{r['kind']:>8} {r['n_motors']:>7} {r['friction']:>8} {b:>8} "
                  f"{r['us_per_step']:>10.2f} {r['us_per_motor_step']:>14.4f} "
                  f"{r['sim_s_per_wall_s']:>13.4f} {r['motor_sim_s_per_wall_s']:>10.3f} "
                  f"{ratio:>8}")
    gains = {}
    for b in backends:
        one, many = (next(r[b] for r in results if r[b]["kind"] == "run"
                          and r[b]["n_motors"] == n and r[b]["friction"] == DEFAULT_FRICTION)
                     for n in (1, 1024))
        gains[b] = many["motor_sim_s_per_wall_s"] / one["motor_sim_s_per_wall_s"]
        print(f"[{b}] batching gain ({DEFAULT_FRICTION}, 1024 vs 1, motor-seconds per wall s): "
              f"{gains[b]:.1f}x")
    if len(backends) > 1:
        print(f"ratios to {ref} (motor-simulated seconds per wall second, same run):")
        for res in results:
            r0 = res[ref]
            print(f"  {r0['kind']:>8} {r0['n_motors']:>5} motors {r0['friction']:>6}: " + ", ".join(
                f"{b} x{res[b]['motor_sim_s_per_wall_s'] / r0['motor_sim_s_per_wall_s']:.2f}"
                for b in backends[1:]))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump({"machine": platform.processor() or platform.machine(),
                       "cpus": os.cpu_count(), "load_average": os.getloadavg(),
                       "backends": backends, "rows": [r for res in results for r in
                                                      res.values()],
                       "batching_gain": gains}, f, indent=2)


if __name__ == "__main__":
    main()
