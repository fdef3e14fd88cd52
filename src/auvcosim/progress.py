"""Progress of the long steps: a bar on a terminal, one line per stage otherwise.

Every step of the command line that can take more than a couple of seconds reports through
:class:`Stages`: the C build (one stage per FMU and platform), ``reproduce`` (per section),
campaigns and the study (per run). On a terminal (stderr is a tty) it is a tqdm bar; otherwise
(a log, CI, a pipe) one line per stage on stderr::

    auvcosim: campaign: 3/60 run 1a2b3c ok (12.4 s)

:func:`set_quiet` (the command line's ``--quiet``) silences all of it.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

__all__ = ["Stages", "set_quiet", "is_quiet", "on_terminal"]

_QUIET = False


def set_quiet(quiet: bool) -> None:
    """Silence (True) or allow (False) every progress report of this process."""
    global _QUIET
    _QUIET = bool(quiet)


def is_quiet() -> bool:
    return _QUIET


def on_terminal(stream: TextIO | None = None) -> bool:
    """True if ``stream`` (default stderr) is a terminal."""
    stream = stream or sys.stderr
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Stages:
    """``total`` stages of ``desc``, reported as each one starts or ends.

    ``start(label)`` names the stage under way (the bar's postfix; a line ``... label`` when not
    on a terminal and ``announce``), ``done(label)`` counts one stage done (a line with the
    count and the elapsed time). ``enabled=False`` or :func:`set_quiet` make it silent; it is
    also a context manager that closes the bar.
    """

    def __init__(self, desc: str, total: int | None, *, unit: str = "step",
                 initial: int = 0, enabled: bool = True, announce: bool = False,
                 stream: TextIO | None = None):
        self.desc, self.total, self.unit = desc, total, unit
        self.count = initial
        self.stream = stream or sys.stderr
        self.enabled = enabled and not _QUIET
        self.announce = announce
        self.t0 = time.monotonic()
        self.bar: Any = None
        if self.enabled and on_terminal(self.stream):
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit=unit, desc=desc,
                            file=self.stream, mininterval=0.5, dynamic_ncols=True, leave=False)

    def _line(self, text: str) -> None:
        print(f"auvcosim: {self.desc}: {text}", file=self.stream, flush=True)

    def start(self, label: str) -> None:
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(label, refresh=True)
        elif self.announce:
            of = f"{self.count + 1}/{self.total}" if self.total else f"{self.count + 1}"
            self._line(f"{of} {label} ...")

    def done(self, label: str = "", n: int = 1) -> None:
        self.count += n
        if not self.enabled:
            return
        if self.bar is not None:
            if label:
                self.bar.set_postfix_str(label, refresh=False)
            self.bar.update(n)
            return
        of = f"{self.count}/{self.total}" if self.total else f"{self.count}"
        self._line(f"{of} {label}{' ' if label else ''}"
                   f"({time.monotonic() - self.t0:.1f} s)")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> Stages:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
