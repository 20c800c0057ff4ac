"""Typed training configuration, read from YAML and validated.

A config file holds the sections below (every key optional; defaults in the dataclasses).
An unknown key or a value of the wrong type raises :class:`ConfigError` naming the file,
the dotted key and the nearest valid key::

    env_id: PiezoLegs-v0
    env: {direction: lift, load_range: [0.0, 6.0], observe_load: true}
    n_envs: 16
    total_timesteps: 200000
    seed: 0
    ppo: {learning_rate: 3.0e-4, n_steps: 256, batch_size: 1024}
    policy: {net_arch: [64, 64], activation_fn: tanh}
    normalize: {obs: true, reward: true}
    eval: {freq: 20000, n_episodes: 4}

The ``env`` mapping holds keyword arguments of the environment: its keys are those of
:class:`piezo_env.config.PiezoLegsConfig` and the env validates their values. ``--set
key=value`` overrides use the same dotted keys (``--set ppo.learning_rate=1e-3``), the
value read as YAML.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

ENV_IDS = ("PiezoLegs-v0", "PiezoLegsWaveform-v0", "PiezoLegsPosition-v0", "PiezoLegsSpeed-v0")
CONFIG_FILE = "config.yaml"
"""Name of the resolved config inside a run directory."""
SEED_MAX = 2**32 - 1
"""Largest seed (numpy and torch take 0 .. 2**32 - 1)."""
DEVICES = ("auto", "cpu", "cuda", "mps")
"""Torch devices of the policy (or 'cuda:N')."""


FIXED_ON_RESUME = ("policy.net_arch", "policy.vf_arch", "policy.activation_fn",
                   "policy.log_std_init", "policy.ortho_init", "ppo.use_sde", "normalize.obs",
                   "imitate.baseline", "imitate.timesteps", "imitate.epochs",
                   "imitate.batch_size", "imitate.learning_rate", "imitate.keep_batches")
"""Keys a resume cannot apply: the saved network and its inputs fix them (and the
behaviour cloning that started it)."""

RESIDUAL_TASKS = {"PiezoLegsPosition-v0": "position", "PiezoLegsSpeed-v0": "tracking"}
"""The env ids a residual baseline exists for -> their task name."""


class ConfigError(ValueError):
    """A config key that is unknown or has a value of the wrong type."""


@dataclass
class PPOConfig:
    """Hyperparameters of stable-baselines3 PPO."""

    learning_rate: float = 3e-4
    """Adam step size (initial value when lr_schedule is 'linear')."""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """'linear': decays to 0 over total_timesteps (continued on --resume)."""
    n_steps: int = 256
    """Env steps per env per rollout; a rollout has n_steps * n_envs transitions."""
    batch_size: int = 1024
    """Minibatch size of the gradient steps."""
    n_epochs: int = 10
    """Passes over each rollout."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO clipping parameter (initial value when clip_schedule is 'linear')."""
    clip_schedule: Literal["constant", "linear"] = "constant"
    """'linear': the clip range decays to 0 over total_timesteps."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    vf_coef: float = 0.5
    """Value loss weight."""
    max_grad_norm: float = 0.5
    """Gradient clipping norm."""
    target_kl: float | None = None
    """Stop an update's epochs early above this KL divergence (None: never)."""
    use_sde: bool = False
    """Generalised state-dependent exploration."""
    sde_sample_freq: int = -1
    """Resample the gSDE noise every n steps (-1: once per rollout)."""
    normalize_advantage: bool = True
    """Normalise the advantages per minibatch."""
    gamma_by_load: list[list[float]] | None = None
    """A discount per transition from the env's load that step: [[load_n, gamma], ...]
    pairs, loads in N strictly increasing, linear in between and constant beyond (e.g.
    [[0.0, 0.99], [1.0, 0.98]]: the longer horizon at the light loads only); needs a task
    whose step info reports ``load_n``. None: ``gamma`` for every transition (which
    also sets VecNormalize's reward scaling either way). :mod:`agents.rl.discount`."""
    gamma_reward_scale: bool = False
    """With ``gamma_by_load``: weigh each transition's reward by (1 - gamma(L)) / (1 -
    gamma), so that every load's discounted returns (and so its values and advantages)
    have the scale of ``gamma``'s instead of growing as 1 / (1 - gamma(L)). The load is
    fixed within an episode and observed, so this rescales each load's problem by a
    constant and leaves its best policy unchanged; what it changes is how much each
    load weighs in the shared value fit and in the batch's advantage normalisation.
    Needs every gamma of the table and ``gamma`` below 1."""
    policy_warmup: int = 0
    """Timesteps at the start of training during which only the value network learns: the
    policy (its log std included) stays frozen, so the critic fits the initial policy
    before the first policy update moves it (useful for a residual on a tuned loop,
    whose early updates would perturb a good controller on an untrained critic's
    advantages). 0: no warm-up."""


@dataclass
class PolicyConfig:
    """The actor-critic MLP (``policy_kwargs`` of SB3)."""

    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    """Hidden layer widths, the same for the policy and the value network."""
    vf_arch: list[int] | None = None
    """Value network widths when they differ from net_arch (None: net_arch)."""
    activation_fn: Literal["tanh", "relu", "elu", "leaky_relu"] = "tanh"
    """Hidden activation."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy."""
    ortho_init: bool = True
    """Orthogonal initialisation of the layers."""


@dataclass
class NormalizeConfig:
    """VecNormalize: running normalisation of observations and rewards."""

    obs: bool = True
    """Normalise observations (statistics saved with every checkpoint)."""
    reward: bool = True
    """Scale rewards by the running std of the discounted return (training only)."""
    clip_obs: float = 10.0
    """Clip normalised observations to +/- this."""
    clip_reward: float = 10.0
    """Clip normalised rewards to +/- this."""


@dataclass
class EvalConfig:
    """Periodic evaluation during training (EvalCallback) on a separate env."""

    freq: int = 20000
    """Timesteps between evaluations (0: none)."""
    n_episodes: int = 4
    """Episodes per evaluation, run in parallel, one per load spread evenly over the
    training load range (deterministic loads, so evaluations compare like with like)."""
    deterministic: bool = True
    """Evaluate the policy's mean action."""
    repeat_episodes: bool = False
    """Replay the same episodes at every evaluation: the eval env is reseeded with its own
    seed before each one, so the task's per-episode draws (targets, reference profiles,
    load steps) repeat and the best model is chosen on equal draws, not on which draws an
    evaluation happened to get. False: each evaluation draws anew."""
    model: Literal["best", "final"] = "best"
    """The saved model that stands for the run wherever none is named (``piezo-eval``
    without ``--model``): 'best', the model of the best periodic evaluation
    (``best/best_model.zip``); 'final', the model at the end of training. Choose 'final'
    when the late evaluations are flat within their own noise: the best of many noisy
    evaluations is then picked on noise (its score is biased upward), while a learning
    rate that decays to 0 leaves the final model the converged one."""


@dataclass
class ResidualConfig:
    """Residual policy learning on the closed-loop tasks: the policy's action is a
    correction on top of a baseline controller, the env gets
    clip(baseline(obs) + scale x action, -1, 1). The policy starts as the baseline (its
    initial mean action is near 0) and learns what the baseline gets wrong."""

    baseline: Literal["none", "pmd", "jog", "above"] = "none"
    """'none': the policy acts alone; else it corrects a baseline of the task
    (:data:`agents.closedloop.baselines.BASELINES`, as ``imitate.baseline``): 'pmd', the
    PMD loop (target mode on PiezoLegsPosition-v0, speed mode on PiezoLegsSpeed-v0); on
    PiezoLegsPosition-v0 also 'jog' and 'above' (which needs ``observe_load: true``)."""
    scale: float = 0.5
    """Env action units per unit of policy action, (0, 2]."""
    limit: float = 1.0
    """Largest |action| the sum may command, (0, 1]. In the microstep mode the gait
    collapses above action 0.98 (the top speed at every load, docs/drive_modes.md), so
    0.98 keeps a correction from pushing a jog at 0.98 into the stall."""
    gate: bool = False
    """Corrections act only where the baseline takes them (its ``correctable()``): 'above'
    takes none in the period that lands its stop, while it holds, or in the last
    micrometre of its hover, so its overshoot and final error are kept; 'pmd' and 'jog'
    take them everywhere."""
    gains: dict[str, Any] = field(default_factory=dict)
    """The baseline's settings (for 'pmd' the fields of PMDGains or PMDSpeedGains, SI
    units); empty: the task's stored settings (configs/closedloop/<task>.yaml), written in
    here when a run starts, so that the run directory's config.yaml holds the loop it
    trained on."""


@dataclass
class ImitateConfig:
    """Behaviour cloning before PPO (closed-loop tasks; :mod:`agents.rl.imitate`). A fresh
    run first rolls the baseline controller out on the training envs for ``timesteps``
    env steps and fits the policy's mean action to the baseline's actions (mean squared
    error), then trains with PPO from that policy. The rollouts also set the
    VecNormalize statistics. They are env steps on top of ``total_timesteps``."""

    baseline: Literal["none", "pmd", "jog", "above"] = "none"
    """'none': no imitation; else a baseline of the task
    (:data:`agents.closedloop.baselines.BASELINES`): 'pmd', the PMD loop (target mode on
    PiezoLegsPosition-v0, speed mode on PiezoLegsSpeed-v0); on PiezoLegsPosition-v0 also
    'jog' (jog + microstep) and 'above' (hover, stop and climb under heavy loads; it
    reads the load, so the env needs ``observe_load: true``)."""
    gains: dict[str, Any] = field(default_factory=dict)
    """The baseline's settings (for 'pmd' as ``residual.gains``); empty: the stored
    settings (configs/closedloop/<task>.yaml), written in here when the run starts."""
    timesteps: int = 1_000_000
    """Env steps of baseline rollouts, summed over the envs, >= n_envs."""
    epochs: int = 40
    """Passes over the rollouts, [1, 1000]."""
    batch_size: int = 4096
    """Samples per gradient step, >= 1."""
    learning_rate: float = 1e-3
    """Adam step size of the fit, (0, 1]."""
    keep_batches: int = 0
    """Minibatches (of ``ppo.batch_size``) of the same cloning loss after each PPO
    update, their number falling linearly from this to 0 at ``total_timesteps``, none
    during ``ppo.policy_warmup``; 0: the clone is only the start. [0, 10000]."""
    keep_learning_rate: float = 3e-4
    """Adam step size of those minibatches, (0, 1]."""


@dataclass
class StartConfig:
    """A first stage of the run on other settings (a curriculum of two stages): the first
    ``timesteps`` steps train with the ``set`` overrides applied, then the run continues
    to ``total_timesteps`` on the config's own settings, exactly as ``piezo-train
    --resume`` with those settings would (same model, optimiser state and VecNormalize
    statistics; the schedules run over the whole run). :mod:`agents.rl.start_stage`."""

    timesteps: int = 0
    """Steps of the first stage, in [0, total_timesteps); 0: no first stage."""
    set: dict[str, Any] = field(default_factory=dict)
    """Dotted keys and their values during the first stage, as ``--set`` takes them (e.g.
    {env.load_range: [0.0, 1.0], ppo.lr_schedule: constant}); not seed, total_timesteps,
    env_id, start.* or the keys a resume cannot change (the policy network, use_sde,
    normalize.obs)."""


@dataclass
class LowLoadConfig:
    """A second policy for the low loads (a load-scheduled drive, as the engineered drives
    are tuned at each load): trained after the run, in its low_load/ directory, for
    ``timesteps`` steps on the config with the ``set`` overrides applied; the run's drive
    hands every load below ``below`` to it. :mod:`agents.rl.low_load`."""

    below: float = 0.0
    """Loads below this [N] are driven by the low-load policy, in (0, the upper end of
    env.load_range]; 0: no low-load policy."""
    timesteps: int = 0
    """Training steps of the low-load policy (>= 1 with ``below``)."""
    set: dict[str, Any] = field(default_factory=dict)
    """Dotted keys and their values for the low-load policy's training, as ``--set`` takes
    them (e.g. {env.load_range: [0.0, 1.0]}); not seed, total_timesteps, env_id, start.*,
    low_load.* or env.observe_load."""


@dataclass
class TrainConfig:
    """One PPO training run."""

    env_id: Literal["PiezoLegs-v0", "PiezoLegsWaveform-v0", "PiezoLegsPosition-v0",
                    "PiezoLegsSpeed-v0"] = "PiezoLegs-v0"
    """Gymnasium id: 'PiezoLegs-v0' (channels, 25 us control), 'PiezoLegsPosition-v0' or
    'PiezoLegsSpeed-v0' (closed-loop positioning and speed tracking) or 'PiezoLegsWaveform-v0'
    (one waveform table and frequency per drive cycle)."""
    env: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the env (keys of piezo_env.config.PiezoLegsConfig)."""
    n_envs: int = 16
    """Parallel motors of the training VecEnv (batched physics)."""
    total_timesteps: int = 200_000
    """Env steps to train for (summed over the envs)."""
    seed: int = 0
    """Seed of the envs, the policy initialisation and PPO's sampling."""
    device: str = "cpu"
    """Torch device of the policy."""
    torch_threads: int = 0
    """Torch intra-op threads (0: leave torch's default)."""
    checkpoint_freq: int = 50_000
    """Timesteps between checkpoints (model + VecNormalize statistics; 0: none)."""
    progress_bar: bool = True
    """Show a progress bar (tqdm when installed) with speed and ETA."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Policy network."""
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    """Observation and reward normalisation."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Periodic evaluation."""
    residual: ResidualConfig = field(default_factory=ResidualConfig)
    """A baseline controller the policy corrects (closed-loop tasks; default: none)."""
    imitate: ImitateConfig = field(default_factory=ImitateConfig)
    """Behaviour cloning of a baseline controller before PPO (default: none)."""
    start: StartConfig = field(default_factory=StartConfig)
    """A first training stage on other settings (default: none)."""
    low_load: LowLoadConfig = field(default_factory=LowLoadConfig)
    """A second policy for the loads below ``low_load.below`` (default: none)."""

    def to_dict(self) -> dict:
        """Plain data (YAML-safe)."""
        return _plain(dataclasses.asdict(self))

    def env_kwargs(self) -> dict:
        """Env keyword arguments: the registration defaults of env_id, then ``env``
        (see :func:`agents.rl.resolve.env_kwargs`)."""
        from agents.rl.resolve import env_kwargs

        return env_kwargs(self)


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


# --------------------------------------------------------------------------- validation


def all_keys(cls=TrainConfig, prefix: str = "") -> list[str]:
    """Every valid dotted key (env keys included)."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        out.append(key)
        if dataclasses.is_dataclass(hints[f.name]):
            out += all_keys(hints[f.name], key + ".")
        elif cls is TrainConfig and f.name == "env":
            out += [f"env.{k}" for k in env_fields()]
    return out


def env_fields() -> tuple[str, ...]:
    """Keyword arguments the env accepts (from its typed config)."""
    from agents.rl.resolve import PiezoLegsConfig

    return tuple(k for k in PiezoLegsConfig.field_names() if k not in ("params", "render_mode"))


def _nearest(key: str, candidates) -> str:
    m = difflib.get_close_matches(key, list(candidates), n=1, cutoff=0.4)
    if not m:  # compare the last component too
        last = key.rsplit(".", 1)[-1]
        tails = {c.rsplit(".", 1)[-1]: c for c in candidates}
        m2 = difflib.get_close_matches(last, list(tails), n=1, cutoff=0.4)
        m = [tails[m2[0]]] if m2 else []
    return f"; did you mean '{m[0]}'?" if m else ""


def _type_name(tp) -> str:
    if typing.get_origin(tp) is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _coerce(value, tp, key: str, where: str):
    """Check (and lightly convert) ``value`` against type ``tp``; ConfigError if bad."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    bad = ConfigError(f"{where}: key '{key}' = {value!r} has the wrong type: expected "
                      f"{_type_name(tp)}")
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key, where)
            except ConfigError:
                pass
        raise bad
    if origin is Literal:
        if value in args:
            return value
        raise ConfigError(f"{where}: key '{key}' = {value!r} is not allowed: expected "
                          f"{_type_name(tp)}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise bad
    if tp is int:
        if isinstance(value, str):
            value = _number_from_str(value, bad)
        if isinstance(value, bool):
            raise bad
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise bad
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 3e-4 as a string
            value = _number_from_str(value, bad)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if tp is str:
        if isinstance(value, str):
            return value
        raise bad
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise bad
        return [_coerce(v, args[0], f"{key}[{i}]", where) for i, v in enumerate(value)]
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise bad
        return dict(value)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key + ".", where)
    raise bad  # pragma: no cover - every field type is handled above


def _number_from_str(value: str, bad: ConfigError):
    try:
        return float(value)
    except ValueError:
        raise bad from None


def _build(cls, data, prefix: str, where: str):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: '{prefix.rstrip('.') or 'config'}' must be a mapping "
                          f"of keys to values, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if k not in names:
            scope = [prefix + n for n in names] or all_keys()
            hint = _nearest(key, scope) or _nearest(key, all_keys())
            raise ConfigError(f"{where}: unknown key '{key}'{hint}")
        kwargs[k] = _coerce(v, hints[k], key, where)
    return cls(**kwargs)


def from_dict(data: dict, where: str = "<config>") -> TrainConfig:
    """A validated :class:`TrainConfig` from plain data."""
    from agents.rl.config_checks import check_env, check_ranges

    cfg = _build(TrainConfig, data, "", where)
    check_ranges(cfg, where)
    check_env(cfg, where)
    if cfg.start.timesteps or cfg.start.set:
        from agents.rl.start_stage import stage_config

        stage_config(cfg, where)  # validates the first stage's settings
    if cfg.low_load.below or cfg.low_load.timesteps or cfg.low_load.set:
        from agents.rl.low_load import low_load_config

        low_load_config(cfg, where)  # validates the low-load policy's settings
    return cfg


class YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader that also reads every exponent float (``1e5``, ``3e-4``,
    ``1.0e5``) as a number, as YAML 1.2 does; PyYAML's YAML 1.1 rules read those without
    a dot or without the exponent's sign as strings."""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+.0123456789"))


def read_yaml(text: str):
    """``text`` parsed with :class:`YamlLoader` (yaml.YAMLError on bad YAML)."""
    return yaml.load(text, Loader=YamlLoader)  # noqa: S506 - a SafeLoader subclass


def parse_override(item: str) -> tuple[str, Any]:
    """'a.b=value' -> ('a.b', YAML value)."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    try:
        value = read_yaml(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {item!r}: value is not valid YAML: {e}") from None
    return key, value


def set_dotted(data: dict, key: str, value) -> None:
    """Set the dotted ``key`` of the nested mapping ``data`` to ``value`` (in place)."""
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """A copy of ``data`` with dotted ``key=value`` overrides applied."""
    import copy

    out = copy.deepcopy(data) if data else {}
    for item in overrides or []:
        set_dotted(out, *parse_override(item))
    return out


def load_config(path, overrides: list[str] | None = None) -> TrainConfig:
    """Read, override and validate a YAML config."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); a config "
                          "must be a UTF-8 YAML file") from None
    except OSError as e:
        raise ConfigError(f"config file {path} cannot be read: {e.strerror or e}") from None
    try:
        data = read_yaml(text) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of keys to values")
    where = str(path) + (" (with --set overrides)" if overrides else "")
    return from_dict(apply_overrides(data, overrides or []), where)


def config_text(cfg: TrainConfig) -> str:
    """The resolved config as YAML text."""
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)


def save_config(cfg: TrainConfig, path) -> None:
    """Write the resolved config as YAML."""
    Path(path).write_text(config_text(cfg), encoding="utf-8")


def describe(cls=TrainConfig, prefix: str = "") -> str:
    """Every key with its type, default and docstring (for --help-config)."""
    import inspect

    lines = []
    hints = typing.get_type_hints(cls)
    src = inspect.getsource(cls)
    docs = _field_docs(src)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = prefix + f.name
        if dataclasses.is_dataclass(tp):
            lines.append(f"{key}:  {docs.get(f.name, '')}")
            lines.append(describe(tp, key + "."))
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        lines.append(f"{key} ({_type_name(tp)}, default {default!r}): {docs.get(f.name, '')}")
    return "\n".join(lines)


def _field_docs(src: str) -> dict[str, str]:
    import ast

    tree = ast.parse(src.strip())
    body = tree.body[0].body
    out = {}
    for a, b in zip(body, body[1:], strict=False):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) \
                and isinstance(getattr(b, "value", None), ast.Constant):
            out[a.target.id] = " ".join(str(b.value.value).split())
    return out
