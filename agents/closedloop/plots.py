"""The figures of the closed-loop evaluation: step responses (rod position and log10
|error| against time) and speed tracking (reference and speed estimates), every
controller of a :func:`~agents.closedloop.evaluate.run_cases` result recorded with
``record=True`` on the same axes."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .evaluate import EvalResult

__all__ = ["plot_step_response", "plot_speed_tracking"]


def _case_index(result: EvalResult, case) -> int:
    if isinstance(case, (int, np.integer)):
        return int(case)
    return result.cases.index(case)


def plot_step_response(results: Mapping[str, EvalResult], case=0, tolerance: float = 1e-8,
                       path=None):
    """Step response of one case under each controller (label -> result of
    :func:`run_cases` with ``record=True``, e.g. baseline and learned): rod position
    against time and log10 |error| against time, every controller on the same axes."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (ax_x, ax_e) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    target = None
    for label, res in results.items():
        if "position_m" not in res.trace:
            raise ValueError(f"{label}: run the cases with record=True")
        i = _case_index(res, case)
        c = res.cases[i]
        t = res.trace["t"] * 1e3
        x = res.trace["position_m"][:, i]
        err = c.move - x
        target = c.move
        ax_x.plot(t, x * 1e6, label=label)
        with np.errstate(divide="ignore"):
            ax_e.plot(t, np.log10(np.abs(err)), label=label)
    if target is not None:
        ax_x.axhline(target * 1e6, color="k", lw=0.8, ls="--", label="target")
        ax_x.set_title(res.cases[_case_index(res, case)].label)
    ax_e.axhline(math.log10(tolerance), color="k", lw=0.8, ls=":", label="tolerance")
    ax_x.set_ylabel("rod position [um]")
    ax_e.set_ylabel("log10 |error| [m]")
    ax_e.set_xlabel("time [ms]")
    ax_x.legend(fontsize=8)
    ax_e.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def plot_speed_tracking(results: Mapping[str, EvalResult], case=0, path=None):
    """Speed tracking of one case: the reference and each controller's speed estimate
    (label -> result recorded with ``record=True``), with the hanging weight below."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (ax_v, ax_l) = plt.subplots(2, 1, figsize=(7, 5), sharex=True,
                                     gridspec_kw={"height_ratios": (3, 1)})
    ref_drawn = False
    for label, res in results.items():
        if "reference_mps" not in res.trace:
            raise ValueError(f"{label}: run tracking cases with record=True")
        i = _case_index(res, case)
        t = res.trace["t"] * 1e3
        if not ref_drawn:
            ax_v.plot(t, res.trace["reference_mps"][:, i] * 1e3, "k--", lw=1, label="reference")
            ax_l.plot(t, res.trace["load_n"][:, i], "k", lw=1)
            ax_v.set_title(res.cases[i].label)
            ref_drawn = True
        ax_v.plot(t, res.trace["speed_estimate_mps"][:, i] * 1e3, label=label)
    ax_v.set_ylabel("speed [mm/s]")
    ax_l.set_ylabel("load [N]")
    ax_l.set_xlabel("time [ms]")
    ax_v.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig

