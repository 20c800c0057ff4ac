"""Read-only 0-d arrays for the constants of the step path.

numpy converts a Python float or int operand to an array in every operation (a few hundred
ns, which adds up on the single env's step); a 0-d array of the same value skips that and
gives the same result bit for bit (float64 arithmetic either way).
"""

from __future__ import annotations

import numpy as np

__all__ = ["const"]


def const(x, dtype=np.float64) -> np.ndarray:
    """``x`` as a read-only 0-d array of ``dtype``."""
    a = np.array(x, dtype)
    a.flags.writeable = False
    return a
