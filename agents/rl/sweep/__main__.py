"""``python -m agents.rl.sweep``: piezo-sweep.

The entry point is imported from the package (not defined in ``__main__``), so that Ray
pickles the trainable by reference to its importable module."""

import sys

from agents.rl.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())
