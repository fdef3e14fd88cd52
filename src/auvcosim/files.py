"""Files written whole or not at all, zip archives (``.fmu``, ``.ssp``) written reproducibly and
read within bounds, and XML parsed safely.

Every file is written to a temporary file beside its target and renamed into place
(:func:`write_atomic`), so a reader never sees a torn file under the target's name and an
interrupted write leaves the previous file intact. The same members give byte-identical
archives (:func:`write_zip`): entries in sorted order, every timestamp fixed at :data:`EPOCH`,
fixed permissions and compression, so a build or a pack of the same sources is the same file.

Archives and XML come from users, so they are read as untrusted:

* :func:`check_archive` refuses, before anything is extracted, an entry whose name is absolute,
  has a drive letter, a ``:`` or a ``..`` part (``\\`` counts as a separator), more than
  :attr:`ArchiveLimits.max_members` entries, more than :attr:`ArchiveLimits.max_total` bytes
  uncompressed in all, or an entry over 1 MiB that expands more than
  :attr:`ArchiveLimits.max_ratio` times (a zip bomb). The limits in force are those of
  :func:`archive_limits` (a context; the CLI's ``--archive-max-size`` and
  ``--archive-max-ratio`` raise them). :func:`extract_archive` then extracts within them.
* :func:`parse_xml` parses with lxml with entity resolution, DTD loading and network access
  turned off, and refuses any document with a DOCTYPE (SSD, SSV and model descriptions need
  none): no external entity is read, no entity expands (billion laughs), no URL is fetched.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from .errors import SystemDescriptionError

__all__ = ["EPOCH", "write_atomic", "write_zip", "process_alive", "ArchiveLimits",
           "archive_limits", "current_limits", "check_archive", "extract_archive",
           "unsafe_member", "parse_xml", "read_member", "archive_names"]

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
    content = data.encode("utf-8") if isinstance(data, str) else data
    with _replacing(Path(target)) as tmp:
        tmp.write_bytes(content)
    return Path(target)


@contextlib.contextmanager
def _replacing(target: Path) -> Iterator[Path]:
    """A temporary file beside ``target`` to write; renamed onto ``target`` (mode 0644 less
    the umask) when the block ends, removed if it raises, so ``target`` is never torn."""
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        _mode_0644(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_zip(target: Path, members: Mapping[str, bytes | Path],
              stored: tuple[str, ...] = (".fmu", ".zip")) -> Path:
    """Write ``members`` (archive name -> bytes, or a file to read) to ``target`` atomically.

    Entries go in sorted order with fixed timestamps and modes; members whose name ends in one
    of ``stored`` (archives already) are stored, the others deflated. The archive is written
    to a temporary file beside ``target`` and renamed into place, so an interrupted write never
    leaves a torn file under its name. The file gets mode 0644 (less the umask).
    """
    target = Path(target)
    with _replacing(target) as tmp, zipfile.ZipFile(tmp, "w") as z:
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
    return target


# ------------------------------------------------------------------------ untrusted archives


@dataclass(frozen=True)
class ArchiveLimits:
    """Bounds on what an ``.ssp`` or ``.fmu`` archive may expand to."""

    #: Total uncompressed bytes of all entries (2 GiB).
    max_total: int = 2 * 2**30
    #: Largest uncompressed / compressed size of one entry bigger than :attr:`ratio_above`.
    max_ratio: float = 200.0
    #: Entries of at most this many bytes may have any ratio (1 MiB).
    ratio_above: int = 2**20
    #: Number of entries.
    max_members: int = 10_000


_LIMITS: ContextVar[ArchiveLimits | None] = ContextVar("archive_limits", default=None)


def current_limits() -> ArchiveLimits:
    """The archive limits in force (:func:`archive_limits`)."""
    return _LIMITS.get() or ArchiveLimits()


@contextlib.contextmanager
def archive_limits(max_total: int | None = None, max_ratio: float | None = None
                   ) -> Iterator[ArchiveLimits]:
    """Archive limits for the code inside the ``with`` (None: the default)."""
    base = ArchiveLimits()
    limits = ArchiveLimits(max_total=base.max_total if max_total is None else int(max_total),
                           max_ratio=base.max_ratio if max_ratio is None else float(max_ratio))
    token = _LIMITS.set(limits)
    try:
        yield limits
    finally:
        _LIMITS.reset(token)


def unsafe_member(name: str) -> str | None:
    """Why an archive entry name cannot be extracted (None if it can)."""
    if "\0" in name or any(ord(c) < 32 for c in name):
        return "has a control character"
    if ":" in name:
        return "has a ':' (a drive letter or a stream)"
    p = PurePosixPath(name.replace("\\", "/"))
    if p.is_absolute() or name.startswith(("/", "\\")):
        return "is an absolute path"
    if ".." in p.parts:
        return "has a '..' part"
    return None


def check_archive(z: zipfile.ZipFile, label: object) -> list[zipfile.ZipInfo]:
    """The entries of ``z``, each checked against :func:`current_limits` and
    :func:`unsafe_member`; raises :class:`~auvcosim.errors.SystemDescriptionError` naming
    ``label`` and the entry."""
    limits = current_limits()
    infos = z.infolist()
    if len(infos) > limits.max_members:
        raise SystemDescriptionError(f"{label}: {len(infos)} entries, more than the limit of "
                                     f"{limits.max_members}")
    total = 0
    for info in infos:
        why = unsafe_member(info.filename)
        if why is not None:
            raise SystemDescriptionError(f"{label}: entry {info.filename!r} {why}; refused")
        size = info.file_size
        total += size
        if size > limits.ratio_above and size > limits.max_ratio * max(info.compress_size, 1):
            raise SystemDescriptionError(
                f"{label}: entry {info.filename!r} expands {size / max(info.compress_size, 1):.0f}"
                f" times ({size} bytes), more than the limit of {limits.max_ratio:g} "
                "(--archive-max-ratio)")
        if total > limits.max_total:
            raise SystemDescriptionError(
                f"{label}: more than {limits.max_total} bytes uncompressed (the limit, "
                "--archive-max-size)")
    return infos


def _open_zip(path: Path, label: object) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zipfile.LargeZipFile):
        raise SystemDescriptionError(f"{label}: not a valid zip archive") from None
    except IsADirectoryError:
        raise SystemDescriptionError(f"{label}: is a folder, not an archive") from None
    except OSError as exc:
        raise SystemDescriptionError(f"{label}: cannot read ({exc.strerror})") from None


def extract_archive(path: Path, dest: Path, label: object = None,
                    only: Callable[[str], bool] | None = None) -> Path:
    """Extract the archive ``path`` into the folder ``dest`` within the limits (every entry
    checked first, nothing written outside ``dest``); returns ``dest``. ``only``: extract
    just the entries whose name (``/``-separated) it accepts (all are still checked)."""
    label = path if label is None else label
    dest = Path(dest)
    root = dest.resolve()
    with _open_zip(Path(path), label) as z:
        for info in check_archive(z, label):
            if only is not None and not only(info.filename.replace("\\", "/")):
                continue
            target = (dest / info.filename.replace("\\", "/")).resolve()
            if target != root and root not in target.parents:
                raise SystemDescriptionError(f"{label}: entry {info.filename!r} leaves the "
                                             "archive's folder; refused")
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                with z.open(info) as src, open(target, "wb") as dst:
                    shutil.copyfileobj(src, dst, 2**20)
            except (zipfile.BadZipFile, EOFError, OSError) as exc:
                raise SystemDescriptionError(f"{label}: entry {info.filename!r} cannot be "
                                             f"extracted ({exc})") from None
    return dest


def archive_names(path: Path, label: object = None) -> list[str]:
    """The entry names of an archive, every entry checked (:func:`check_archive`) as if it
    were to be extracted: a hostile archive is refused before anything is listed."""
    label = path if label is None else label
    with _open_zip(Path(path), label) as z:
        return [i.filename for i in check_archive(z, label)]


def read_member(path: Path, member: str, label: object = None) -> bytes | None:
    """One entry of an archive (checked with the rest, within the limits), or None."""
    label = path if label is None else label
    with _open_zip(Path(path), label) as z:
        infos = {i.filename: i for i in check_archive(z, label)}
        info = infos.get(member)
        if info is None:
            return None
        try:
            return z.read(info)
        except (zipfile.BadZipFile, EOFError) as exc:
            raise SystemDescriptionError(f"{label}: entry {member!r} is corrupt ({exc})") \
                from None


# ------------------------------------------------------------------------ untrusted XML


def parse_xml(source: Path | bytes, label: object = None) -> Any:
    """The root element (lxml) of an XML file or bytes, parsed without DTDs, entities or
    network access; a DOCTYPE, a syntax error or an unreadable file raises
    :class:`~auvcosim.errors.SystemDescriptionError` naming ``label``."""
    from lxml import etree

    label = source if label is None and isinstance(source, Path) else label
    if isinstance(source, Path):
        if source.is_dir():
            raise SystemDescriptionError(f"{label}: is a folder, not an XML file")
        try:
            data = source.read_bytes()
        except FileNotFoundError:
            raise SystemDescriptionError(f"{label}: file not found") from None
        except OSError as exc:
            raise SystemDescriptionError(f"{label}: cannot read ({exc.strerror})") from None
    else:
        data = source
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise SystemDescriptionError(f"{label}: has a DOCTYPE or an ENTITY declaration; DTDs "
                                     "and entities are refused")
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                             dtd_validation=False, huge_tree=False, remove_comments=True,
                             remove_pis=True)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise SystemDescriptionError(f"{label}: malformed XML ({exc})") from None
    if root.getroottree().docinfo.doctype:
        raise SystemDescriptionError(f"{label}: has a DOCTYPE; DTDs and entities are refused")
    return root
