"""Environment speed and memory, with peers measured in the same run on the same machine.

Run: python benchmarks/bench_env.py [--json PATH] [--seconds S] [--backend numpy,numba]
[--repeats R]. Prints a table and the ratios; no assertions. Rows (each PiezoLegs row once
per backend, side by side):

* PiezoLegs-v0 single env (``gym.make``, with its wrappers): steps/s and real-time factor
  (simulated seconds per wall second); PiezoLegsWaveform-v0 single env (cycles/s);
* PiezoLegsVectorEnv (``gym.make_vec``) at N = 1, 64, 256, 1024: env-steps/s;
* peers: Gymnasium Pendulum-v1 single env; gym-electric-motor Cont-SC-PMSM-v0 single env
  (``pip install gym-electric-motor``; skipped with a message if it is not importable),
  stepped in the same rounds as the PiezoLegs single env; CartPole-v1 through
  ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` at N = 256 and N = 1024,
  in the same rounds as the PiezoLegs vector env of that N (and once more beside the
  physics alone);
* the physics alone of ``make_vec``'s step at N = 1024: the backend's ``run`` over one
  control period on the env's own tables and state, nothing around it (the ceiling of any
  env layer over the kernel; its ratio to CartPole-v1 is printed too);
* memory of the vector env at N = 4096 (created, reset and stepped) above the interpreter:
  the peak of the Python/numpy allocations (tracemalloc) and the growth of the RSS.

Ratios: numba / numpy at each row, the single env against gym-electric-motor, make_vec at
N = 1024 against CartPole-v1's native vector env at N = 1024.

Timing: the envs of a row are made once; then ``--repeats`` rounds, each giving every env
of the row about ``--seconds / --repeats`` in turn (numpy, numba, numpy, ...), and the
best round counts: on a shared machine the other processes' load falls on all backends
alike and the best round is the least disturbed. Actions are drawn before timing (the
same for every env). ``--blas-threads K`` sets OPENBLAS/OMP/MKL_NUM_THREADS before numpy
loads (the physics' small matrix products lose badly to threaded BLAS when another
process holds a core); by default the environment is left as it is.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
import warnings

if "--blas-threads" in sys.argv[:-1]:  # must precede the numpy import
    _k = sys.argv[sys.argv.index("--blas-threads") + 1]
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = _k

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import piezo_env  # noqa: E402, F401  (registers the ids)
from piezo_env.physics.backends import available_backends  # noqa: E402

PERIOD = 25e-6  # the env's default control period [s]
VECTOR_SIZES = (1, 64, 256, 1024)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _timed(step, seconds: float) -> tuple[float, int]:
    """Calls step() for about ``seconds``; returns (calls per second, calls)."""
    n, chunk, t0 = 0, 1, time.perf_counter()
    while True:
        for _ in range(chunk):
            step()
        n += chunk
        wall = time.perf_counter() - t0
        if wall >= seconds:
            return n / wall, n
        chunk = min(chunk * 2, 4096)


def _interleaved(steppers: dict, seconds: float, repeats: int) -> dict:
    """{name: (best calls/s, calls in all rounds)}: ``repeats`` rounds of every stepper in
    turn, about seconds / repeats each; the best round counts."""
    for step in steppers.values():  # warm-up (compilation, caches)
        for _ in range(3):
            step()
    best = {k: 0.0 for k in steppers}
    calls = {k: 0 for k in steppers}
    for _ in range(repeats):
        for k, step in steppers.items():
            rate, n = _timed(step, seconds / repeats)
            best[k] = max(best[k], rate)
            calls[k] += n
    return {k: (best[k], calls[k]) for k in steppers}


def _single_stepper(env):
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(1024)]
    k = [0]

    def step():
        _, _, te, tr, _ = env.step(acts[k[0] & 1023])
        k[0] += 1
        if te or tr:
            env.reset()

    return step


def _vector_stepper(venv):
    venv.reset(seed=0)
    venv.action_space.seed(0)
    acts = [venv.action_space.sample() for _ in range(16)]
    k = [0]

    def step():
        venv.step(acts[k[0] & 15])
        k[0] += 1

    return step


def bench_single(env_id: str, seconds: float, repeats: int, backends=(None,),
                 peers: dict | None = None, **kwargs) -> dict:
    """{backend: {"steps_per_s", "steps"}} for the single env (backend None: the env's
    own, for envs without one). ``peers``: {name: single env} stepped in the same rounds
    (so that a ratio to them sees the same machine), reported under their names."""
    envs = {b: gym.make(env_id, **kwargs, **({} if b is None else {"backend": b}))
            for b in backends}
    envs.update(peers or {})
    res = _interleaved({b: _single_stepper(e) for b, e in envs.items()}, seconds, repeats)
    for e in envs.values():
        e.close()
    return {b: {"steps_per_s": r, "steps": n} for b, (r, n) in res.items()}


def bench_vector(env_id: str, num_envs: int, seconds: float, repeats: int,
                 backends=(None,), peers: dict | None = None, **kwargs) -> dict:
    """{backend: {"num_envs", "env_steps_per_s", "steps"}} for ``gym.make_vec``;
    ``peers``: {name: vector env of num_envs} stepped in the same rounds."""
    venvs = {b: gym.make_vec(env_id, num_envs=num_envs,
                             vectorization_mode="vector_entry_point", **kwargs,
                             **({} if b is None else {"backend": b}))
             for b in backends}
    venvs.update(peers or {})
    res = _interleaved({b: _vector_stepper(v) for b, v in venvs.items()}, seconds, repeats)
    for v in venvs.values():
        v.close()
    return {b: {"num_envs": num_envs, "env_steps_per_s": r * num_envs, "steps": n}
            for b, (r, n) in res.items()}


def _cartpole(num_envs: int):
    return gym.make_vec("CartPole-v1", num_envs=num_envs,
                        vectorization_mode="vector_entry_point")


def bench_kernel(num_envs: int, seconds: float, repeats: int, backends,
                 peers: dict | None = None) -> dict:
    """{backend: {"env_steps_per_s", "steps"}}: the physics alone of ``make_vec``'s step,
    the backend's ``run`` over one control period (the env's own tables, state, conditions
    and driver input: the ramps its driver plays for 64 drawn actions, made beforehand)
    with no driver, task or wrapper around it. It bounds what any env layer over this
    kernel can reach."""
    from piezo_env.physics.rollout import rollout

    steppers = {}
    for b in backends:
        venv = gym.make_vec("PiezoLegs-v0", num_envs=num_envs, backend=b)
        venv.reset(seed=0)
        core = venv.unwrapped.core
        rng = np.random.default_rng(0)
        u, ramps = core.u, []
        for _ in range(64):
            a = rng.uniform(-1.0, 1.0, u.shape)
            ramp, u, _ = core.player.ramp(a, u, 8 // u.shape[1])
            ramps.append(ramp)
        state, k = [core.state], [0]

        def step(core=core, ramps=ramps, state=state, k=k, b=b):
            state[0] = rollout(core.model, state[0], ramps[k[0] & 63], core.cond,
                               backend=b).state
            k[0] += 1

        steppers[b] = step
        venv.close()
    for name, v in (peers or {}).items():  # vector envs stepped in the same rounds
        steppers[name] = _vector_stepper(v)
    res = _interleaved(steppers, seconds, repeats)
    for v in (peers or {}).values():
        v.close()
    return {b: {"num_envs": num_envs, "env_steps_per_s": r * num_envs, "steps": n}
            for b, (r, n) in res.items()}


def make_gem():
    """gym-electric-motor's Cont-SC-PMSM-v0 and its version, or (None, None) with a message
    when the package is not importable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import gym_electric_motor as gem

            env = gem.make("Cont-SC-PMSM-v0")
    except Exception as e:  # noqa: BLE001  (any import failure means: skip)
        print(f"gym-electric-motor not importable ({type(e).__name__}: {e}); "
              "pip install gym-electric-motor to include it")
        return None, None
    return env, getattr(gem, "__version__", "?")


def bench_memory(num_envs: int = 4096, steps: int = 5, backend: str | None = None) -> dict:
    rss0 = _rss_mb()
    tracemalloc.start()
    venv = gym.make_vec("PiezoLegs-v0", num_envs=num_envs,
                        **({} if backend is None else {"backend": backend}))
    venv.reset(seed=0)
    a = np.zeros((num_envs, 4), np.float32)
    for _ in range(steps):
        venv.step(a)
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss1 = _rss_mb()
    venv.close()
    return {"num_envs": num_envs, "backend": backend, "tracemalloc_peak_mb": peak / 2**20,
            "tracemalloc_current_mb": current / 2**20, "rss_growth_mb": rss1 - rss0}


def _backends(spec: str) -> list[str]:
    names = [b.strip() for b in spec.split(",") if b.strip()]
    have = available_backends()
    out = []
    for b in names:
        if b not in have:
            print(f"backend {b!r} is not available here (have {have}); skipped")
        elif b not in out:
            out.append(b)
    if not out:
        raise SystemExit(f"no backend to measure among {names} (have {have})")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--seconds", type=float, default=3.0, help="time per env and row [s]")
    ap.add_argument("--repeats", type=int, default=6, help="interleaved rounds per row")
    ap.add_argument("--backend", default="numpy,numba",
                    help="physics backends, comma-separated (default: numpy,numba)")
    ap.add_argument("--blas-threads", help="BLAS threads (set before numpy loads)")
    args = ap.parse_args(argv)
    s, reps = args.seconds, max(1, args.repeats)
    backends = _backends(args.backend)
    ref = backends[0]

    rss_start = _rss_mb()
    load0 = tuple(round(x, 2) for x in os.getloadavg())
    rows = []  # (name, rate, unit, note)

    def ratio_note(res: dict, b: str, key: str) -> str:
        if b == ref or len(backends) == 1:
            return ""
        return f"{b}/{ref} x{res[b][key] / res[ref][key]:.2f}"

    gem_env, gem_version = make_gem()  # stepped in the same rounds as the single env
    with warnings.catch_warnings():  # (gym-electric-motor warns on every step)
        warnings.simplefilter("ignore")
        single = bench_single("PiezoLegs-v0", s, reps, backends,
                              peers=None if gem_env is None else {"gem": gem_env})
    gem = single.pop("gem", None)
    if gem is not None:
        gem["version"] = gem_version
    for b in backends:
        single[b]["real_time_factor"] = single[b]["steps_per_s"] * PERIOD
        rows.append((f"PiezoLegs-v0 single (gym.make) [{b}]", single[b]["steps_per_s"],
                     "steps/s", f"RTF {single[b]['real_time_factor']:.3f}  "
                     + ratio_note(single, b, "steps_per_s")))
    wave = bench_single("PiezoLegsWaveform-v0", s, reps, backends)
    for b in backends:
        rows.append((f"PiezoLegsWaveform-v0 single [{b}]", wave[b]["steps_per_s"], "cycles/s",
                     ratio_note(wave, b, "steps_per_s")))
    vec, cart = {}, {}
    for n in VECTOR_SIZES:  # CartPole-v1's native vector env in the same rounds (256, 1024)
        peers = {"cartpole": _cartpole(n)} if n in (256, 1024) else None
        vec[n] = r = bench_vector("PiezoLegs-v0", n, s, reps, backends, peers=peers)
        if peers:
            cart[n] = r.pop("cartpole")
        for b in backends:
            r[b]["real_time_factor_per_env"] = r[b]["env_steps_per_s"] / n * PERIOD
            rows.append((f"PiezoLegsVectorEnv N={n} [{b}]", r[b]["env_steps_per_s"],
                         "env-steps/s", f"x{r[b]['env_steps_per_s'] / single[b]['steps_per_s']:.1f}"
                         f" single  " + ratio_note(r, b, "env_steps_per_s")))
    kern = bench_kernel(1024, s, reps, backends, peers={"cartpole": _cartpole(1024)})
    cart_kern = kern.pop("cartpole")
    for b in backends:
        share = vec[1024][b]["env_steps_per_s"] / kern[b]["env_steps_per_s"]
        rows.append((f"physics alone of make_vec N=1024 [{b}]", kern[b]["env_steps_per_s"],
                     "env-steps/s", f"make_vec reaches {share:.2f} of it"))
    pend = bench_single("Pendulum-v1", s, reps)[None]
    rows.append(("Gymnasium Pendulum-v1 single", pend["steps_per_s"], "steps/s", ""))
    if gem is not None:
        rows.append(("gym-electric-motor Cont-SC-PMSM-v0 single", gem["steps_per_s"],
                     "steps/s", "in the single env's rounds"))
    for n in (256, 1024):
        rows.append((f"CartPole-v1 make_vec vector_entry_point N={n}",
                     cart[n]["env_steps_per_s"], "env-steps/s", f"in the N={n} rounds"))
    rows.append(("CartPole-v1 make_vec vector_entry_point N=1024", cart_kern["env_steps_per_s"],
                 "env-steps/s", "in the physics-alone rounds"))
    mem = {b: bench_memory(backend=b) for b in backends}

    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"\nBLAS threads: {blas}; load average before the run: {load0}; "
          f"best of {reps} interleaved rounds of {s / reps:.2f} s per env")
    print(f"{'benchmark':<52} {'rate':>14}  {'unit':<12} note")
    print("-" * 100)
    for name, rate, unit, note in rows:
        print(f"{name:<52} {rate:>14,.0f}  {unit:<12} {note}")
    for b in backends:
        print(f"{f'memory at N=4096 [{b}] (tracemalloc peak)':<52} "
              f"{mem[b]['tracemalloc_peak_mb']:>14.1f}  MB")
        print(f"{f'memory at N=4096 [{b}] (RSS growth)':<52} {mem[b]['rss_growth_mb']:>14.1f}  MB")

    ratios: dict = {}
    for b in backends:
        sb = single[b]["steps_per_s"]
        v1024 = vec[1024][b]["env_steps_per_s"]
        ratios[b] = {
            "single_vs_gem": sb / gem["steps_per_s"] if gem else None,
            "single_vs_pendulum": sb / pend["steps_per_s"],
            "vector1024_vs_single": v1024 / sb,
            "vector256_vs_cartpole256": vec[256][b]["env_steps_per_s"]
            / cart[256]["env_steps_per_s"],
            "vector1024_vs_cartpole1024": v1024 / cart[1024]["env_steps_per_s"],
            "physics_alone1024_vs_cartpole1024": kern[b]["env_steps_per_s"]
            / cart_kern["env_steps_per_s"],
        }
        if b != ref:
            ratios[b][f"single_vs_{ref}"] = sb / single[ref]["steps_per_s"]
            for n in VECTOR_SIZES:
                ratios[b][f"vector{n}_vs_{ref}"] = (vec[n][b]["env_steps_per_s"]
                                                    / vec[n][ref]["env_steps_per_s"])
    targets = {}
    for b in backends:
        sb, v1024 = single[b]["steps_per_s"], vec[1024][b]["env_steps_per_s"]
        t = {
            "single >= gem": None if gem is None else sb >= gem["steps_per_s"],
            "single >= 3 x gem": None if gem is None else sb >= 3 * gem["steps_per_s"],
            "make_vec N=1024 >= 0.25 x CartPole-v1": ratios[b]["vector1024_vs_cartpole1024"]
            >= 0.25,
            "vector N=1024 >= 500k env-steps/s": v1024 >= 5e5,
            "vector N=1024 >= 50 x single": v1024 / sb >= 50,
            "memory N=4096 < 200 MB": max(mem[b]["tracemalloc_peak_mb"],
                                          mem[b]["rss_growth_mb"]) < 200,
        }
        if b != ref:
            for n in VECTOR_SIZES:
                t[f"make_vec N={n} >= 5 x {ref}"] = ratios[b][f"vector{n}_vs_{ref}"] >= 5
        targets[b] = t
    print("\nratios (same run, same machine):")
    for b in backends:
        for k, v in ratios[b].items():
            print(f"  [{b}] {k:<30} {'n/a' if v is None else f'{v:.2f}'}")
    print("targets:")
    for b in backends:
        for k, v in targets[b].items():
            print(f"  [{b}] {k:<38} {'n/a' if v is None else ('met' if v else 'NOT met')}")
    if args.json:
        out = {
            "machine": {"platform": platform.platform(), "processor": platform.processor(),
                        "cpus": os.cpu_count(), "python": platform.python_version(),
                        "numpy": np.__version__, "gymnasium": gym.__version__,
                        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
                        "load_average": os.getloadavg()},
            "seconds_per_row": s, "repeats": reps, "backends": backends,
            "interpreter_rss_mb": rss_start,
            "single": single, "waveform_single": wave,
            "vector": {str(k): v for k, v in vec.items()},
            "pendulum": pend, "gym_electric_motor": gem,
            "cartpole_vector": {str(k): v for k, v in cart.items()},
            "cartpole_vector1024_physics_rounds": cart_kern,
            "physics_alone_vector1024": kern,
            "memory": mem, "ratios": ratios, "targets": targets,
        }
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
        print(f"written {args.json}")


if __name__ == "__main__":
    main()
