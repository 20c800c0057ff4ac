"""Checks of what a user hands the front-ends: actions, seeds, reset options, render settings.

Each check raises before any work, naming the argument and what it allows: ``TypeError``
for a value of the wrong kind (a complex, bool or string action, a float seed), ``ValueError``
for the right kind with a wrong value (shape, NaN, a negative seed, a list of the wrong
length). Plain numpy, no gymnasium, so the batched core can call them too.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

from .physics.scalars import const

__all__ = ["RENDER_MODES", "RENDER_FPS", "FRONT_END_KWARGS", "check_actions", "check_seed",
    "seeds_for", "options_for", "check_render", "split_front_end_kwargs", "FrameClock"]

RENDER_MODES = ("human", "rgb_array")
"""Render modes of every front-end: 'human' (a pygame window) and 'rgb_array'."""

RENDER_FPS = 30
"""Frames per (real) second of the rendering (``metadata["render_fps"]``)."""

FRONT_END_KWARGS = ("render_mode", "render_speed")
"""Keywords the front-ends handle themselves (not fields of PiezoLegsConfig)."""

_ONE, _NEG_ONE = const(1.0), const(-1.0)  # the action bounds

_REAL_KINDS = "iuf"  # numpy dtype kinds of real numbers: signed, unsigned, float


def _is_real(x) -> bool:
    """A real number, not a bool (numbers.Real covers Python and numpy ints and floats)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def check_actions(actions, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """``actions`` as a float64 array of ``shape``, clipped to [-1, 1].

    Accepted: arrays, lists or scalars of real numbers of any numpy integer or float dtype
    (and anything ``np.asarray`` turns into one, e.g. a CPU tensor). Rejected with
    ``TypeError``: complex, bool, string (even '0.5'), object or other non-real values.
    Rejected with ``ValueError``: a wrong shape, NaN or inf.
    """
    if type(actions) is np.ndarray and actions.dtype.kind == "f" \
            and actions.shape == shape:  # the common case
        a = actions.astype(np.float64)
        # finite when the sum of squares is (one BLAS call; a NaN or inf makes it NaN or
        # inf, and so can an overflow of huge finite values: those take the full check)
        if math.isfinite(np.vdot(a, a)):
            return np.minimum(np.maximum(a, _NEG_ONE, out=a), _ONE, out=a)
    try:
        a = np.asarray(actions)
    except (TypeError, ValueError) as e:  # ragged nested lists
        raise ValueError(f"{name} {actions!r} is not a numeric array of shape {shape}: {e}") \
            from None
    kind = a.dtype.kind
    if kind == "O":
        bads = [x for x in a.ravel().tolist() if not _is_real(x)]
        if bads:
            bad = bads[0]
            raise TypeError(
                f"{name} must hold real numbers (int or float), got {type(bad).__name__} "
                f"{bad!r}"
            )
        a = a.astype(np.float64)
    elif kind not in _REAL_KINDS:
        what = {"b": "bool", "c": "complex", "U": "string", "S": "bytes"}.get(kind, str(a.dtype))
        raise TypeError(
            f"{name} must be real numbers (an int or float array of shape {shape}), got "
            f"{what} values ({a.dtype}); convert them explicitly if that is intended"
        )
    if a.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {a.shape}")
    a = a.astype(np.float64, copy=False)
    if not np.isfinite(a).all():
        where = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise ValueError(f"{name} must be finite: NaN or inf at index {where} "
                         f"(value {a[where]!r})")
    return np.clip(a, -1.0, 1.0)


def check_seed(seed, name: str = "seed") -> int | None:
    """None or an integer >= 0 (Python or numpy; not a bool or float), as a Python int."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(
            f"{name} = {seed!r} is invalid: it must be None or an integer >= 0, got "
            f"{type(seed).__name__}"
        )
    if seed < 0:
        raise ValueError(f"{name} = {seed!r} is invalid: it must be None or an integer >= 0")
    return int(seed)


def seeds_for(seed, num_envs: int, name: str = "seed") -> list[int | None]:
    """Per-sub-env seeds: None (all None), an int s >= 0 (sub-env i gets s + i) or a
    sequence (list, tuple, 1-D array) of ``num_envs`` entries, each None or an int >= 0."""
    if seed is None or isinstance(seed, (int, np.integer, bool, np.bool_, float, np.floating)):
        s = check_seed(seed, name)
        return [None if s is None else s + i for i in range(num_envs)]
    if isinstance(seed, np.ndarray):
        if seed.ndim != 1:
            raise ValueError(f"{name} must be a 1-D sequence of {num_envs} seeds, got shape "
                             f"{seed.shape}")
        seed = seed.tolist()
    if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence):
        raise TypeError(
            f"{name} = {seed!r} is invalid: it must be None, an integer >= 0 or a list of "
            f"{num_envs} such seeds (None allowed), got {type(seed).__name__}"
        )
    if len(seed) != num_envs:
        raise ValueError(
            f"{name} must be None, an integer >= 0 or a list of {num_envs} seeds (one per "
            f"sub-env), got {len(seed)} seeds"
        )
    return [check_seed(s, f"{name}[{i}]") for i, s in enumerate(seed)]


def options_for(options, num_envs: int, check=None, name: str = "options") -> list[dict | None]:
    """Per-sub-env reset options: None, one dict for all, or a sequence of ``num_envs``
    dicts (or None). ``check`` (e.g. the core's option validator) is applied to each."""
    if options is None or isinstance(options, dict):
        opts = [options] * num_envs
    elif isinstance(options, (str, bytes)) or not isinstance(options, Sequence):
        raise TypeError(f"{name} = {options!r} is invalid: it must be None, a dict or a list "
                        f"of {num_envs} dicts")
    elif len(options) != num_envs:
        raise ValueError(f"{name} must be None, a dict or a list of {num_envs} dicts (one per "
                         f"sub-env), got {len(options)} entries")
    else:
        opts = list(options)
    for i, o in enumerate(opts):
        if o is not None and not isinstance(o, dict):
            raise TypeError(f"{name}[{i}] = {o!r} is invalid: it must be a dict or None")
        if check is not None and o:
            check(o)
    return [dict(o) if o else None for o in opts]


def check_render(render_mode, render_speed) -> tuple[str | None, float | None]:
    """Validated (render_mode, render_speed): render_mode None, 'human' or 'rgb_array';
    render_speed None or simulated seconds shown per real second, (0, 100]."""
    if render_mode is not None and (not isinstance(render_mode, str)
                                    or render_mode not in RENDER_MODES):
        raise ValueError(f"render_mode = {render_mode!r} is invalid: it must be None or one "
                         f"of {list(RENDER_MODES)}")
    if render_speed is not None:
        if not _is_real(render_speed):
            raise TypeError(f"render_speed = {render_speed!r} is invalid: it must be None or "
                            "a number of simulated seconds per real second in (0, 100]")
        render_speed = float(render_speed)
        if not (math.isfinite(render_speed) and 0.0 < render_speed <= 100.0):
            raise ValueError(f"render_speed = {render_speed!r} is invalid: it must be None or "
                             "in (0, 100] simulated seconds per real second")
    return render_mode, render_speed


def split_front_end_kwargs(config, kwargs: dict, config_render_modes=("rgb_array",)):
    """Pop the front-end keywords from ``kwargs``: returns (render_mode, render_speed,
    kwargs for the config). The config gets ``render_mode`` only where it accepts it."""
    kwargs = dict(kwargs)
    has_mode = "render_mode" in kwargs
    mode = kwargs.pop("render_mode", None)
    speed = kwargs.pop("render_speed", None)
    if not has_mode and config is not None:
        mode = getattr(config, "render_mode", None)
    mode, speed = check_render(mode, speed)
    if has_mode:
        kwargs["render_mode"] = mode if mode in config_render_modes else None
    return mode, speed, kwargs


class FrameClock:
    """Which steps are frames at ``render_speed`` (simulated s per real s) and ``fps``.

    None: every step is a frame (the render shows one step per 1/fps real seconds). Else a
    frame is due each time the simulated time passes a multiple of render_speed / fps."""

    def __init__(self, render_speed: float | None, fps: float = RENDER_FPS):
        self.period = None if render_speed is None else render_speed / fps
        self.next_t = 0.0

    def reset(self) -> None:
        self.next_t = 0.0

    def due(self, t: float) -> bool:
        """After a step ending at simulated time t: is a frame due? (advances the clock)"""
        if self.period is None:
            return True
        if t + 1e-15 >= self.next_t:
            self.next_t = (math.floor((t + 1e-15) / self.period) + 1) * self.period
            return True
        return False
