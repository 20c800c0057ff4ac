"""piezo-eval's cold start: the wall time of one ``piezo-eval RUN`` with an empty baseline
cache (every baseline drive tuned and optimised from scratch, then the policy evaluated),
once per physics backend on the same run directory.

Run: python benchmarks/bench_eval.py [--run RUN_DIR] [--backend numpy,numba]
[--eval-args "--loads 0:6:4 --seeds 2"] [--json PATH]

Without ``--run`` a tiny run is trained first (``configs/ppo_quick.yaml``, 2048 steps,
slip law, not timed): the sweep's cost does not depend on how well the policy learned.
Each backend's evaluation runs in a fresh interpreter with its own empty baseline cache
(``PIEZO_BASELINE_CACHE``) and output folder, the default backend set before piezo_env's
config is imported, so the policy's evaluation envs and every open-loop batch use it.
The numba compile cache on disk is warm (run the test suite or any env once before);
the first compile is not part of the figure. Prints the times and the ratio; no
assertions.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import sys
import piezo_env.physics.backends as backends
backends.DEFAULT_BACKEND = {backend!r}
from agents.evaluation.evaluate import main
main({argv!r})
"""


def _train_tiny(folder: Path) -> Path:
    run = folder / "tiny_run"
    subprocess.run([sys.executable, "-m", "agents.rl.train", "--config",
                    str(ROOT / "configs" / "ppo_quick.yaml"), "--set", "total_timesteps=2048",
                    "--set", "env.friction=slip", "--out", str(run)],
                   check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return run


def time_eval(run: Path, backend: str, eval_args: list[str], folder: Path) -> float:
    """Seconds of one cold piezo-eval of ``run`` with the ``backend`` default."""
    out = folder / f"eval_{backend}"
    cache = folder / f"cache_{backend}"
    argv = [str(run), "--out", str(out), "--no-plots", *eval_args]
    env = dict(os.environ, PIEZO_BASELINE_CACHE=str(cache), OPENBLAS_NUM_THREADS="1")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _CHILD.format(backend=backend, argv=argv)],
                   check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, help="run directory (default: train a tiny one)")
    p.add_argument("--backend", default="numpy,numba")
    p.add_argument("--eval-args", default="", help="extra piezo-eval arguments, one string")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    backends = [b for b in args.backend.split(",") if b]
    with tempfile.TemporaryDirectory(prefix="bench_eval_") as tmp:
        folder = Path(tmp)
        run = Path(args.run) if args.run else _train_tiny(folder)
        times = {}
        for b in backends:
            times[b] = time_eval(run, b, shlex.split(args.eval_args), folder)
            print(f"piezo-eval, cold baseline cache, {b} backend: {times[b]:.1f} s", flush=True)
    result = {"run": str(args.run or "tiny ppo_quick run"), "eval_args": args.eval_args,
              "seconds": times}
    if "numpy" in times and "numba" in times:
        result["numpy_over_numba"] = times["numpy"] / times["numba"]
        print(f"numba is {result['numpy_over_numba']:.2f} x faster than numpy")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
