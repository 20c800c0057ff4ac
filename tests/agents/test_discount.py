"""The load-dependent discount (ppo.gamma_by_load): GAE with a discount per transition
against SB3's own buffer at each constant discount, a whole training run against a plain
run at the same discount, the wiring of the env's loads into the discounts, bad tables."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

from agents.rl.checkpoints import load_model
from agents.rl.config import ConfigError, from_dict
from agents.rl.discount import LoadDiscountBuffer, gamma_of_load
from agents.rl.train import train


def _fill(buf, data):
    for step in range(buf.buffer_size):
        r, start, v = data["rewards"][step], data["starts"][step], data["values"][step]
        buf.add(np.zeros((buf.n_envs, 2), np.float32), np.zeros((buf.n_envs, 1), np.float32),
                r, start, torch.as_tensor(v), torch.zeros(buf.n_envs))


def test_gae_with_a_discount_per_env_equals_sb3_at_each_discount():
    """Env 0 discounted by 0.9, env 1 by 0.99 (episode boundaries inside the buffer): each
    column equals SB3's RolloutBuffer with that scalar gamma, to float32 rounding."""
    rng = np.random.default_rng(0)
    n, envs = 64, 2
    data = {"rewards": rng.normal(size=(n, envs)).astype(np.float32),
            "starts": (rng.random((n, envs)) < 0.05).astype(np.float32),
            "values": rng.normal(size=(n, envs)).astype(np.float32)}
    last_v, dones = torch.as_tensor(rng.normal(size=envs)), np.array([False, True])
    obs_space = spaces.Box(-1, 1, (2,))
    act_space = spaces.Box(-1, 1, (1,))
    mine = LoadDiscountBuffer(n, obs_space, act_space, n_envs=envs, gamma=0.5,
                              gae_lambda=0.95)
    _fill(mine, data)
    mine.gammas[:, 0], mine.gammas[:, 1] = 0.9, 0.99
    mine.compute_returns_and_advantage(last_v, dones)
    for col, g in ((0, 0.9), (1, 0.99)):
        ref = RolloutBuffer(n, obs_space, act_space, n_envs=envs, gamma=g, gae_lambda=0.95)
        _fill(ref, data)
        ref.compute_returns_and_advantage(last_v, dones)
        np.testing.assert_allclose(mine.advantages[:, col], ref.advantages[:, col],
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(mine.returns[:, col], ref.returns[:, col],
                                   rtol=1e-5, atol=1e-6)


def test_gamma_of_load_interpolates_and_holds_the_ends():
    table = [(0.0, 0.99), (1.0, 0.98)]
    np.testing.assert_allclose(gamma_of_load(table, [0.0, 0.5, 1.0, 6.0]),
                               [0.99, 0.985, 0.98, 0.98], rtol=0, atol=1e-15)


def test_a_constant_table_trains_as_that_discount(tiny_config, tmp_path):
    """ppo.gamma 0.99 with gamma_by_load [[0, 0.9]] must train as ppo.gamma 0.9: every
    transition, and the value bootstrap of the time-limit truncated episodes (200 control
    steps, in the second of two rollouts), discounted by 0.9. Reward normalisation (whose
    scaling follows ppo.gamma) is off, the learning rate constant (a linear schedule is 0
    at the last update). The parameters agree to 1e-6 in their L2 distance: the truncation
    correction adds (0.9 - 0.99) V before SB3's 0.99 V, which differs from 0.9 V in the
    last bits (measured 9e-8); without the correction they are 2e-5 apart."""
    tiny = yaml.safe_load(tiny_config.read_text())
    base = {**tiny, "normalize": {"obs": True, "reward": False}, "eval": {"freq": 0}}
    ppo = {**tiny["ppo"], "lr_schedule": "constant"}
    plain = from_dict({**base, "ppo": {**ppo, "gamma": 0.9}})
    table = from_dict({**base, "ppo": {**ppo, "gamma": 0.99, "gamma_by_load": [[0.0, 0.9]]}})
    from stable_baselines3.common.callbacks import BaseCallback

    buffers = []

    class Buffer(BaseCallback):
        def _on_step(self):
            buffers.append(type(self.model.rollout_buffer))
            return True

    train(plain, tmp_path / "plain", log=lambda *a: None)
    train(table, tmp_path / "table", log=lambda *a: None, extra_callbacks=[Buffer()])
    assert set(buffers) == {LoadDiscountBuffer}
    m_plain = load_model(tmp_path / "plain" / "final_model.zip")
    m_table = load_model(tmp_path / "table" / "final_model.zip")
    dist = sum(float(((a - b) ** 2).sum().detach()) for a, b in
               zip(m_plain.policy.parameters(), m_table.policy.parameters(), strict=True))
    assert dist ** 0.5 < 1e-6


def test_the_discounts_follow_each_steps_load(tiny_config, tmp_path):
    """The buffer's discounts at every step are gamma(L) of the load each env reported."""
    from stable_baselines3.common.callbacks import BaseCallback

    tiny = yaml.safe_load(tiny_config.read_text())
    table = [[0.0, 0.9], [4.0, 0.99]]
    seen = {"loads": [], "gammas": []}

    class Grab(BaseCallback):
        def _on_step(self):
            seen["loads"].append([i["load_n"] for i in self.locals["infos"]])
            return True

        def _on_rollout_end(self):
            seen["gammas"].append(self.model.rollout_buffer.gammas.copy())

    cfg = from_dict({**tiny, "total_timesteps": 1024, "eval": {"freq": 0},
                     "ppo": {**tiny["ppo"], "gamma_by_load": table}})
    train(cfg, tmp_path / "run", log=lambda *a: None, extra_callbacks=[Grab()])
    loads = np.array(seen["loads"])  # (steps, envs)
    gammas = np.concatenate(seen["gammas"])
    assert loads.shape == gammas.shape and np.ptp(loads) > 1.0  # drawn loads differ
    np.testing.assert_allclose(gammas, 0.9 + 0.09 * np.clip(loads / 4.0, 0, 1), rtol=1e-6)


@pytest.mark.parametrize("table", [[], [[1.0, 0.9], [0.5, 0.95]], [[0.0, 1.5]],
                                   [[-1.0, 0.9]], [[0.0]], "0.9"])
def test_bad_tables_are_refused_naming_the_key(tiny_config, table):
    tiny = yaml.safe_load(tiny_config.read_text())
    with pytest.raises(ConfigError, match="ppo.gamma_by_load"):
        from_dict({**tiny, "ppo": {**tiny["ppo"], "gamma_by_load": table}})


def test_reward_scale_weighs_each_reward_by_its_discount(tiny_config, tmp_path):
    """ppo.gamma_reward_scale: the first rollout (8 envs x 128 steps, no episode ends:
    episodes are 200 control steps) of two runs with the same seed, one scaled and one
    not, differs only in the stored rewards, and those by (1 - gamma(L)) / (1 - gamma)
    of each step's load, to float32 rounding (rtol 1e-6). Reward normalisation is off,
    so the stored reward is the env's."""
    from stable_baselines3.common.callbacks import BaseCallback

    tiny = yaml.safe_load(tiny_config.read_text())
    table = [[0.0, 0.99], [4.0, 0.9]]

    def first_rollout(scale, out):
        seen = {"loads": []}

        class Grab(BaseCallback):
            def _on_step(self):
                if "rewards" not in seen:
                    seen["loads"].append([i["load_n"] for i in self.locals["infos"]])
                return True

            def _on_rollout_end(self):
                buf = self.model.rollout_buffer
                seen.setdefault("rewards", buf.rewards.copy())
                seen.setdefault("obs", buf.observations.copy())

        cfg = from_dict({**tiny, "total_timesteps": 1024, "eval": {"freq": 0},
                         "normalize": {"obs": True, "reward": False},
                         "ppo": {**tiny["ppo"], "gamma": 0.98, "gamma_by_load": table,
                                 "gamma_reward_scale": scale}})
        train(cfg, tmp_path / out, log=lambda *a: None, extra_callbacks=[Grab()])
        return seen

    plain, scaled = first_rollout(False, "plain"), first_rollout(True, "scaled")
    np.testing.assert_array_equal(plain["obs"], scaled["obs"])
    loads = np.array(plain["loads"])
    weight = (1.0 - gamma_of_load(table, loads)) / (1.0 - 0.98)
    assert np.ptp(weight) > 1.0 and np.all(np.abs(plain["rewards"]) > 0)
    np.testing.assert_allclose(scaled["rewards"], plain["rewards"] * weight, rtol=1e-6)


@pytest.mark.parametrize("ppo", [{"gamma_reward_scale": True},
                                 {"gamma_reward_scale": True, "gamma_by_load": [[0.0, 1.0]]},
                                 {"gamma_reward_scale": True, "gamma": 1.0,
                                  "gamma_by_load": [[0.0, 0.99]]}])
def test_reward_scale_needs_a_table_below_one(tiny_config, ppo):
    tiny = yaml.safe_load(tiny_config.read_text())
    with pytest.raises(ConfigError, match="ppo.gamma_reward_scale"):
        from_dict({**tiny, "ppo": {**tiny["ppo"], **ppo}})
