"""Engineered open-loop drives: the baseline drives under the driver limits and the
optimiser (differential evolution, then Nelder-Mead) that tunes them."""
