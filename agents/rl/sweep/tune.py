"""Running a sweep on Ray Tune: Ray itself (local, or a cluster joined by address), the
function trainable (one trial per Tune trial), the grid's and the search's Tuners (the
search with OptunaSearch, told the finished trials on resume), a progress line per
reported evaluation, and the merged result at the end."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from agents.rl.sweep.checks import _read_yaml
from agents.rl.sweep.merge import merge
from agents.rl.sweep.spec import SWEEP_FILE, Sweep, resolved_sweep
from agents.rl.sweep.trials import plan, run_trial

__all__ = ["init_ray", "run_sweep"]


def _reporter() -> Callable[..., Any]:
    """Ray Tune's report function (``ray.tune.report`` on recent Ray, ``ray.train.report``
    on older ones)."""
    import inspect

    from ray import tune

    rep = getattr(tune, "report", None)
    if rep is not None:
        try:
            if "metrics" in inspect.signature(rep).parameters:
                return rep
        except (TypeError, ValueError):
            pass
    from ray import train as rt

    return rt.report


def _trial_context() -> Any:
    from ray import tune

    get = getattr(tune, "get_context", None)
    if get is None:
        from ray import train as rt

        get = rt.get_context
    return get()


def _trainable(config: dict, static: dict | None = None) -> None:
    """The Ray Tune function trainable: one trial (grid: config['trial']; search: the
    drawn config['params'])."""
    import ray

    static = static or {}
    ctx = _trial_context()
    if "trial" in config:
        trial = config["trial"]
    else:
        params = dict(config["params"])
        trial = {"name": f"search_{ctx.get_trial_id()}", "config": static["base"],
                 "config_data": static.get("base_data"),
                 "overrides": {**static["fixed"], **params}, "params": params}
    node = ray.get_runtime_context().get_node_id()
    run_trial(trial, static["sweep_dir"], report=_reporter(), node_id=node)


def _tune_space(space: dict) -> dict:
    from ray import tune

    out = {}
    for k, d in space.items():
        t = d["type"]
        if t == "choice":
            out[k] = tune.choice(d["values"])
        elif t == "uniform":
            out[k] = tune.uniform(d["low"], d["high"])
        elif t == "loguniform":
            out[k] = tune.loguniform(d["low"], d["high"])
        else:
            out[k] = tune.randint(d["low"], d["high"])
    return out


def _run_config(name: str, sw: Sweep) -> Any:
    from ray import tune

    RunConfig = getattr(tune, "RunConfig", None)  # noqa: N806
    FailureConfig = getattr(tune, "FailureConfig", None)  # noqa: N806
    if RunConfig is None:  # pragma: no cover - older Ray
        from ray.train import FailureConfig, RunConfig
    return RunConfig(name=name, storage_path=str((sw.out / "tune").resolve()), verbose=0,
                     failure_config=FailureConfig(max_failures=sw.max_failures),
                     callbacks=[_progress_callback(print)])


def _progress_callback(log: Callable[..., Any]) -> Any:
    """A Tune callback printing one line per reported evaluation and per ended trial."""
    from ray.tune import Callback

    class Progress(Callback):
        def on_trial_result(self, iteration, trials, trial, result, **info):
            if result.get("finished"):
                return
            log(f"[{result.get('trial', trial)}] {result.get('timesteps')} steps: "
                f"eval speed {result.get('eval_speed_mm_s', float('nan')):.3f} mm/s "
                f"(best {result.get('best_eval_speed_mm_s', float('nan')):.3f}), "
                f"reward {result.get('eval_reward', float('nan')):.2f}")

        def on_trial_complete(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            log(f"[{r.get('trial', trial)}] finished: {r.get('timesteps')} steps, best eval "
                f"speed {r.get('best_eval_speed_mm_s', float('nan')):.3f} mm/s")

        def on_trial_error(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            log(f"[{r.get('trial', trial)}] failed (see its error file under "
                f"{trial.local_path or trial})")

    return Progress()


def _fit(sw: Sweep, tuner_kwargs: dict, name: str, static: dict) -> Any:
    from ray import tune

    trainable = tune.with_resources(
        tune.with_parameters(_trainable, static=static),
        {"cpu": sw.resources["cpus"], "gpu": sw.resources["gpus"]})
    tuner = tune.Tuner(trainable, run_config=_run_config(name, sw), **tuner_kwargs)
    return tuner.fit()


def init_ray(address: str | None = None, num_cpus: int | None = None,
             object_store_mb: int | None = None, log: Callable[..., Any] = print) -> bool:
    """Connect to a cluster (``address``) or start a local Ray (every CPU by default)."""
    import ray

    if ray.is_initialized():
        return False
    # no usage statistics are sent anywhere unless asked for
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address:
        log(f"connecting to the Ray cluster at {address}")
        ray.init(address=address)
    else:
        kw = {"num_cpus": num_cpus or os.cpu_count(), "include_dashboard": False}
        if object_store_mb:
            kw["object_store_memory"] = int(object_store_mb) * 1024 * 1024
        ray.init(**kw)
    return True


def run_sweep(sw: Sweep, resume: bool = False, address: str | None = None,
              num_cpus: int | None = None, object_store_mb: int | None = 256,
              log: Callable[..., Any] = print) -> dict:
    """Run (or resume) a validated sweep; returns the merged result (sweep.json)."""
    p = plan(sw, resume)
    sw.out.mkdir(parents=True, exist_ok=True)
    (sw.out / SWEEP_FILE).write_text(yaml.safe_dump(resolved_sweep(sw), sort_keys=False))
    if p["done"]:
        log(f"not rerun (finished): {', '.join(p['done'])}")
    static = {"sweep_dir": str(sw.out.resolve()), "base": sw.base, "fixed": sw.fixed,
              "base_data": _read_yaml(Path(sw.base), "config file") if sw.base else None}
    for t in p["todo"]:
        t["config_data"] = _read_yaml(Path(t["config"]), "config file")
    interrupted = False
    errors: dict[str, str] = {}
    if p["todo"] or p["samples"]:
        import ray
        from ray import tune

        started = init_ray(address, num_cpus, object_store_mb, log=log)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        try:
            if p["todo"]:
                log(f"running {len(p['todo'])} trial(s)"
                    + (" (continuing unfinished ones)" if resume else ""))
                grid = _fit(sw, {
                    "param_space": {"trial": tune.grid_search(p["todo"])},
                    "tune_config": tune.TuneConfig(
                        metric=sw.metric, mode=sw.mode,
                        max_concurrent_trials=sw.max_concurrent, reuse_actors=True,
                        trial_dirname_creator=lambda t: t.config["trial"]["name"])},
                    f"grid-{stamp}", static)
                interrupted |= _interrupted(grid)
                errors.update(_errors(grid))
            if p["samples"] and not interrupted:
                from ray.tune.search.optuna import OptunaSearch

                pts = [{f"params/{k}": v for k, v in params.items()}
                       for params, _ in p["evaluated"]]
                algo = OptunaSearch(
                    metric=sw.metric, mode=sw.mode, seed=sw.search["seed"],
                    points_to_evaluate=pts or None,
                    evaluated_rewards=[m for _, m in p["evaluated"]] or None)
                log(f"searching: {p['samples']} new sample(s) with Optuna"
                    + (f" ({len(pts)} finished trial(s) told to the sampler)" if pts else ""))
                res = _fit(sw, {
                    "param_space": {"params": _tune_space(sw.search["space"])},
                    "tune_config": tune.TuneConfig(
                        metric=sw.metric, mode=sw.mode, search_alg=algo,
                        num_samples=p["samples"], reuse_actors=True,
                        max_concurrent_trials=sw.max_concurrent)},
                    f"search-{stamp}", static)
                interrupted |= _interrupted(res)
                errors.update(_errors(res))
        finally:
            if started:
                ray.shutdown()
    result = merge(sw, errors=errors, log=log)
    result["interrupted"] = interrupted
    return result


def _errors(results: Any) -> dict[str, str]:
    """Trial name -> error message of the trials that failed."""
    out = {}
    for r in results:
        if r.error is None:
            continue
        cfg = getattr(r, "config", None) or {}
        name = (cfg.get("trial") or {}).get("name") or (r.metrics or {}).get("trial")
        if not name and (r.metrics or {}).get("trial_id"):
            name = f"search_{r.metrics['trial_id']}"
        msg = str(r.error).strip().splitlines()
        out[name or "?"] = msg[-1] if msg else type(r.error).__name__
    return out


def _interrupted(results: Any) -> bool:
    """Whether Tune stopped before every trial ended (Ctrl-C)."""
    try:
        return any(not (r.metrics or {}).get("finished") for r in results
                   if r.error is None)
    except Exception:  # pragma: no cover
        return False
