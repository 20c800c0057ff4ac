"""The piezo-sweep command line: validate the sweep file (``--dry-run`` lists its
trials), run or resume it, print the merged table. Exit status: 0 every trial finished,
1 some unfinished, 2 a bad sweep file or directory, 130 interrupted."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agents.rl.config import ConfigError
from agents.rl.sweep.checks import SweepError, _fmt
from agents.rl.sweep.merge import format_table
from agents.rl.sweep.spec import load_sweep
from agents.rl.sweep.trials import plan
from agents.rl.sweep.tune import run_sweep

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """piezo-sweep (see the :mod:`agents.rl.sweep` docstring); returns the exit status."""
    ap = argparse.ArgumentParser(
        prog="piezo-sweep", description="Sweep piezo-train runs (grid or Optuna search) on "
        "Ray Tune.", formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="The sweep file format is described in docs/sweeps.md.")
    ap.add_argument("sweep", help="sweep file (YAML), or a sweep directory with --resume")
    ap.add_argument("--out", help="sweep directory (default: the file's 'out')")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="fixed training config override of every trial")
    ap.add_argument("--address", help="Ray cluster to join: 'auto' (a cluster started with "
                    "'ray start' on this machine) or ray://host:port; default: local Ray")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    ap.add_argument("--num-cpus", type=int, help="CPUs of the local Ray (default: all)")
    ap.add_argument("--object-store-mb", type=int, default=256,
                    help="object store of the local Ray [MiB] (default 256)")
    ap.add_argument("--dry-run", action="store_true", help="validate and list the trials")
    a = ap.parse_args(argv)
    try:
        sw = load_sweep(a.sweep, out=a.out, cli_set=a.overrides)
        if a.dry_run:
            p = plan(sw, True)
            for t in p["todo"]:
                print(f"{t['name']}: {t['config']} "
                      + " ".join(f"{k}={_fmt(v)}" for k, v in t["overrides"].items()))
            for n in p["done"]:
                print(f"{n}: finished")
            if sw.search:
                print(f"search: {p['samples']} new sample(s) of "
                      + ", ".join(sw.search["space"]))
            return 0
        result = run_sweep(sw, resume=a.resume, address=a.address, num_cpus=a.num_cpus,
                           object_store_mb=a.object_store_mb)
    except (SweepError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted; continue with: piezo-sweep {a.sweep} --resume", file=sys.stderr)
        return 130
    print(format_table(result))
    print(f"-> {sw.out / 'sweep.csv'}, {sw.out / 'sweep.json'}, {sw.out / 'sweep.png'}")
    if result.get("interrupted") or result["finished"] < result["trials"]:
        print(f"{result['trials'] - result['finished']} trial(s) unfinished; continue with: "
              f"piezo-sweep {a.sweep} --resume", file=sys.stderr)
        return 130 if result.get("interrupted") else 1
    return 0
