"""Closed-loop baselines for the position and speed-tracking tasks, as a PMD401-class
driver runs its motor: target mode (:class:`PMDController`), speed mode
(:class:`PMDSpeedController`), jog-then-microstep (:class:`JogMicrostep`), and a load-aware
loop that approaches from above under heavy loads (:class:`FromAbove`), all listed in
:data:`BASELINES`; their tuning by
scipy through the vector env (:func:`tune_pmd`) and a batched evaluation shared with
learned policies (:func:`run_cases`, :func:`evaluate_controller`). docs/closedloop.md
describes them.
"""

from .approach import ApproachSettings, FromAbove
from .baselines import BASELINES
from .evaluate import (
    HELD_OUT_LOADS,
    HELD_OUT_MOVES,
    HELD_OUT_PROFILES,
    POSITION_METRICS,
    TASK_IDS,
    TRACKING_METRICS,
    EvalResult,
    MoveCase,
    TrackCase,
    as_policy,
    evaluate_controller,
    format_rows,
    held_out_cases,
    move_cases,
    run_cases,
    summarize,
    track_cases,
)
from .heuristics import FINE, JOG, STOP, JogMicrostep
from .plots import plot_speed_tracking, plot_step_response
from .pmd import (
    MAX_RATE,
    MICROSTEP_LENGTH,
    PMDController,
    PMDGains,
    PMDSpeedController,
    PMDSpeedGains,
    action_to_rate,
    env_core,
    find_entry,
    rate_to_action,
)
from .tuning import (
    POSITION_SPACE,
    TRACKING_SPACE,
    Space,
    TuneResult,
    baseline,
    load_gains,
    load_tuned,
    objective,
    save_tuned,
    tune_pmd,
    tuning_cases,
)

__all__ = [
    "HELD_OUT_LOADS", "HELD_OUT_MOVES", "HELD_OUT_PROFILES", "POSITION_METRICS", "TASK_IDS",
    "TRACKING_METRICS", "EvalResult", "MoveCase", "TrackCase", "as_policy",
    "evaluate_controller", "format_rows", "held_out_cases", "move_cases",
    "plot_speed_tracking", "plot_step_response", "run_cases", "summarize", "track_cases",
    "FINE", "JOG", "STOP", "JogMicrostep", "ApproachSettings", "FromAbove", "BASELINES",
    "MAX_RATE", "MICROSTEP_LENGTH", "PMDController", "PMDGains", "PMDSpeedController",
    "PMDSpeedGains", "action_to_rate", "env_core", "find_entry", "rate_to_action",
    "POSITION_SPACE", "TRACKING_SPACE", "Space", "TuneResult", "baseline", "load_gains",
    "load_tuned", "objective", "save_tuned", "tune_pmd", "tuning_cases",
]
