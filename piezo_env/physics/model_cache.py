"""On-disk cache of the precomputed motor model (:class:`~piezo_env.physics.kernel.MotorTables`).

Building the tables takes a few milliseconds, but it needs scipy (eigenproblems and matrix
exponentials), and importing scipy costs a fresh process 0.1-0.2 s. Every subprocess
vector-env worker, Ray trial and CLI builds the same model, so the first build writes it
to disk and later processes load it (about a millisecond, no scipy import).

Where: ``$PIEZO_ENV_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/piezo_env`` (by default
``~/.cache/piezo_env``). ``PIEZO_ENV_CACHE_DIR=off`` (or ``0``, or empty) turns the cache
off. One file per model, ``tables-<key>.pkl``.

Key: a SHA-256 over everything the tables depend on: every parameter (exact float
representations), the step(s), the friction law's name and class, the source of the
modules that build the tables (element, reduction, kernel, params and the law's module)
and the numpy version. An edited model module or a changed parameter therefore never
reads an old file. Files are written atomically (a temporary file in the same folder,
then a rename), so a killed process or two processes building at once never leave a
partial file; an unreadable or mismatched file is rebuilt and replaced. The cache is only
an accelerator: if the folder cannot be written, the tables are built as without it.

The files are Python pickles: point ``PIEZO_ENV_CACHE_DIR`` only at a folder you trust.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import pickle
import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["CACHE_ENV", "FORMAT", "cache_dir", "cache_key", "load_or_build"]

CACHE_ENV = "PIEZO_ENV_CACHE_DIR"
"""Environment variable naming the cache folder (``off``, ``0`` or empty: no cache)."""
FORMAT = 1
"""Version of the file layout; part of the key."""
_OFF = {"", "0", "off", "false", "no"}
_SOURCES = ("element", "reduction", "kernel", "params")


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "piezo_env"


def _source_bytes(module_name: str) -> bytes:
    module = sys.modules[module_name]
    return Path(module.__file__).read_bytes()


def cache_key(params, dts: np.ndarray, friction: str, law_class: type) -> str | None:
    """Hex key of the tables for (params, dts, friction), or None if the law's source
    cannot be read (a law defined interactively: never cached)."""
    try:
        law_file = inspect.getsourcefile(law_class)
        law_source = Path(law_file).read_bytes() if law_file else None
    except (TypeError, OSError):
        law_source = None
    if law_source is None:
        return None
    h = hashlib.sha256()
    parts = [f"format={FORMAT}", f"numpy={np.__version__}", repr(params),
             repr(tuple(float(d) for d in dts)), f"friction={friction}",
             f"law={law_class.__module__}.{law_class.__qualname__}"]
    for part in parts:
        h.update(part.encode())
        h.update(b"\0")
    for name in _SOURCES:
        h.update(_source_bytes(f"{__package__}.{name}"))
        h.update(b"\0")
    h.update(law_source)
    return h.hexdigest()


def load_or_build(key: str | None, build):
    """The object stored under ``key``, or ``build()`` (then stored). ``key`` None, or the
    cache off: just ``build()``."""
    folder = cache_dir()
    if key is None or folder is None:
        return build()
    path = folder / f"tables-{key[:40]}.pkl"
    try:
        with open(path, "rb") as f:
            stored_key, obj = pickle.load(f)
        if stored_key == key:
            return obj
    except Exception:  # noqa: BLE001 - missing, damaged or foreign: (re)build and store
        pass
    obj = build()
    _store(path, key, obj)
    return obj


def _store(path: Path, key: str, obj) -> None:
    """Writes (key, obj) to path atomically; silently does nothing if it cannot."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            pickle.dump((key, obj), f, protocol=pickle.HIGHEST_PROTOCOL)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
