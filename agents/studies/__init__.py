"""One-off studies, each a single script (``python -m agents.studies.NAME``)."""

from __future__ import annotations

import json
from pathlib import Path


def write_json(path, data) -> Path:
    """Write ``data`` as indented JSON to ``path`` (folders made, written atomically),
    print where, and return the path."""
    from agents.rl.checkpoints import atomic_write

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = (json.dumps(data, indent=2) + "\n").encode()
    atomic_write(p, lambda f: f.write(text))
    print(f"wrote {p}")
    return p
