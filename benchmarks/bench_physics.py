"""Physics-core speed: simulated seconds per wall-clock second, 1 motor and 1024 batched.

Run: python benchmarks/bench_physics.py [--json PATH]. Prints a table; no assertions.
The reference is the drive itself: real time = 1 simulated second per second.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from piezo_env.physics import DEFAULT_DT, Trapezoid, motor_tables
from piezo_env.physics.backends.numpy_backend import step
from piezo_env.physics.friction import DEFAULT_FRICTION
from piezo_env.physics.params import calibrated_params


def bench(n_motors: int, sim_time: float, dt: float = DEFAULT_DT, friction: str = DEFAULT_FRICTION):
    model = motor_tables(calibrated_params(), dt, friction)
    cond = model.conditions(n_motors, load=np.linspace(0, 6, n_motors))
    state = model.initial_state(n_motors)
    drive = Trapezoid()
    n = int(round(sim_time / dt))
    volts = drive.electrodes(np.arange(n + 1) * dt)  # (n+1, 8), same for all motors
    v = np.broadcast_to(volts[:, None, :], (n + 1, n_motors, 8))
    t0 = time.perf_counter()
    for k in range(n):
        state, _ = step(model, state, v[k], v[k + 1], cond)
    wall = time.perf_counter() - t0
    return {
        "n_motors": n_motors,
        "friction": friction,
        "dt_s": dt,
        "steps": n,
        "wall_s": wall,
        "sim_s_per_wall_s": sim_time / wall,
        "motor_sim_s_per_wall_s": n_motors * sim_time / wall,
        "us_per_step": wall / n * 1e6,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    rows = [bench(1, 0.02), bench(1024, 0.002), bench(1, 0.02, friction="lugre")]
    print(f"{'motors':>7} {'friction':>8} {'us/step':>9} {'sim s/wall s':>13} {'x motors':>10}")
    for r in rows:
        print(f"{r['n_motors']:>7} {r['friction']:>8} {r['us_per_step']:>9.1f} "
              f"{r['sim_s_per_wall_s']:>13.4f} {r['motor_sim_s_per_wall_s']:>10.3f}")
    ratio = rows[1]["motor_sim_s_per_wall_s"] / rows[0]["motor_sim_s_per_wall_s"]
    print(f"batching gain (1024 vs 1, motor-seconds per wall second): {ratio:.1f}x")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump({"machine": platform.processor() or platform.machine(), "rows": rows,
                       "batching_gain": ratio}, f, indent=2)


if __name__ == "__main__":
    main()
