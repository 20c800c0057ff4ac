"""The numba backend: the numpy backend's arithmetic, compiled.

This module is its Python side (``run``, ``step``, the tables prepared once, the serial or
parallel choice); the compiled kernel is :mod:`.numba_kernel` (its entry points in
:mod:`.numba_drivers`), the contact solves and the hand-written vector IR it inlines
:mod:`.numba_solves` and :mod:`.numba_ir`, and the packing of the leg maps
:mod:`.numba_tables`.

``run`` is one compiled call over all S steps: motors run in parallel (``prange``, no
reduction across motors, so results do not depend on the thread count or the batch size),
each motor's steps in a loop whose state stays in registers and small local arrays. The
step is the reference's (:mod:`.numpy_backend`, physics in :mod:`piezo_env.physics.kernel`):
the fused leg maps W and E (the four legs at once as 4-wide vectors; W's modal structure,
each mode's rows reaching only its own two columns and the outputs, lets the map read each
weight and each input once, and a map without it runs W's non-zero entries eight sums at
a time), the sorted-prefix normal-load sharing,
the exact saturated solve of piecewise-linear friction laws, the safeguarded Newton of
smooth ones, the rod, charges, currents and powers; results agree with it to rounding
(~1e-13 relative after 10^4 steps).
``run`` also takes a :class:`~piezo_env.physics.kernel.Ramp` (the ramp driver's control
period) and plays its voltages inside the kernel, exactly as ``Ramp.voltages`` spells them.

Friction laws are not compiled into the kernel: each law's scalar form
(:mod:`piezo_env.physics.friction`, ``compiled_eval`` / ``compiled_band``) is compiled once
as a C callback and called through its address, so a law added to ``friction.py`` works
here unchanged and the on-disk cache of the kernel never goes stale with the laws.

The wrapper is thin (the single env calls ``run`` with one motor and two steps): the
tables' arrays are prepared once per :class:`~piezo_env.physics.kernel.MotorTables`, and
each call allocates only its outputs (and, on numba's threads, one scratch buffer per
thread; serial runs reuse the tables' own). Runs of fewer than
:data:`PARALLEL_MIN_MOTORS` motors or :data:`PARALLEL_MIN_WORK` motor-steps
(:data:`PARALLEL_MIN_WORK_IDLE` while the machine's other processes leave a core idle)
run on the calling thread; larger ones on numba's threads: each thread takes chunks of its
own segment of the motors, then of the others' (a thread slowed by other work on its core
takes fewer; in a balanced run a motor stays on the same thread, and its state in that
core's cache, call after call). Every kernel is compiled
with ``cache=True``: the first use in a fresh environment compiles for some seconds (the
serial and the parallel kernel ~10 s each), later processes load the machine code from
``__pycache__`` (``NUMBA_CACHE_DIR`` moves it). Inputs of another dtype, layout or
writability (a read-only or strided view) compile one more specialisation: ``run`` makes
volts contiguous, the rest is taken as is.
"""

from __future__ import annotations

import os
import threading

import numba as nb
import numpy as np

from ..kernel import (
    N_ELECTRODES,
    N_LEGS,
    NEWTON_ITERATIONS,
    NEWTON_MARGIN,
    Conditions,
    MotorState,
    MotorTables,
    Ramp,
    StepOutputs,
)
from . import RunResult, cpu_idle
from .numba_drivers import _buf_size, _run_parallel, _run_serial
from .numba_ir import _law_callbacks
from .numba_kernel import (
    _FIELD_AT,
    _FIELD_INDEX,
    _FIELD_SHAPE,
    _FIELD_SIZE,
    _FIELDS,
    _NO_RECORD,
)
from .numba_tables import _modal_table, _pack

__all__ = ["step", "run", "PARALLEL_MIN_MOTORS", "PARALLEL_MIN_WORK", "PARALLEL_MIN_WORK_IDLE"]

PARALLEL_MIN_MOTORS = 16
"""Batches of at least this many motors run in parallel; smaller ones skip the thread
pool's start-up cost (the arithmetic is the same either way)."""

PARALLEL_MIN_WORK = 16384
"""Runs of fewer motor-steps (motors x steps) than this run on the calling thread (~5 ms of
work): waking the thread pool costs more than it saves there, up to a scheduler time slice
(milliseconds) when another process holds the other core. An env step of N motors is 2
physics steps: serial up to N = 8191."""

PARALLEL_MIN_WORK_IDLE = 2048
"""The threshold instead of :data:`PARALLEL_MIN_WORK` while the other processes on the
machine leave at least one core idle (see :func:`.cpu_idle.cores_idle`): then the pool's threads
find free cores and N = 1024 env steps already gain about 1.4 x from two threads."""


PARALLEL_CHUNK = 16
"""Motors a thread takes from a segment at a time (fewer on small batches)."""

_PARALLEL_LOCK = threading.Lock()
# numba's 'workqueue' threading layer aborts the process when two Python threads enter
# parallel code at once: parallel runs from several threads take turns
_PARALLEL = {"used": False, "ok": True}


def _after_fork_in_child():
    # GNU OpenMP (numba's 'omp' layer) cannot run parallel code in a child forked after
    # the parent did: such a child runs every batch on the serial kernel (same results)
    if _PARALLEL["used"]:
        _PARALLEL["ok"] = False


os.register_at_fork(after_in_child=_after_fork_in_child)


def _n_workers() -> int:
    """Workers of a parallel run: one per numba thread (each takes its own segment of the
    motors first, then helps with the others')."""
    return nb.get_num_threads()


# --- the Python side --------------------------------------------------------------------
class _Prepared:
    """The tables' arrays as the kernel takes them (one per tables, made once)."""

    __slots__ = ("MT", "tf", "ti", "tb", "n_buf", "n_row", "piecewise", "r2", "zero_rates",
                 "buf", "rtag")

    def __init__(self, tables: MotorTables):
        self.MT = _modal_table(np.asarray(tables.W, float), np.asarray(tables.E, float))
        law = tables.law
        law_eval, law_band = _law_callbacks(law)
        # the friction state passes through untouched (stateless exact solve)
        self.piecewise = bool(law.piecewise_linear) and not law.n_states
        self.tf = np.concatenate([
            np.asarray(tables.cap, float).reshape(4), [NEWTON_MARGIN],
            np.asarray(tables.damping, float).reshape(tables.r), tables.dts,
            tables.contact_step_stiffness, tables.transverse_step_mobility,
            np.asarray(law.constants(), dtype=float).reshape(-1)])
        self.ti = np.array([law_eval, law_band, law.piecewise_linear, NEWTON_ITERATIONS, tables.r,
                            tables.dts.size], np.int64)
        self.r2 = 2 * tables.r
        # r zeros: the tuple's type carries the number of modes into the kernel, which is
        # compiled once per r with r as a constant (its loops over modes unrolled)
        self.rtag = (0,) * tables.r
        if self.MT.view(np.int64)[:2].tolist() != [self.r2 + 5, self.r2 + 6]:
            raise ValueError("the leg maps' shapes do not match the tables' r modes")
        self.zero_rates: dict[int, np.ndarray] = {}
        self.tb = _pack(self.MT, self.tf, self.ti)  # what the kernel takes: one argument
        self.n_buf = _buf_size(self.MT, self.tf, self.ti)  # the kernel's scratch per thread
        # a parallel run's rows of scratch, one per thread: whole cache lines apart (64
        # bytes, with one to spare), so two threads never write to the same line
        self.n_row = (self.n_buf + 7) // 8 * 8 + 8
        self.buf = np.empty((1, self.n_buf))  # the serial kernel's, reused by every call


_new = tuple.__new__  # (named tuples without their constructors' checks)
_TOKEN = object()  # a tables' prepared arrays belong to this process (never pickled along)


def _prepared(tables: MotorTables) -> _Prepared:
    prep = tables.__dict__.get("_numba_prepared")
    if prep is None or prep[0] is not _TOKEN:
        prep = (_TOKEN, _Prepared(tables))
        tables._numba_prepared = prep
    return prep[1]


def _record_layout(names, n_rec: int, m: int):
    offs = np.full((len(_FIELDS), 3), -1, np.int64)
    at = 0
    for fi, name in enumerate(_FIELDS):
        offs[fi, 1] = _FIELD_AT[name]
        offs[fi, 2] = _FIELD_SIZE[name]
        if name in names:
            offs[fi, 0] = at
            at += n_rec * m * _FIELD_SIZE[name]
    return offs, at


def run(
    tables: MotorTables,
    state: MotorState,
    volts: np.ndarray | Ramp,
    cond: Conditions,
    rate: np.ndarray | None = None,
    record_every: int = 0,
    fields: tuple[str, ...] = (),
):
    """S = len(volts) - 1 steps through electrode voltages (S + 1, M, 8), or (S + 1, 1, 8)
    shared by all motors, [V] at the step boundaries, or a :class:`~.kernel.Ramp` of S
    steps (see :mod:`piezo_env.physics.backends`), in one compiled call."""
    prep = tables.__dict__.get("_numba_prepared")
    pr = prep[1] if prep is not None and prep[0] is _TOKEN else _prepared(tables)
    legs0, rod_x, rod_v, fz0, slip0, charge0, forces0, pdamp0 = state
    m = rod_x.shape[0]
    if type(volts) is Ramp:  # played in the kernel, never spelled out
        u0, dv, n_ramp = _ramp_arrays(volts, m)
        volts = _NO_VOLTS
        n_steps = n_ramp
    else:
        if type(volts) is not np.ndarray or volts.dtype is not _F64 \
                or not volts.flags.c_contiguous:
            volts = np.ascontiguousarray(volts, dtype=np.float64)
        u0 = dv = _NO_RAMP
        n_ramp = 0
        n_steps = volts.shape[0] - 1
    if rate is None:
        rates = pr.zero_rates.get(m)
        if rates is None:
            rates = pr.zero_rates[m] = np.zeros(m, np.int64)
    else:
        rates = np.asarray(rate, dtype=np.int64)
    if n_steps <= 0:
        return RunResult(state, None, np.zeros(m), {})
    if record_every:
        names = fields or _FIELDS
        bad = set(names) - set(_FIELDS)
        if bad:
            raise AttributeError(f"StepOutputs has no fields {sorted(bad)}")
        n_rec = n_steps // int(record_every) if n_steps > 0 else 0
        rec_off, size = _record_layout(names, n_rec, m)
        rec = np.empty(size)
    else:
        names, n_rec, rec_off, rec = (), 0, _NO_RECORD, _EMPTY
    e = np.empty
    load, preload, mass, f, act = cond
    legs = e((m, N_LEGS, pr.r2))
    fz = fz0 if pr.piecewise else e((m, N_LEGS))
    sc = e((8, m))
    pl = e((4, m, N_LEGS))
    qc = e((2, m, N_ELECTRODES))
    ft = e((2, m, N_LEGS, 2))
    work = m * n_steps
    if m < PARALLEL_MIN_MOTORS or not _PARALLEL["ok"] or work < PARALLEL_MIN_WORK_IDLE or (
            work < PARALLEL_MIN_WORK and not cpu_idle.cores_idle()):
        # the scratch is the tables' own, reused call after call: the kernel holds the GIL
        # (no nogil), so no two calls share it at once, and nothing handed out views it
        _run_serial(pr.tb, volts, rates, load, preload, mass, f.slope, f.mu_max, f.scale,
                    act, legs0, rod_x, rod_v, fz0, slip0, charge0, forces0, pdamp0,
                    legs, fz, sc, pl, qc, ft, rec, rec_off, int(record_every), pr.buf,
                    u0, dv, n_ramp, pr.rtag)
    else:
        with _PARALLEL_LOCK:
            _PARALLEL["used"] = True
            n_workers = _n_workers()
            _run_parallel(pr.tb, volts, rates, load, preload, mass, f.slope, f.mu_max,
                          f.scale, act, legs0, rod_x, rod_v, fz0, slip0, charge0, forces0,
                          pdamp0, legs, fz, sc, pl, qc, ft, rec, rec_off, int(record_every),
                          e((n_workers, pr.n_row)), u0, dv, n_ramp, pr.rtag,
                          max(1, min(PARALLEL_CHUNK, m // (4 * n_workers))), n_workers,
                          np.zeros(8 * n_workers, np.int64))
    # (rows by index, not unpacked; tuple.__new__, not the named tuples' constructors: a
    # few hundred ns each on the single env's path)
    x = sc[0]
    v = sc[1]
    slip = pl[3]
    charge = qc[0]
    new_state = _new(MotorState, (legs, x, v, fz, slip, charge, ft[0], sc[2]))
    last = _new(StepOutputs, (x, v, ft[1], pl[0], pl[1], pl[2], slip, charge, qc[1], sc[4],
                              sc[5], sc[6], sc[7]))
    if n_rec:
        records = {}
        for name in names:  # in the order asked for, as the numpy backend
            off = rec_off[_FIELD_INDEX[name], 0]
            n = _FIELD_SIZE[name]
            records[name] = rec[off:off + n_rec * m * n].reshape(
                (m, n_rec) + _FIELD_SHAPE[name]).swapaxes(0, 1)
    else:
        records = {}
    return _new(RunResult, (new_state, last, sc[3], records))


_F64 = np.dtype(np.float64)
_EMPTY = np.empty(0)
_NO_VOLTS = np.zeros((1, 1, N_ELECTRODES))  # (the kernel's volts while it plays a ramp)
_NO_RAMP = np.zeros((1, N_ELECTRODES))


def _ramp_arrays(ramp: Ramp, m: int):
    """A ramp's (u0, dv, substeps) as the kernel takes them, checked."""
    u0, dv, n, copies = ramp
    if type(u0) is not np.ndarray or u0.dtype is not _F64 or not u0.flags.c_contiguous:
        u0 = np.ascontiguousarray(u0, dtype=np.float64)
    if type(dv) is not np.ndarray or dv.dtype is not _F64 or not dv.flags.c_contiguous:
        dv = np.ascontiguousarray(dv, dtype=np.float64)
    if u0.ndim != 2 or u0.shape[0] != m or u0.shape != dv.shape \
            or u0.shape[1] * copies != N_ELECTRODES:
        raise ValueError(f"a ramp's u0 and dv must have shape ({m}, C) with C x copies = "
                         f"{N_ELECTRODES}, got {u0.shape}, {dv.shape} and copies={copies}")
    return u0, dv, int(n)


def step(
    tables: MotorTables,
    state: MotorState,
    v0: np.ndarray,
    v1: np.ndarray,
    cond: Conditions,
    rate: np.ndarray | None = None,
) -> tuple[MotorState, StepOutputs]:
    """Advance M motors by one physics step (see :func:`.numpy_backend.step`)."""
    m = state.rod_x.shape[0]
    volts = np.empty((2, m, N_ELECTRODES))
    volts[0] = v0
    volts[1] = v1
    res = run(tables, state, volts, cond, rate)
    return res.state, res.last
