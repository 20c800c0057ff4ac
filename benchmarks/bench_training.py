"""Training speed: PPO frames per second on PiezoLegs-v0 beside PPO on CartPole-v1, and the
wall-clock time until the policy first reaches ``--ratio`` (default 0.99) x the tuned
trapezoid's speed at 4 N lifting.

Run: python benchmarks/bench_training.py [--config configs/ppo_quick.yaml]
     [--max-steps 3000000] [--eval-every 250000] [--fps-steps 100000]
     [--backends numba] [--ratio 0.99] [--json PATH]

* PPO fps: ``--fps-steps`` PPO steps on the piezo config's env (the batched SB3 VecEnv)
  and on CartPole-v1 (SB3 ``make_vec_env(n_envs=8)``, the SB3 PPO defaults with
  n_steps=256; and with the piezo config's PPO settings and env count), timed in the same
  run on the same machine; with ``--backends numpy,numba`` the piezo figure once per
  physics backend.
* Time to beat: trains the config (one ``learn`` over ``--max-steps``, its schedules as in
  piezo-train) and every ``--eval-every`` steps plays one deterministic episode at
  L0 = 4 N (lifting, nominal motor); its speed over the second half of the episode is
  compared with ``--ratio`` x the tuned trapezoid's at 4 N (the cached baseline sweep of
  ``agents.openloop.baselines`` under the same env limits). Reports the first training wall
  time (the probes' episodes excluded) and step count at which the policy reaches it, or
  that it never did (``--max-steps 0``: skipped).
No assertions; prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see README, Speed

import numpy as np  # noqa: E402

from agents.openloop import baselines as bl  # noqa: E402
from agents.rl.build import build_model, make_vec_env, wrap_normalize  # noqa: E402
from agents.rl.config import load_config  # noqa: E402
from agents.rl.resolve import env_config  # noqa: E402

LOAD = 4.0


def tuned_speed_at(cfg, load: float = LOAD) -> float:
    """The tuned trapezoid's lifting speed at ``load`` [mm/s] under the env's limits."""
    ec = env_config(cfg, direction="lift", randomize=False, load=None)
    # piezo-eval's default sweep (0, 1, ..., 7 N; cached): the same tuned trapezoid the
    # evaluation compares with, not a separate single-load optimisation
    loads = tuple(float(x) for x in range(8))
    s = bl.SweepSettings(loads=loads, direction="lift", load_range=tuple(ec.load_range),
                         limits=ec.limits,
                         duration=ec.episode_duration, waveform_samples=ec.waveform_samples,
                         friction=ec.friction, dt=ec.dt)
    sweep = bl.baseline_sweep(ec.motor_params, s, log=lambda *a: None)
    return float(sweep["baselines"]["tuned"][loads.index(float(load))]["speed_mm_s"])


def policy_speed(model, train_env, cfg, load: float = LOAD) -> float:
    """Deterministic episode at ``load``: rod speed over the second half [mm/s]."""
    from stable_baselines3.common.vec_env import VecNormalize

    env = make_vec_env(cfg, 1, seed=123, load=load, randomize=False)
    if isinstance(train_env, VecNormalize):
        norm = VecNormalize(env, training=False, norm_obs=train_env.norm_obs,
                            norm_reward=False, clip_obs=train_env.clip_obs)
        norm.obs_rms = train_env.obs_rms
        env = norm
    obs = env.reset()
    speeds, durs = [], []
    done = np.array([False])
    while not done[0]:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, done, infos = env.step(action)
        speeds.append(infos[0]["rod_speed_mps"])
        durs.append(infos[0]["time_s"])
    env.close()
    t_end = np.array(durs)
    t_start = np.concatenate([[0.0], t_end[:-1]])
    w = t_start >= 0.5 * t_end[-1] - 1e-12
    d = t_end[w] - t_start[w]
    return float((np.array(speeds)[w] * d).sum() / d.sum() * 1e3)


def ppo_fps(model, steps: int) -> float:
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/ppo_quick.yaml")
    ap.add_argument("--max-steps", type=int, default=3_000_000)
    ap.add_argument("--eval-every", type=int, default=250_000)
    ap.add_argument("--fps-steps", type=int, default=100_000)
    ap.add_argument("--backends", default="numba",
                    help="physics backends whose PPO fps to measure, comma-separated "
                         "(e.g. numpy,numba); the time to beat uses the first")
    ap.add_argument("--ratio", type=float, default=0.99,
                    help="the policy's speed to reach, as a fraction of the tuned trapezoid's")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    if not 0.0 < args.ratio <= 2.0:
        ap.error(f"--ratio = {args.ratio!r} is invalid: it must be in (0, 2]")

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    cfg = load_config(args.config)
    torch.set_num_threads(max(1, int(cfg.torch_threads)))
    tuned = tuned_speed_at(cfg)

    # --- fps, side by side ---
    backends = [b for b in args.backends.split(",") if b]
    fps_by_backend = {}
    for b in backends:
        cfg_b = dataclasses.replace(cfg, env={**cfg.env, "backend": b})
        venv = wrap_normalize(make_vec_env(cfg_b, cfg.n_envs, cfg.seed), cfg_b)
        fps_by_backend[b] = ppo_fps(build_model(cfg_b, venv), args.fps_steps)
    fps_piezo = fps_by_backend[backends[0]]
    cfg = dataclasses.replace(cfg, env={**cfg.env, "backend": backends[0]})
    cart = PPO("MlpPolicy", sb3_make_vec_env("CartPole-v1", n_envs=8, seed=0), n_steps=256,
               seed=0, verbose=0, device="cpu")
    fps_cart = ppo_fps(cart, args.fps_steps)
    # the same PPO settings and env count as the piezo config: isolates the env's cost
    cart_same = build_model(cfg, sb3_make_vec_env("CartPole-v1", n_envs=cfg.n_envs, seed=0))
    fps_cart_same = ppo_fps(cart_same, args.fps_steps)

    # --- time until the policy beats the tuned trapezoid at 4 N ---
    # one learn() call over --max-steps (the config's schedules as in piezo-train); a
    # callback evaluates every --eval-every steps and stops the run once the policy wins
    from stable_baselines3.common.callbacks import BaseCallback

    venv = wrap_normalize(make_vec_env(cfg, cfg.n_envs, cfg.seed), cfg)
    model = build_model(cfg, venv)
    history: list[dict] = []
    state = {"next": args.eval_every, "beaten": None, "t0": time.perf_counter(),
             "eval_s": 0.0}

    class Probe(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps < state["next"]:
                return True
            state["next"] += args.eval_every
            t_eval = time.perf_counter()
            v = policy_speed(self.model, venv, cfg)
            state["eval_s"] += time.perf_counter() - t_eval
            # wall time of training alone (the probes' own episodes excluded)
            wall = time.perf_counter() - state["t0"] - state["eval_s"]
            history.append({"steps": int(self.num_timesteps), "wall_s": wall,
                            "speed_mm_s": v})
            print(f"  {self.num_timesteps:>9d} steps {wall:7.1f} s: {v:6.2f} mm/s at "
                  f"{LOAD} N (tuned {tuned:.2f})", flush=True)
            if v >= args.ratio * tuned:
                state["beaten"] = history[-1]
                return False
            return True

    if args.max_steps > 0:
        model.learn(args.max_steps, callback=Probe())
    beaten = state["beaten"]

    print(f"\nPPO frames/s: PiezoLegs ({cfg.env_id}, {cfg.n_envs} envs) {fps_piezo:,.0f}; "
          f"CartPole-v1 (8 envs, SB3 defaults) {fps_cart:,.0f} (ratio "
          f"{fps_piezo / fps_cart:.2f}); CartPole-v1 with the piezo config's PPO settings "
          f"{fps_cart_same:,.0f} (ratio {fps_piezo / fps_cart_same:.2f})")
    for b, fps in fps_by_backend.items():
        print(f"  PPO frames/s with the {b} backend: {fps:,.0f}")
    if args.max_steps <= 0:
        pass
    elif beaten:
        print(f"reached {args.ratio:g} x the tuned trapezoid at {LOAD} N after "
              f"{beaten['wall_s']:.1f} s ({beaten['steps']:,} steps)")
    else:
        best = max((h["speed_mm_s"] for h in history), default=float("nan"))
        print(f"did not reach {args.ratio:g} x the tuned trapezoid ({tuned:.2f} mm/s) at "
              f"{LOAD} N within "
              f"{args.max_steps:,} steps; best {best:.2f} mm/s ({best / tuned:.0%})")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump({"config": args.config, "tuned_mm_s": tuned, "ratio": args.ratio,
                       "ppo_fps_piezo": fps_piezo,
                       "ppo_fps_by_backend": fps_by_backend,
                       "ppo_fps_cartpole": fps_cart, "ppo_fps_cartpole_same": fps_cart_same,
                       "beaten": beaten, "history": history},
                      f, indent=2)


if __name__ == "__main__":
    main()
