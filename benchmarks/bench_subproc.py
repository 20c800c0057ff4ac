"""Start-up of SB3 SubprocVecEnv workers: the time until 8 fresh processes, each building a
``gym.make("PiezoLegs-v0")`` env, return their first reset observation.

Run: python benchmarks/bench_subproc.py [--workers 8] [--start-method forkserver|spawn]
[--repeats 1] [--json PATH]. Prints one line per repeat and the median; no assertions.

Each worker is a new interpreter (``forkserver`` or ``spawn``: nothing is inherited from the
parent but the environment variables), so the figure is what a training script pays when
it starts: importing numpy, gymnasium and piezo_env in every worker, then building the
precomputed motor model, then the first reset, with the workers sharing the machine's
cores. The BLAS thread variables (OPENBLAS/OMP/MKL/OPENMP_NUM_THREADS, ...) are removed
from the environment before the workers start, so each worker sees the library defaults
(one BLAS thread per core), as a user who sets nothing does.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS", "BLIS_NUM_THREADS")
REMOVED = {v: os.environ.pop(v) for v in BLAS_VARS if v in os.environ}  # before numpy loads

import numpy as np  # noqa: E402


def make_env():
    """A worker's env, as a user's ``make_env`` for SubprocVecEnv writes it."""
    import gymnasium as gym

    import piezo_env  # noqa: F401  (registers the ids)

    return gym.make("PiezoLegs-v0")


def time_start(workers: int, start_method: str) -> float:
    """Seconds from creating the SubprocVecEnv to its first reset's observations."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    t0 = time.perf_counter()
    venv = SubprocVecEnv([make_env] * workers, start_method=start_method)
    try:
        obs = venv.reset()
        elapsed = time.perf_counter() - t0
        assert obs.shape[0] == workers and np.isfinite(obs).all()
    finally:
        venv.close()
    return elapsed


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=8)
    p.add_argument("--start-method", choices=("forkserver", "spawn"), default="forkserver")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--json", default=None, help="write the result to this file")
    args = p.parse_args(argv)
    times = []
    for k in range(args.repeats):
        t = time_start(args.workers, args.start_method)
        times.append(t)
        print(f"repeat {k + 1}: {args.workers} SubprocVecEnv workers ({args.start_method}) "
              f"to the first reset: {t:.2f} s", flush=True)
    result = {
        "workers": args.workers,
        "start_method": args.start_method,
        "seconds": times,
        "median_s": statistics.median(times),
        "blas_vars_removed": sorted(REMOVED),
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
        "machine": platform.machine(),
    }
    print(f"median: {result['median_s']:.2f} s for {args.workers} workers "
          f"({os.cpu_count()} CPUs, no BLAS thread variable set)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
