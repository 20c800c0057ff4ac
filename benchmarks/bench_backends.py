"""Physics backends side by side: numpy (reference) and numba (compiled), same run.

Run: python benchmarks/bench_backends.py [--json PATH] [--seconds S] [--repeats R]. Prints
three tables; no assertions. Set OPENBLAS_NUM_THREADS=1 for the numpy rows (its small
matrix products lose to threaded BLAS on a shared machine); numba uses its default thread
count. The two backends are measured in turn (numpy, numba, numpy, ...) for ``--repeats``
rounds and the best round counts (on a shared machine, the least disturbed one).

* simulate-style runs: the paper trapezoid through ``backend.run`` in chunks of
  ``CHUNK_STEPS`` steps (as :func:`~piezo_env.physics.simulate.simulate`), 1, 64, 256 and
  1024 motors, the default friction law, slip and LuGre: simulated seconds per wall second
  (and x motors), us per motor-step, and numba / numpy;
* the single env ``gym.make('PiezoLegs-v0', backend=...)``: env steps per second;
* start-up of a fresh process: import, ``gym.make``, reset and the first step (one motor,
  the serial kernel), then the first 1024-motor run of 32 steps (the parallel kernel: runs
  under numba_backend.PARALLEL_MIN_WORK motor-steps stay serial), with an empty
  numba cache (cold: everything compiles) and again with the cache just written. The
  cache goes to a temporary ``NUMBA_CACHE_DIR``, so the package's own is left alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import bench_physics  # the script beside this one (its directory is on sys.path)

from piezo_env.physics import DEFAULT_DT
from piezo_env.physics.friction import DEFAULT_FRICTION


def _run_case(backend: str, n_motors: int, sim_time: float, friction: str = DEFAULT_FRICTION,
              dt: float = DEFAULT_DT):
    """(a callable timing one run of sim_time, its row without the timing); the case is
    bench_physics's (``run`` in chunks)."""
    go, n = bench_physics._run_case(backend, n_motors, sim_time, friction, dt)

    def timed():
        t0 = time.perf_counter()
        go()
        return time.perf_counter() - t0

    return timed, {"backend": backend, "n_motors": n_motors, "friction": friction,
                   "steps": n, "sim_s": sim_time}


def bench_runs(n_motors: int, sim_time: float, friction: str, repeats: int) -> list[dict]:
    """The numpy and numba rows of one case (numba: 10 x the simulated time), in turn for
    ``repeats`` rounds, best round each."""
    cases = [_run_case(b, n_motors, sim_time if b == "numpy" else 10 * sim_time, friction)
             for b in ("numpy", "numba")]
    best = [float("inf")] * len(cases)
    for _ in range(repeats):
        for k, (timed, _) in enumerate(cases):
            best[k] = min(best[k], timed())
    rows = []
    for wall, (_, row) in zip(best, cases, strict=True):
        n, sim = row["steps"], row["sim_s"]
        rows.append(dict(row, wall_s=wall, sim_s_per_wall_s=sim / wall,
                         motor_sim_s_per_wall_s=n_motors * sim / wall,
                         us_per_step=wall / n * 1e6,
                         us_per_motor_step=wall / n / n_motors * 1e6))
    return rows


def bench_envs(seconds: float, repeats: int) -> list[dict]:
    """The single env on numpy and numba in turn, ``repeats`` rounds of seconds / repeats
    each; the best round counts."""
    import gymnasium as gym

    import piezo_env  # noqa: F401

    envs, acts = {}, {}
    for b in ("numpy", "numba"):
        env = envs[b] = gym.make("PiezoLegs-v0", backend=b)
        env.reset(seed=0)
        env.action_space.seed(0)
        acts[b] = [env.action_space.sample() for _ in range(1024)]
        for a in acts[b][:50]:
            env.step(a)
    best = dict.fromkeys(envs, 0.0)
    for _ in range(repeats):
        for b, env in envs.items():
            n, t0 = 0, time.perf_counter()
            while True:
                for _ in range(256):
                    _, _, te, tr, _ = env.step(acts[b][n & 1023])
                    n += 1
                    if te or tr:
                        env.reset()
                wall = time.perf_counter() - t0
                if wall >= seconds / repeats:
                    break
            best[b] = max(best[b], n / wall)
    for env in envs.values():
        env.close()
    return [{"backend": b, "steps_per_s": r, "us_per_step": 1e6 / r} for b, r in best.items()]


_STARTUP = r"""
import time
t0 = time.perf_counter()
import gymnasium as gym, numpy as np
import piezo_env
env = gym.make("PiezoLegs-v0", backend=BACKEND)
env.reset(seed=0)
env.step(env.action_space.sample())
t1 = time.perf_counter()
from piezo_env.physics import motor_tables, DEFAULT_DT
from piezo_env.physics.backends import get_backend
from piezo_env.physics.params import calibrated_params
m = motor_tables(calibrated_params(), DEFAULT_DT)
get_backend(BACKEND).run(m, m.initial_state(1024), np.zeros((33, 1024, 8)),
                         m.conditions(1024))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def bench_startup(backend: str, cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _STARTUP.replace("BACKEND", repr(backend))],
                         env=env, capture_output=True, text=True, check=True)
    total = time.perf_counter() - t0
    first, batch = (float(x) for x in out.stdout.split())
    return {"first_step_s": first, "first_1024_run_s": batch, "process_s": total}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--seconds", type=float, default=3.0, help="per env row")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved rounds per row")
    args = ap.parse_args(argv)
    reps = max(1, args.repeats)
    res: dict = {"machine": platform.processor() or platform.machine(),
                 "cpus": os.cpu_count()}

    rows = []
    for friction in dict.fromkeys((DEFAULT_FRICTION, "slip", "lugre")):
        for m, sim in ((1, 0.05), (64, 0.005), (256, 0.002), (1024, 0.002)):
            rows += bench_runs(m, sim, friction, reps)
    res["run"] = rows
    print(f"load average: {tuple(round(x, 2) for x in os.getloadavg())}; best of {reps} "
          "interleaved rounds")
    print(f"{'backend':>8} {'friction':>8} {'motors':>7} {'us/step':>10} {'us/motor-step':>14} "
          f"{'sim s/wall s':>13} {'x motors':>10}")
    for r in rows:
        print(f"{r['backend']:>8} {r['friction']:>8} {r['n_motors']:>7} "
              f"{r['us_per_step']:>10.2f} {r['us_per_motor_step']:>14.4f} "
              f"{r['sim_s_per_wall_s']:>13.4f} {r['motor_sim_s_per_wall_s']:>10.3f}")
    for i in range(0, len(rows), 2):
        a, b = rows[i], rows[i + 1]
        print(f"numba / numpy, {a['friction']}, {a['n_motors']} motors: "
              f"{b['sim_s_per_wall_s'] / a['sim_s_per_wall_s']:.1f}x")

    envs = bench_envs(args.seconds, reps)
    res["env"] = envs
    print(f"\n{'backend':>8} {'env steps/s':>12} {'us/step':>9}")
    for r in envs:
        print(f"{r['backend']:>8} {r['steps_per_s']:>12.0f} {r['us_per_step']:>9.1f}")

    with tempfile.TemporaryDirectory() as d:
        cold = bench_startup("numba", d)
        warm = bench_startup("numba", d)
    ref = bench_startup("numpy", tempfile.gettempdir())
    res["startup"] = {"numba_cold": cold, "numba_cached": warm, "numpy": ref}
    print(f"\n{'start-up':>14} {'to 1st step s':>14} {'1st 1024 run s':>15} {'process s':>10}")
    for k, r in res["startup"].items():
        print(f"{k:>14} {r['first_step_s']:>14.2f} {r['first_1024_run_s']:>15.2f} "
              f"{r['process_s']:>10.2f}")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
