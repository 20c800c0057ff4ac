"""One-off studies, each a single script (``python -m agents.studies.NAME``)."""
