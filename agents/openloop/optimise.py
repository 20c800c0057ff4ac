"""Lock-step optimisers: several scipy searches in threads, their objective calls batched.

One search is differential evolution from a Latin-hypercube population (its first rows the
given start points), then Nelder-Mead from the evolution's best point. :func:`run_searches`
runs several at once under :class:`Lockstep`, so that every round of objective calls (one
population or one simplex point per search) is evaluated by one batched physics run. The
baselines' sweep (:mod:`agents.openloop.tuning`) and the general-drive study
(:mod:`agents.studies.bound`) both use it; :class:`Method` holds what differs between them.

Each search draws from its own generator, drawn from ``np.random.default_rng(seed)`` in
search order before the threads start: the threads' order of drawing from a shared
generator would vary run to run.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import scipy.optimize

__all__ = ["Lockstep", "Method", "Search", "initial_simplex", "latin_hypercube",
           "run_searches", "search_generators", "search_job"]


class Lockstep:
    """Run several scipy optimisers in threads; gather their objective calls into batches.

    ``batch_fn({job: X (S, n)}) -> {job: values (S,)}`` evaluates every pending request at
    once. Each job is a callable taking ``(obj_vec, obj_scalar)`` and returning a result.
    """

    def __init__(self, batch_fn):
        self.batch_fn = batch_fn
        self.rounds = 0
        self.evaluations = 0

    def run(self, jobs: list) -> list:
        n = len(jobs)
        cond = threading.Condition()
        pending: dict[int, np.ndarray] = {}
        results: dict[int, np.ndarray] = {}
        done: set[int] = set()
        outputs: list = [None] * n
        errors: list = []

        def ask(i, X):
            with cond:
                pending[i] = X
                cond.notify_all()
                while i not in results:
                    cond.wait()
                val = results.pop(i)
            if val is None:
                raise RuntimeError("batched evaluation failed")
            return val

        def worker(i):
            def obj_vec(x):  # scipy's vectorised form: x (n, S) -> (S,)
                return ask(i, np.atleast_2d(np.asarray(x, float).T))

            def obj_scalar(x):
                return float(ask(i, np.asarray(x, float)[None, :])[0])

            try:
                outputs[i] = jobs[i](obj_vec, obj_scalar)
            except BaseException as e:  # noqa: BLE001 - re-raised in the main thread
                errors.append(e)
            finally:
                with cond:
                    done.add(i)
                    cond.notify_all()

        threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(n)]
        for th in threads:
            th.start()
        while True:
            with cond:
                while len(pending) + len(done) < n:
                    cond.wait()
                if not pending:
                    break
                batch = dict(pending)
                pending.clear()
            try:
                vals = self.batch_fn(batch)
            except BaseException as e:  # stop every optimiser: each ask() raises
                errors.append(e)
                vals = {i: None for i in batch}
            self.rounds += 1
            self.evaluations += sum(len(X) for X in batch.values())
            with cond:
                results.update(vals)
                cond.notify_all()
        for th in threads:
            th.join()
        if errors:
            raise errors[0]
        return outputs


def latin_hypercube(rng: np.random.Generator, n: int, lo, hi) -> np.ndarray:
    """Latin hypercube start population (n, d) in the box [lo, hi]."""
    d = len(lo)
    u = (rng.permuted(np.tile(np.arange(n), (d, 1)), axis=1).T + rng.random((n, d))) / n
    return lo + u * (hi - lo)


def initial_simplex(x, lo, hi, frac: float = 0.05) -> np.ndarray:
    """Nelder-Mead start simplex (n + 1, n): x and a step of ``frac`` of the box along each
    axis (backwards where forwards would leave the box)."""
    n = len(x)
    sim = np.tile(x, (n + 1, 1))
    for i in range(n):
        d = frac * (hi[i] - lo[i])
        sim[i + 1, i] = x[i] + d if x[i] + d <= hi[i] else x[i] - d
    return sim


@dataclass(frozen=True)
class Method:
    """Settings of the differential evolution + Nelder-Mead search that differ by caller."""

    recombination: float
    """Differential evolution's crossover probability (mutation is dithered in [0.5, 1])."""
    xatol: float
    """Nelder-Mead's absolute tolerance on x."""
    fatol: float
    """Nelder-Mead's absolute tolerance on the objective."""
    adaptive: bool = False
    """Nelder-Mead with dimension-adapted coefficients (passed only when True)."""
    maxfev_per_iter: int | None = None
    """Nelder-Mead's evaluation cap per allowed iteration (None: scipy's default)."""
    clip_nm_start: bool = False
    """Start Nelder-Mead from the evolution's best point clipped to the bounds."""
    evaluate_starts: bool = False
    """Evaluate the start points first and report their best value as ``seed_value``."""

    def nm_options(self, nm_iter: int) -> dict:
        opts: dict = {"maxiter": nm_iter}
        if self.maxfev_per_iter is not None:
            opts["maxfev"] = int(self.maxfev_per_iter * nm_iter)
        opts["xatol"] = self.xatol
        opts["fatol"] = self.fatol
        if self.adaptive:
            opts["adaptive"] = True
        return opts


@dataclass(frozen=True)
class Search:
    """One problem of a lock-step run (minimise its objective in a box)."""

    bounds: list
    """(low, high) per coordinate."""
    starts: list
    """Start points, the first rows of the population (clipped to the bounds; at most
    ``popsize`` are used)."""
    popsize: int
    """Population size (at least 5)."""
    maxiter: int
    """Differential evolution generations."""
    nm_iter: int
    """Nelder-Mead iterations."""


def search_generators(seed: int, n: int) -> list[np.random.Generator]:
    """One generator per search, drawn in search order from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    return [np.random.default_rng(rng.integers(2**31)) for _ in range(n)]


def search_job(rng: np.random.Generator, search: Search, method: Method):
    """The job (for :class:`Lockstep`) of one search. It returns {'x': the best point
    (clipped to the bounds), 'value': minus its objective, 'de_value': minus the
    evolution's best objective, 'seed_value' (with ``method.evaluate_starts``): minus the
    best start's objective (NaN without starts), 'nfev'}."""
    bounds = search.bounds
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])

    def job(obj_vec, obj_scalar):
        pop = max(5, int(search.popsize))
        init = latin_hypercube(rng, pop, lo, hi)
        starts = [np.clip(np.asarray(x0, float), lo, hi) for x0 in search.starts][:pop]
        for j, x0 in enumerate(starts):
            init[j] = x0
        if method.evaluate_starts:
            seed_vals = -obj_vec(np.array(starts).T) if starts else np.array([np.nan])
        de = scipy.optimize.differential_evolution(
            obj_vec, bounds, init=init, maxiter=int(search.maxiter), polish=False, tol=0.0,
            vectorized=True, updating="deferred", seed=int(rng.integers(2**31)),
            mutation=(0.5, 1.0), recombination=method.recombination)
        x_nm = np.clip(de.x, lo, hi) if method.clip_nm_start else de.x
        nm = scipy.optimize.minimize(
            obj_scalar, x_nm, method="Nelder-Mead", bounds=bounds,
            options={**method.nm_options(int(search.nm_iter)),
                     "initial_simplex": initial_simplex(x_nm, lo, hi)})
        best = nm if nm.fun <= de.fun else de
        out = {"x": np.clip(best.x, lo, hi), "value": float(-best.fun),
               "de_value": float(-de.fun)}
        if method.evaluate_starts:
            out["seed_value"] = float(np.nanmax(seed_vals))
        out["nfev"] = int(de.nfev + nm.nfev)
        return out

    return job


def run_searches(batch_fn, searches: list[Search], method: Method, seed: int
                 ) -> tuple[list[dict], Lockstep]:
    """Run the searches in lock-step (see :func:`search_job` for the results); also
    returns the :class:`Lockstep` (its rounds and evaluations)."""
    jobs = [search_job(g, s, method)
            for g, s in zip(search_generators(seed, len(searches)), searches, strict=True)]
    ls = Lockstep(batch_fn)
    return ls.run(jobs), ls
