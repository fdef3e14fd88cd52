"""Files written whole or not at all, and zip archives (``.fmu``, ``.ssp``) written reproducibly.

Every file is written to a temporary file beside its target and renamed into place
(:func:`write_atomic`), so a reader never sees a torn file under the target's name and an
interrupted write leaves the previous file intact. The same members give byte-identical
archives (:func:`write_zip`): entries in sorted order, every timestamp fixed at :data:`EPOCH`,
fixed permissions and compression, so a build or a pack of the same sources is the same file.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path

__all__ = ["EPOCH", "write_atomic", "write_zip", "process_alive"]

#: The timestamp of every entry (the earliest a zip can hold).
EPOCH = (1980, 1, 1, 0, 0, 0)
_FILE_MODE = 0o644 << 16
_DIR_MODE = (0o40755 << 16) | 0x10


def process_alive(pid: int) -> bool:
    """True if a process ``pid`` exists (whose temporary files must then be left alone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _mode_0644(path: str) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o644 & ~umask)


def write_atomic(target: Path, data: bytes | str) -> Path:
    """Write ``data`` (text is UTF-8) to ``target`` through a temporary file beside it."""
    target = Path(target)
    content = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(content)
        _mode_0644(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def write_zip(target: Path, members: Mapping[str, bytes | Path],
              stored: tuple[str, ...] = (".fmu", ".zip")) -> Path:
    """Write ``members`` (archive name -> bytes, or a file to read) to ``target`` atomically.

    Entries go in sorted order with fixed timestamps and modes; members whose name ends in one
    of ``stored`` (archives already) are stored, the others deflated. The archive is written
    to a temporary file beside ``target`` and renamed into place, so an interrupted write never
    leaves a torn file under its name. The file gets mode 0644 (less the umask).
    """
    target = Path(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            for name in sorted(members):
                data = members[name]
                content = Path(data).read_bytes() if isinstance(data, Path) else data
                info = zipfile.ZipInfo(name, date_time=EPOCH)
                info.create_system = 3  # unix, so the modes below are read
                if name.endswith("/"):
                    info.external_attr = _DIR_MODE
                    z.writestr(info, b"")
                    continue
                info.external_attr = _FILE_MODE
                info.compress_type = (zipfile.ZIP_STORED if name.endswith(stored)
                                      else zipfile.ZIP_DEFLATED)
                z.writestr(info, content)
        _mode_0644(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
