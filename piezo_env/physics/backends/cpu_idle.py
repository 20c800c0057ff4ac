"""Whether the machine's other processes leave a core idle (for the numba backend's choice
between its serial and its parallel kernel).

Measured from /proc/stat (the machine's busy CPU time) minus /proc/self/stat (this
process's, every thread), over the last :data:`IDLE_CHECK_PERIOD`: this process's own
threads are not counted, so running in parallel does not turn itself off. Where /proc is
missing, or there is a single CPU, the answer is always no.
"""

from __future__ import annotations

import os
import time

__all__ = ["IDLE_CHECK_PERIOD", "cores_idle", "machine_busy"]

IDLE_CHECK_PERIOD = 0.5
"""How often the idle-core measurement is renewed [s]."""

_IDLE = {"t": -1e9, "busy": None, "idle": False}


def machine_busy() -> tuple[float, float] | None:
    """(wall clock [s], CPU seconds used by the other processes of the machine so far),
    from /proc (None where it is not available)."""
    try:
        with open("/proc/stat", "rb") as fh:
            fields = fh.readline().split()[1:]
        with open("/proc/self/stat", "rb") as fh:
            own = fh.read().rsplit(b")", 1)[1].split()
    except OSError:
        return None
    tick = os.sysconf("SC_CLK_TCK")
    vals = [int(v) for v in fields]
    # user nice system [idle iowait] irq softirq steal; guest time is already in user
    busy = sum(vals[:8]) - vals[3] - (vals[4] if len(vals) > 4 else 0)
    own_busy = int(own[11]) + int(own[12])  # utime + stime of this process, every thread
    return time.monotonic(), (busy - own_busy) / tick


def cores_idle() -> bool:
    """Whether the machine's other processes left at least one core (beyond the one this
    process runs on) idle over the last :data:`IDLE_CHECK_PERIOD`. This process's own
    threads are not counted, so running in parallel does not turn itself off."""
    if _N_CPUS < 2:
        return False
    now = time.monotonic()
    st = _IDLE
    if now - st["t"] < IDLE_CHECK_PERIOD:
        return st["idle"]
    sample = machine_busy()
    if sample is None:
        st["t"], st["idle"] = now, False
        return False
    if st["busy"] is not None:
        span = sample[0] - st["busy"][0]
        if span < 0.1:  # too short for the 10 ms clock ticks: keep the last verdict
            return st["idle"]
        others = (sample[1] - st["busy"][1]) / span  # cores the others used
        st["idle"] = others <= _N_CPUS - 2 + 0.5
    st["t"], st["busy"] = now, sample
    return st["idle"]


try:
    _N_CPUS = len(os.sched_getaffinity(0))
except (AttributeError, OSError):
    _N_CPUS = os.cpu_count() or 1

_IDLE["busy"] = machine_busy()  # the first reference sample: from import on
