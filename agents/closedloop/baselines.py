"""The registry of the engineered closed-loop controllers: one entry per task and kind.

Every baseline that ``piezo-eval`` runs, that a policy can imitate (``imitate.baseline``)
and that :func:`agents.closedloop.tuning.baseline` builds is listed here, with its label,
its settings type and the section of ``configs/closedloop/<task>.yaml`` that stores its
settings. Adding a baseline is one entry in :data:`BASELINES`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .approach import ApproachSettings, FromAbove
from .heuristics import JogMicrostep
from .pmd import PMDController, PMDGains, PMDSpeedController, PMDSpeedGains

__all__ = ["Baseline", "BASELINES", "kinds", "labels", "settings_of", "settings_dict", "make"]


@dataclass(frozen=True)
class Baseline:
    """One registered controller."""

    label: str
    """Readable name (tables and figures)."""
    controller: Callable[..., Any]
    """Builds the (unbound) controller from the settings."""
    settings: type | None
    """The settings dataclass (``controller(settings)``), or None for plain keyword
    settings (``controller(**settings)``)."""
    section: str
    """The section of configs/closedloop/<task>.yaml holding the stored settings."""


BASELINES: dict[str, dict[str, Baseline]] = {
    "position": {
        "pmd": Baseline("PMD target mode (tuned)", PMDController, PMDGains, "gains"),
        "jog": Baseline("jog + microstep", JogMicrostep, None, "jog"),
        "above": Baseline("hover above, stop, climb (load-aware)", FromAbove,
                          ApproachSettings, "above"),
    },
    "tracking": {
        "pmd": Baseline("PMD speed mode (tuned)", PMDSpeedController, PMDSpeedGains, "gains"),
    },
}
"""task -> kind -> :class:`Baseline`; the first kind of a task is its reference loop."""


def _entry(task: str, kind: str) -> Baseline:
    if task not in BASELINES:
        raise ValueError(f"task = {task!r} has no baselines; allowed: {list(BASELINES)}")
    if kind not in BASELINES[task]:
        raise ValueError(f"no baseline {kind!r} for task {task!r}; allowed: "
                         f"{list(BASELINES[task])}")
    return BASELINES[task][kind]


def kinds(task: str) -> tuple[str, ...]:
    """The registered kinds of ``task``."""
    return tuple(BASELINES.get(task, {}))


def labels(task: str) -> dict[str, str]:
    """kind -> label for ``task``."""
    return {k: b.label for k, b in BASELINES.get(task, {}).items()}


def settings_of(task: str, kind: str, values: Mapping | None = None, path=None):
    """The settings of baseline ``kind`` of ``task``: ``values`` (a mapping of the
    settings' fields; unknown names raise ValueError naming them) or, when empty, the
    stored ones (``path``: another YAML file than configs/closedloop/<task>.yaml). A
    settings dataclass instance, or a dict for keyword-settings controllers."""
    from .tuning import load_tuned

    b = _entry(task, kind)
    from_store = not values
    if from_store:
        stored = load_tuned(task, path).get(b.section)
        if stored is None and b.settings is not None:
            return b.settings()  # no stored section: the documented defaults
        values = stored or {}
    if b.settings is None:
        return dict(values)
    names = {f.name for f in dataclasses.fields(b.settings)}
    unknown = sorted(set(values) - names)
    if unknown and not from_store:
        raise ValueError(f"unknown setting(s) {unknown} for {b.settings.__name__}; allowed: "
                         f"{sorted(names)}")
    return b.settings(**{k: v for k, v in values.items() if k in names})


def make(task: str, kind: str, values: Mapping | None = None, path=None):
    """Baseline ``kind`` of ``task`` with :func:`settings_of` (unbound: bind it to an env
    or hand it to :func:`~agents.closedloop.evaluate.run_cases`)."""
    b = _entry(task, kind)
    s = settings_of(task, kind, values, path)
    return b.controller(**s) if b.settings is None else b.controller(s)


def settings_dict(task: str, kind: str, values: Mapping | None = None) -> dict:
    """:func:`settings_of` as a plain dict (what a run's config.yaml records)."""
    s = settings_of(task, kind, values)
    return dict(s) if isinstance(s, dict) else dataclasses.asdict(s)
