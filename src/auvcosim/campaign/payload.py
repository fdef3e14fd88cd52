"""What every worker receives once: the system as an ``.ssp`` archive, and the parameter sets.

A campaign sends its system to each worker once (a Dask worker plugin carries it; see
:mod:`auvcosim.campaign.execute`), never with each task. A task names the payload by its
digest; the worker writes the payload's files into a folder of its own once
(:func:`materialize`) and loads the system from it once per process (:func:`local_system`).

The system is always shipped as an archive, so a worker on another machine needs nothing but
auvcosim: an ``.ssp`` is sent as it is; a folder or an ``.ssd`` is zipped (reproducibly, by
:func:`auvcosim.files.write_zip`) with everything under its ``resources/`` folder and, for the
FMI engine, each component's FMU where :func:`auvcosim.ssp.read.locate_fmu` finds it.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from ..errors import SettingError
from ..files import write_zip
from ..ssp.read import load_system, locate_fmu
from ..ssp.system import SystemSpec

__all__ = ["Payload", "SYSTEM_MEMBER", "system_payload", "materialize", "local_system",
           "local_file", "forget"]

#: The payload's name for the system archive.
SYSTEM_MEMBER = "system.ssp"

_DIRS: dict[str, Path] = {}
_SYSTEMS: dict[str, SystemSpec] = {}


@dataclass(frozen=True)
class Payload:
    """Files by name (``system.ssp``, ``ssv/<digest>/<name>.ssv``, ``bank/<digest>/<name>``)
    and their joint digest."""

    digest: str
    files: dict[str, bytes]

    @property
    def size(self) -> int:
        return sum(len(b) for b in self.files.values())


def _archive(system: SystemSpec, engine: str) -> bytes:
    root = system.root
    members: dict[str, bytes | Path] = {"SystemStructure.ssd": system.path}
    resources = root / "resources"
    if resources.is_dir():
        for path in sorted(resources.rglob("*")):
            if path.is_file():
                members[str(PurePosixPath(*path.relative_to(root).parts))] = path
    if engine == "fmi":
        for name, comp in system.components.items():
            member = str(PurePosixPath(comp.source.replace("\\", "/")))
            if member not in members:
                members[member] = locate_fmu(system, name)
    with tempfile.TemporaryDirectory(prefix="auvcosim-payload-") as tmp:
        target = Path(tmp) / SYSTEM_MEMBER
        write_zip(target, members)
        return target.read_bytes()


def system_payload(system: SystemSpec, path: Path, engine: str,
                   ssv_files: dict[str, Path], banks: dict[str, bytes] | None = None
                   ) -> Payload:
    """The payload of a campaign on ``system`` (loaded from ``path``) with these parameter
    sets (payload name -> file) and bank files the archive does not carry (payload name ->
    the bytes the spec check read)."""
    try:
        archive = (path.read_bytes() if path.is_file() and path.suffix == ".ssp"
                   else _archive(system, engine))
    except OSError as exc:
        raise SettingError(f"system {path}: cannot read it ({exc})") from None
    files = {SYSTEM_MEMBER: archive, **{n: p.read_bytes() for n, p in sorted(ssv_files.items())},
             **dict(sorted((banks or {}).items()))}
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return Payload(digest=h.hexdigest()[:16], files=files)


def materialize(payload: Payload, parent: Path) -> Path:
    """Write the payload's files under ``parent/<digest>/`` once per process; returns that
    folder."""
    if payload.digest in _DIRS and _DIRS[payload.digest].is_dir():
        return _DIRS[payload.digest]
    folder = Path(parent) / f"auvcosim-{payload.digest}"
    for name, data in payload.files.items():
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    _DIRS[payload.digest] = folder
    return folder


def local_file(digest: str, name: str) -> Path:
    """The materialized file ``name`` of the payload ``digest`` in this process."""
    if digest not in _DIRS:
        raise RuntimeError(f"payload {digest} is not on this worker (its plugin did not run)")
    return _DIRS[digest] / name


def local_system(digest: str) -> SystemSpec:
    """The system of payload ``digest``, loaded once per process."""
    if digest not in _SYSTEMS:
        _SYSTEMS[digest] = load_system(local_file(digest, SYSTEM_MEMBER))
    return _SYSTEMS[digest]


def forget(digest: str) -> None:
    """Drop this process's copy of the payload (the folder is left to its owner)."""
    spec = _SYSTEMS.pop(digest, None)
    if spec is not None:
        spec.close()
    _DIRS.pop(digest, None)
