"""One writer per output folder: an advisory lock on ``<folder>/.auvcosim.lock``.

A campaign (or a study) takes the lock after every check has passed and holds it until it has
written its table and report; a second one on the same folder is refused
(:class:`~auvcosim.errors.SettingError`, exit 2) and the first goes on untouched. The lock is
``fcntl.flock`` on an open descriptor: the kernel releases it when the holder exits, however
it exits (a ``kill -9`` included), so a crashed holder never leaves the folder stuck. The file
itself stays (removing a lock file races with a process opening it); it holds the pid of the
last holder, for the message. Where ``fcntl`` is missing (Windows) no lock is taken.

:func:`check_free` asks without creating anything, so a refused command changes nothing on
disk; :func:`hold` creates the folder and the file and takes the lock.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from ..errors import SettingError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_NAME", "check_free", "hold"]

#: The lock file's name in the output folder.
LOCK_NAME = ".auvcosim.lock"
_OPEN = os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)


def _busy(folder: Path, fd: int, flag: str) -> SettingError:
    try:
        holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        holder = ""
    who = f"process {holder}" if holder.isdigit() else "another process"
    return SettingError(f"{flag} {folder}: {who} is writing there (it holds "
                        f"{folder / LOCK_NAME}); wait for it to finish or choose another folder")


def _try(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def check_free(folder: Path, flag: str = "--output-dir") -> None:
    """Refuse ``folder`` if another process holds its lock (nothing is created or written)."""
    lock = Path(folder) / LOCK_NAME
    if fcntl is None or not lock.is_file():
        return
    try:
        fd = os.open(lock, os.O_RDONLY | _OPEN)
    except OSError:
        return  # unreadable: hold() reports what is wrong
    try:
        if not _try(fd):
            raise _busy(Path(folder), fd, flag)
    finally:
        os.close(fd)  # releases the lock just taken


@contextlib.contextmanager
def hold(folder: Path, flag: str = "--output-dir") -> Iterator[None]:
    """Create ``folder`` if needed and hold its lock for the ``with`` block; refused (one
    line) if another process holds it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if fcntl is None:
        yield
        return
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT | _OPEN, 0o644)
    except OSError as exc:
        raise SettingError(f"{flag} {folder}: cannot open {LOCK_NAME} "
                           f"({exc.strerror or exc})") from None
    try:
        if not _try(fd):
            raise _busy(folder, fd, flag)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)
