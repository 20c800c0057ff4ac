"""Store reference outputs of the code as it stands, for refactors to prove themselves.

    python tests/reference/make_reference.py      # writes tests/reference/reference.npz

What is stored (see ``tests/test_reference.py`` for the comparisons):

* env trajectories: PiezoLegs-v0 in every action mode (channels, electrodes, waveform),
  three seeds, actions from a fixed generator, plus variants (domain randomisation and
  sensor noise, Coulomb and LuGre friction, 'full' observation with the load); per step the
  observation, reward, terminated, truncated and every numeric info entry, and the rod
  position of the core's state;
* ``simulate`` outputs (every StepOutputs field) under the paper trapezoid at 0, 2, 4, 6 N
  for every friction law, and under a per-motor electrode function;
* the open-loop baselines: the drives a quick-budget sweep found at 0, 2, 4, 6 N lifting and
  lowering, and each baseline's speed, power and slew use at those loads.

Regenerate only from a commit whose behaviour is the reference.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

OUT = Path(__file__).with_name("reference.npz")
SEEDS = (0, 1, 2)
LOADS = (0.0, 2.0, 4.0, 6.0)

# the reference was written when 'slip' was the default law: every case names its law
ENV_CASES = {
    "channels": dict(kwargs={"friction": "slip"}, steps=120),
    "electrodes": dict(kwargs={"action_mode": "electrodes", "friction": "slip"}, steps=120),
    "waveform": dict(kwargs={"action_mode": "waveform", "friction": "slip"}, steps=12),
    "randomized": dict(kwargs={"randomize": True, "position_noise": 2e-9, "friction": "slip"},
                       steps=120),
    "coulomb": dict(kwargs={"friction": "coulomb"}, steps=80),
    "lugre": dict(kwargs={"friction": "lugre"}, steps=80),
    "full_lower": dict(kwargs={"observe": "full", "observe_load": True, "direction": "lower",
                               "load": 3.0, "friction": "slip"}, steps=80),
}


def env_case(kwargs: dict, steps: int, seed: int) -> dict[str, np.ndarray]:
    import gymnasium as gym

    import piezo_env  # noqa: F401  (registers the ids)

    env_id = "PiezoLegsWaveform-v0" if kwargs.get("action_mode") == "waveform" else "PiezoLegs-v0"
    kw = {k: v for k, v in kwargs.items() if not (env_id.startswith("PiezoLegsWave")
                                                  and k == "action_mode")}
    env = gym.make(env_id, **kw)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(1000 + seed)
    rec: dict[str, list] = {"obs": [obs], "reward": [], "terminated": [], "truncated": [],
                            "rod_x": [env.unwrapped._core.state.rod_x.copy()]}
    for k, v in info.items():
        rec[f"reset_{k}"] = [np.asarray(v, float)]
    for _ in range(steps):
        a = rng.uniform(-1.2, 1.2, env.action_space.shape)  # some outside [-1, 1]
        obs, r, term, trunc, info = env.step(a)
        rec["obs"].append(obs)
        rec["reward"].append(r)
        rec["terminated"].append(term)
        rec["truncated"].append(trunc)
        rec["rod_x"].append(env.unwrapped._core.state.rod_x.copy())
        for k, v in info.items():
            rec.setdefault(f"info_{k}", []).append(np.asarray(v, float))
    env.close()
    return {k: np.asarray(v, float) for k, v in rec.items()}


def simulate_cases() -> dict[str, np.ndarray]:
    from piezo_env.physics import Trapezoid, simulate

    out = {}
    for law in ("slip", "coulomb", "lugre"):
        res = simulate(drive=Trapezoid(), load=list(LOADS), duration=0.004, friction=law,
                       record_every=2)
        out[f"sim_{law}_t"] = res.t
        for name, arr in res.outputs._asdict().items():
            out[f"sim_{law}_{name}"] = np.asarray(arr)
    amp = np.array([[12.0], [18.0]])

    def electrodes(t):  # per-motor electrode voltages (2, 8)
        ph = 2 * np.pi * 1200.0 * t + np.arange(8) * np.pi / 4
        return amp * (1.0 + np.sin(ph))

    res = simulate(load=[1.0, 5.0], duration=0.003, electrodes=electrodes, direction="lower",
                   friction="slip")
    out["sim_func_t"] = res.t
    for name, arr in res.outputs._asdict().items():
        out[f"sim_func_{name}"] = np.asarray(arr)
    return out


def baseline_cases() -> dict[str, np.ndarray]:
    import os
    import tempfile

    try:  # the layout before and after agents/ was cut by purpose
        from agents.openloop import baselines as bl
    except ImportError:
        from agents import baselines as bl
    from piezo_env.physics.params import calibrated_params

    os.environ["PIEZO_BASELINE_CACHE"] = tempfile.mkdtemp()
    params = calibrated_params()
    out = {}
    for d in ("lift", "lower"):
        s = bl.SweepSettings(loads=LOADS, direction=d, budget=bl.Budget.quick(),
                             friction="slip")
        data = bl.compute_sweep(params, s, log=lambda *a: None)
        names = list(bl.BASELINES)
        drives = {n: [r["drive"] for r in data["baselines"][n]] for n in names}
        out[f"baseline_{d}_drives"] = np.array(json.dumps(drives))
        for key in ("speed_mm_s", "electrical_power_w", "current_limit_use"):
            out[f"baseline_{d}_{key}"] = np.array(
                [[r[key] for r in data["baselines"][n]] for n in names])
    return out


def main() -> None:
    data: dict[str, np.ndarray] = {}
    for case, spec in ENV_CASES.items():
        for seed in SEEDS:
            for k, v in env_case(spec["kwargs"], spec["steps"], seed).items():
                data[f"env_{case}_{seed}_{k}"] = v
    data.update(simulate_cases())
    data.update(baseline_cases())
    np.savez_compressed(OUT, **data)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e6:.2f} MB, {len(data)} arrays)")


if __name__ == "__main__":
    main()
