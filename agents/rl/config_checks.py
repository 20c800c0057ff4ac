"""The checks of a training config beyond its types: every key's range, the closed-loop
baselines a run may name, and the env section (:func:`agents.rl.config.from_dict` runs
them). Each error is a :class:`~agents.rl.config.ConfigError` that names the key and the
allowed range."""

from __future__ import annotations

from agents.rl.config import (
    DEVICES,
    RESIDUAL_TASKS,
    SEED_MAX,
    ConfigError,
    TrainConfig,
    _nearest,
    env_fields,
)

__all__ = ["check_env", "check_ranges"]


def check_env(cfg: TrainConfig, where: str) -> None:
    """The ``env`` section: known keys, the waveform env's action mode, and the kwargs
    the env itself accepts."""
    from agents.rl.resolve import env_kwargs

    allowed = env_fields()
    for k in cfg.env:
        if k not in allowed:
            raise ConfigError(f"{where}: unknown key 'env.{k}'"
                              f"{_nearest('env.' + str(k), ['env.' + a for a in allowed])}")
    if cfg.env_id == "PiezoLegsWaveform-v0" and cfg.env.get("action_mode", "waveform") \
            != "waveform":
        raise ConfigError(f"{where}: key 'env.action_mode' must be 'waveform' (or absent) "
                          "for env_id PiezoLegsWaveform-v0")
    try:
        env_kwargs(cfg)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{where}: env: {e}") from None


def check_ranges(cfg: TrainConfig, where: str) -> None:
    """Value ranges of every non-env key (the env checks its own)."""
    import math

    def need(key: str, ok: bool, rule: str) -> None:
        if not ok:
            value = cfg
            for part in key.split("."):
                value = getattr(value, part)
            raise ConfigError(f"{where}: key '{key}' = {value!r} is out of range: it must "
                              f"be {rule}")

    def finite(x) -> bool:
        return isinstance(x, (int, float)) and math.isfinite(x)

    p, pol, n, e = cfg.ppo, cfg.policy, cfg.normalize, cfg.eval
    need("n_envs", cfg.n_envs >= 1, "an integer >= 1")
    need("total_timesteps", cfg.total_timesteps >= 1, "an integer >= 1")
    need("seed", 0 <= cfg.seed <= SEED_MAX, f"an integer in [0, {SEED_MAX}] (2**32 - 1)")
    need("torch_threads", cfg.torch_threads >= 0,
         "an integer >= 1, or 0 for torch's default")
    need("checkpoint_freq", cfg.checkpoint_freq >= 0, "an integer >= 0 (0: no checkpoints)")
    dev = cfg.device
    need("device", dev in DEVICES or (dev.startswith("cuda:") and dev[5:].isdigit()),
         "one of " + ", ".join(repr(d) for d in DEVICES) + " or 'cuda:N'")
    need("ppo.learning_rate", finite(p.learning_rate) and p.learning_rate > 0,
         "a finite number > 0")
    need("ppo.n_steps", p.n_steps >= 2, "an integer >= 2")
    need("ppo.batch_size", p.batch_size >= 2, "an integer >= 2")
    rollout = p.n_steps * cfg.n_envs
    need("ppo.batch_size", p.batch_size <= rollout,
         f"at most the rollout size n_steps * n_envs = {p.n_steps} * {cfg.n_envs} = "
         f"{rollout}")
    need("ppo.batch_size", rollout % p.batch_size != 1,
         f"such that the rollout size n_steps * n_envs = {rollout} does not leave a "
         "minibatch of a single sample (ideally a divisor of it)")
    need("ppo.n_epochs", p.n_epochs >= 1, "an integer >= 1")
    need("ppo.gamma", finite(p.gamma) and 0 < p.gamma <= 1, "in (0, 1]")
    need("ppo.gae_lambda", finite(p.gae_lambda) and 0 <= p.gae_lambda <= 1, "in [0, 1]")
    need("ppo.clip_range", finite(p.clip_range) and p.clip_range > 0, "a finite number > 0")
    need("ppo.ent_coef", finite(p.ent_coef) and p.ent_coef >= 0, "a finite number >= 0")
    need("ppo.vf_coef", finite(p.vf_coef) and p.vf_coef >= 0, "a finite number >= 0")
    need("ppo.max_grad_norm", finite(p.max_grad_norm) and p.max_grad_norm > 0,
         "a finite number > 0")
    need("ppo.target_kl", p.target_kl is None or (finite(p.target_kl) and p.target_kl > 0),
         "null (no early stop) or a finite number > 0")
    if p.gamma_by_load is not None:
        from agents.rl.discount import check_table

        try:
            check_table(p.gamma_by_load)
        except ValueError as e:
            raise ConfigError(f"{where}: key {e}") from None
    if p.gamma_reward_scale:
        need("ppo.gamma_reward_scale", p.gamma_by_load is not None,
             "false unless ppo.gamma_by_load is set (it scales by that table's discounts)")
        need("ppo.gamma_reward_scale", p.gamma < 1
             and all(float(g) < 1 for _, g in p.gamma_by_load),
             "false unless ppo.gamma and every gamma of ppo.gamma_by_load are below 1")
    need("ppo.policy_warmup", 0 <= p.policy_warmup <= cfg.total_timesteps,
         f"an integer in [0, total_timesteps = {cfg.total_timesteps}]")
    need("ppo.sde_sample_freq", p.sde_sample_freq >= -1,
         "an integer >= 1, or -1 (once per rollout)")
    for name in ("net_arch", "vf_arch"):
        arch = getattr(pol, name)
        for i, w in enumerate(arch or ()):
            if w < 1:
                raise ConfigError(f"{where}: key 'policy.{name}[{i}]' = {w!r} is out of "
                                  "range: layer widths must be integers >= 1")
    need("policy.log_std_init", finite(pol.log_std_init), "a finite number")
    need("normalize.clip_obs", finite(n.clip_obs) and n.clip_obs > 0, "a finite number > 0")
    need("normalize.clip_reward", finite(n.clip_reward) and n.clip_reward > 0,
         "a finite number > 0")
    need("eval.freq", e.freq >= 0, "an integer >= 0 (0: no evaluation)")
    need("eval.n_episodes", e.n_episodes >= 1, "an integer >= 1")
    r = cfg.residual
    need("residual.scale", finite(r.scale) and 0 < r.scale <= 2, "in (0, 2]")
    need("residual.limit", finite(r.limit) and 0 < r.limit <= 1, "in (0, 1]")
    need("residual.gate", isinstance(r.gate, bool), "true or false")
    im = cfg.imitate
    for sec in ("residual", "imitate"):
        need(f"{sec}.baseline", getattr(cfg, sec).baseline == "none"
             or cfg.env_id in RESIDUAL_TASKS, "'none' for env_id " + repr(cfg.env_id)
             + " ('pmd' needs one of " + ", ".join(RESIDUAL_TASKS) + ")")
    need("imitate.baseline", im.baseline == "none" or r.baseline == "none",
         "'none' when residual.baseline is set (a residual policy starts as its baseline)")
    for sec in ("residual", "imitate"):
        kind = getattr(cfg, sec).baseline
        if kind == "none" or cfg.env_id not in RESIDUAL_TASKS:
            continue
        from agents.closedloop.baselines import kinds

        allowed = kinds(RESIDUAL_TASKS[cfg.env_id])
        need(f"{sec}.baseline", kind in allowed,
             f"'none' or one of {list(allowed)} for env_id {cfg.env_id!r}")
        if kind == "above" and not cfg.env.get("observe_load"):
            raise ConfigError(f"{where}: key 'env.observe_load' = "
                              f"{cfg.env.get('observe_load')!r} is invalid: it must be true "
                              f"for {sec}.baseline 'above' (it reads the load)")
    need("imitate.timesteps", im.timesteps >= cfg.n_envs, f"an integer >= n_envs = {cfg.n_envs}")
    need("imitate.epochs", 1 <= im.epochs <= 1000, "an integer in [1, 1000]")
    need("imitate.batch_size", im.batch_size >= 1, "an integer >= 1")
    for key in ("learning_rate", "keep_learning_rate"):
        lr = getattr(im, key)
        need(f"imitate.{key}", finite(lr) and 0 < lr <= 1, "in (0, 1]")
    need("imitate.keep_batches", 0 <= im.keep_batches <= 10000, "an integer in [0, 10000]")
    need("imitate.keep_batches", im.keep_batches == 0 or im.baseline != "none",
         "0 when imitate.baseline is 'none' (there is no cloning loss to keep)")
    for sec in ("residual", "imitate"):
        sc = getattr(cfg, sec)
        if sc.gains and sc.baseline == "none":
            raise ConfigError(f"{where}: key '{sec}.gains' is set but {sec}.baseline is "
                              "'none': there is no baseline to take them")
        if sc.gains:
            from agents.closedloop.baselines import settings_of

            try:
                settings_of(RESIDUAL_TASKS[cfg.env_id], sc.baseline, sc.gains)
            except (TypeError, ValueError) as err:
                raise ConfigError(f"{where}: key '{sec}.gains': {err}") from None
