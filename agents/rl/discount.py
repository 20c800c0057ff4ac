"""A discount factor that depends on the hanging weight (``ppo.gamma_by_load``).

One discount does not suit every load of the speed task: at 0 N the best cycle pays off
over more drive cycles than gamma 0.98's horizon of about 50 control steps sees, while
gamma 0.99 learns the heavy loads more slowly (docs/sweeps.md). With ``gamma_by_load``,
each transition is discounted by gamma(L), L the load the env reports for that step
(``load_n`` in its info), interpolated linearly in a table of (load [N], gamma) pairs and
held constant beyond its ends. The value function sees the load in its observation
(``observe_load``), so it can represent the discounted return of each load.

Two pieces: :class:`LoadDiscountBuffer`, SB3's rollout buffer with a discount per stored
transition in the GAE recursion, and :class:`LoadDiscount`, the callback that fills it at
every step and discounts the value bootstrap of time-limit truncated episodes by the same
gamma(L) (SB3 adds ``model.gamma * V(terminal observation)`` to such a reward; the
callback adds the difference to gamma(L) first).

With ``ppo.gamma_reward_scale`` the callback also weighs each reward by (1 - gamma(L)) /
(1 - gamma) before it is stored: a load discounted by 0.99 then has the return scale of
one discounted by ``gamma`` (0.98: half its unscaled returns), so the loads share the
value fit and the advantage normalisation on an equal footing. Within one episode the
load, and so the weight, is constant, so each load's best policy is unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["LoadDiscount", "LoadDiscountBuffer", "gamma_of_load", "check_table"]


def check_table(table, where: str = "ppo.gamma_by_load") -> list[tuple[float, float]]:
    """The (load [N], gamma) table as sorted float pairs; ValueError naming ``where`` and
    the rule when it is not a non-empty list of [load >= 0, gamma in (0, 1]] pairs with
    strictly increasing loads."""
    rule = ("a list of [load_n, gamma] pairs, loads >= 0 N and strictly increasing, "
            "gamma in (0, 1]")
    try:
        pairs = [(float(a), float(b)) for a, b in table]
    except (TypeError, ValueError):
        raise ValueError(f"{where} = {table!r} is invalid: expected {rule}") from None
    ok = bool(pairs) and all(np.isfinite(a) and a >= 0 and np.isfinite(b) and 0 < b <= 1
                             for a, b in pairs)
    ok = ok and all(x[0] < y[0] for x, y in zip(pairs, pairs[1:], strict=False))
    if not ok:
        raise ValueError(f"{where} = {table!r} is invalid: expected {rule}")
    return pairs


def gamma_of_load(table: Sequence[tuple[float, float]], loads) -> np.ndarray:
    """gamma(L) for each load [N]: linear between the table's loads, constant beyond."""
    x = np.array([a for a, _ in table], float)
    y = np.array([b for _, b in table], float)
    return np.interp(np.asarray(loads, float), x, y)


class LoadDiscountBuffer(RolloutBuffer):
    """SB3's rollout buffer with a discount per transition, ``gammas[step, env]`` (filled
    by :class:`LoadDiscount`; the scalar ``gamma`` where it is not)."""

    gammas: np.ndarray

    def reset(self) -> None:
        super().reset()
        self.gammas = np.full((self.buffer_size, self.n_envs), self.gamma, dtype=np.float32)

    def compute_returns_and_advantage(self, last_values, dones: np.ndarray) -> None:
        """GAE(lambda) as SB3 computes it, with gamma of the transition at each step:
        delta_t = r_t + g_t V(s_t+1) (1 - d_t) - V(s_t),
        A_t = delta_t + g_t lambda (1 - d_t) A_t+1."""
        last_values = last_values.clone().cpu().numpy().flatten()
        adv = np.zeros(self.n_envs, dtype=np.float32)
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                nonterminal = 1.0 - dones.astype(np.float32)
                next_values = last_values
            else:
                nonterminal = 1.0 - self.episode_starts[step + 1]
                next_values = self.values[step + 1]
            g = self.gammas[step]
            delta = self.rewards[step] + g * next_values * nonterminal - self.values[step]
            adv = delta + g * self.gae_lambda * nonterminal * adv
            self.advantages[step] = adv
        self.returns = self.advantages + self.values


class LoadDiscount(BaseCallback):
    """Fills :class:`LoadDiscountBuffer`'s discounts from each step's ``load_n`` info and
    discounts truncated episodes' value bootstrap by gamma(L) instead of the model's
    scalar gamma."""

    def __init__(self, table: Sequence[tuple[float, float]], scale_rewards: bool = False):
        super().__init__()
        self.table = check_table(table)
        self.scale_rewards = scale_rewards

    def _on_step(self) -> bool:
        import torch

        buf = self.model.rollout_buffer
        if not isinstance(buf, LoadDiscountBuffer):
            raise TypeError("ppo.gamma_by_load needs the model's rollout buffer to be a "
                            f"LoadDiscountBuffer, got {type(buf).__name__}")
        infos = self.locals["infos"]
        try:
            loads = [info["load_n"] for info in infos]
        except KeyError:
            raise KeyError("ppo.gamma_by_load: the env's step info has no 'load_n'") from None
        g = gamma_of_load(self.table, loads)
        buf.gammas[buf.pos] = g
        rewards, dones = self.locals["rewards"], self.locals["dones"]
        if self.scale_rewards:  # in place: SB3 stores this array after the callbacks
            rewards *= ((1.0 - g) / (1.0 - self.model.gamma)).astype(rewards.dtype)
        for i in np.flatnonzero(dones):
            info = infos[i]
            if info.get("terminal_observation") is None or \
                    not info.get("TimeLimit.truncated", False):
                continue
            obs = self.model.policy.obs_to_tensor(info["terminal_observation"])[0]
            with torch.no_grad():
                v = float(self.model.policy.predict_values(obs)[0])
            rewards[i] += (g[i] - self.model.gamma) * v  # SB3 then adds model.gamma * v
        return True
