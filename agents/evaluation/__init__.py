"""Evaluation of trained runs against the open-loop baselines (``piezo-eval``), waveform
export and open-loop replay, figures, and the analysis of results folders."""
