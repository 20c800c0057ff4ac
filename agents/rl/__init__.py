"""Reinforcement learning: training configs (dataclasses, one docstring per field) and
``piezo-train`` (SB3 PPO on the batched VecEnv)."""
