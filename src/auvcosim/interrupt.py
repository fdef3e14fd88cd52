"""A clean stop on SIGINT and SIGTERM, for every command.

:func:`handled` makes SIGTERM behave as SIGINT does (a ``KeyboardInterrupt`` raised in the main
thread) and remembers which signal came first; a second signal during the clean-up is recorded
but does not interrupt it (the table of the runs done, a partial report). After the command,
:func:`stop_descendants` ends every process this one started that is still there (Dask's
local workers and nannies, a contained run's child), and :func:`quiet_dask` silences
distributed's loggers, whose shutdown messages (``CommClosedError``) would follow the one line
of the interruption. Exit codes: 128 + the signal (130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
from collections.abc import Iterator
from typing import Any

__all__ = ["handled", "Received", "stop_descendants", "quiet_dask", "INTERRUPTS"]

INTERRUPTS = (signal.SIGINT, signal.SIGTERM)


class Received:
    """The signals received while :func:`handled` is active, first first."""

    def __init__(self) -> None:
        self.signals: list[int] = []

    @property
    def first(self) -> int | None:
        return self.signals[0] if self.signals else None

    def __bool__(self) -> bool:
        return bool(self.signals)


@contextlib.contextmanager
def handled() -> Iterator[Received]:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` once (main thread only); later ones are
    recorded. The previous handlers are back on exit."""
    got = Received()

    def handler(signum: int, frame: Any) -> None:
        got.signals.append(signum)
        if len(got.signals) == 1:
            raise KeyboardInterrupt

    try:
        previous = {s: signal.signal(s, handler) for s in INTERRUPTS}
    except ValueError:  # not the main thread
        previous = {}
    try:
        yield got
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def hold() -> None:
    """From now on SIGINT and SIGTERM are ignored by this process (its clean-up runs to the end;
    its children are stopped by :func:`stop_descendants`)."""
    for s in INTERRUPTS:
        with contextlib.suppress(ValueError):
            signal.signal(s, signal.SIG_IGN)


def quiet_dask() -> None:
    """distributed's and tornado's loggers silenced (their shutdown noise after an interrupt)."""
    for name in ("distributed", "tornado", "asyncio"):
        logger = logging.getLogger(name)
        logger.setLevel(logging.CRITICAL + 1)
        logger.propagate = False
        for h in list(logger.handlers):
            h.setLevel(logging.CRITICAL + 1)


def _children() -> list[Any]:
    try:
        import psutil
    except ImportError:  # no Dask either (it needs psutil): a contained child is reaped itself
        return []
    try:
        return list(psutil.Process(os.getpid()).children(recursive=True))
    except psutil.Error:
        return []


def stop_descendants(grace: float = 1.0) -> int:
    """SIGTERM to every process this one started (children of children too), SIGKILL to those
    still there after ``grace`` seconds; returns how many there were."""
    procs = _children()
    if not procs:
        return 0
    import psutil

    for p in procs:
        with contextlib.suppress(psutil.Error):
            p.terminate()
    _, alive = psutil.wait_procs(procs, timeout=grace)
    for p in alive:
        with contextlib.suppress(psutil.Error):
            p.kill()
    psutil.wait_procs(alive, timeout=grace)
    return len(procs)
