"""Engineered open-loop drives: the baseline drives under the driver limits and the
optimiser (differential evolution, then Nelder-Mead) that tunes them.

``specs`` (drive specs, parametrisations), ``batch`` (batched runs, measurements),
``optimise`` (the lock-step optimiser), ``tuning`` (the drives' optimisation and final
choice), ``registry`` (the baselines: name -> label, builder) and ``baselines`` (settings,
the sweep, its cache, ``python -m agents.openloop.baselines``).
"""
