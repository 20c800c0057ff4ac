"""Signal handling of piezo-train: SIGINT and SIGTERM stop training with
:class:`Interrupted`, except while a file is being written, when they are held until the
write is complete.

Both context managers act only in the main thread (Python delivers signals there); in any
other thread they change nothing.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["EXIT_STATUS", "Interrupted", "signals_held", "stop_on_signals"]

EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Exit status of piezo-train per stopping signal."""


class Interrupted(KeyboardInterrupt):
    """Training stopped by a signal (SIGINT or SIGTERM); ``signum`` says which."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        return EXIT_STATUS.get(self.signum, 128 + self.signum)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` (main thread only)."""
    if not _in_main_thread():
        yield
        return

    def stop(signum, frame):
        raise Interrupted(signum)

    old = {s: signal.signal(s, stop) for s in EXIT_STATUS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def signals_held(reraise: bool = True) -> Iterator[list[int]]:
    """SIGINT and SIGTERM are recorded, not acted on, inside the block (a file being
    written is finished); with ``reraise`` the first one raises :class:`Interrupted` once
    the block is done. Yields the list of the signals received."""
    got: list[int] = []
    if not _in_main_thread():
        yield got
        return
    old = {s: signal.signal(s, lambda n, f: got.append(n)) for s in EXIT_STATUS}
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
    if got and reraise:
        raise Interrupted(got[0])
