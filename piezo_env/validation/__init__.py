"""The model against the paper, by responsibility: ``figures`` (the leg alone: free and
loaded tip paths, Figs. 5, 8, 9, the rhombus, the reduced leg against the full FEM),
``speed`` (speed against load, eqs. 22, 23, stall load), ``energy`` (energy balance,
channel capacitances), ``report`` (comparison table, figures, JSON-ready data) and ``run``
(:func:`~piezo_env.validation.run.run_validation`, every comparison). The command line is
``python -m piezo_env.validate``.
"""
