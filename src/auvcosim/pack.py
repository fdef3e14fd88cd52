"""``auvcosim pack``: the closed loop as one SSP 1.0 archive (``.ssp``).

Layout of the archive (SSP 1.0, section 2.1)::

    SystemStructure.ssd          the system (root of the archive)
    resources/AuvPlant.fmu       each component's FMU, at its ``source`` path in the SSD
    resources/*.ssv              the parameter sets (bound ones and alternatives)

The SSD and every SSV are checked against the SSP 1.0 XML schema, every component's FMU must
exist and match its connectors (names and causalities) in the SSD; any problem is an
:class:`~auvcosim.errors.InputError` with a one-line message that names the file.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path, PurePosixPath

from .errors import InputError
from .master import FmuNotFoundError, check_connectors, read_fmu
from .ssp import NS, SystemDescriptionError, load_system, validate_schema

__all__ = ["PackError", "pack", "SSD_NAME"]

SSD_NAME = "SystemStructure.ssd"


class PackError(InputError):
    """The archive cannot be written as asked (bad paths, unwritable output)."""


def _relative_member(source: str, ssd: Path, what: str) -> str:
    """A path in the SSD as an archive member name: relative, forward slashes, inside."""
    p = PurePosixPath(source.replace("\\", "/"))
    if p.is_absolute() or ":" in source or ".." in p.parts or not p.parts:
        raise PackError(f"{ssd}: {what} {source!r} must be a relative path inside the archive")
    return str(p)


def _binding_sources(ssd: Path) -> list[str]:
    root = ET.parse(ssd).getroot()
    return [b.get("source") for b in root.iter(f"{{{NS['ssd']}}}ParameterBinding")
            if b.get("source")]


def pack(out: Path, fmu_dir: Path, system: Path) -> Path:
    """Write ``out`` (an ``.ssp`` zip) from the system folder (or ``.ssd``) and built FMUs.

    Parameters
    ----------
    out
        The archive to write (parent folders are created; written atomically).
    fmu_dir
        Where ``build_fmus.py`` put the FMUs; a component's FMU is ``fmu_dir / <name of its
        source>``, or else the file at its ``source`` next to the SSD.
    system
        A folder holding ``SystemStructure.ssd`` (``ssp/``) or an ``.ssd`` file.

    Returns
    -------
    Path
        ``out``.
    """
    out, fmu_dir, system = Path(out), Path(fmu_dir), Path(system)
    if out.suffix != ".ssp":
        raise PackError(f"--out {out}: the archive's name must end in .ssp")
    ssd = system / SSD_NAME if system.is_dir() else system
    if not ssd.is_file():
        raise SystemDescriptionError(f"{ssd}: file not found")
    validate_schema(ssd, "ssd")
    spec = load_system(ssd)  # reads and schema-checks the bound SSVs, checks the connections
    root = ssd.parent

    members: dict[str, Path] = {SSD_NAME: ssd}
    ssvs = [_relative_member(s, ssd, "parameter set") for s in _binding_sources(ssd)]
    ssvs += [f"resources/{p.name}" for p in sorted((root / "resources").glob("*.ssv"))]
    for member in ssvs:
        path = root / member
        validate_schema(path, "ssv")
        members[member] = path

    for name, comp in spec.components.items():
        member = _relative_member(comp.source, ssd, f"component {name}: source")
        candidates = [fmu_dir / PurePosixPath(member).name, root / member]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            raise FmuNotFoundError(
                f"FMU not found: {candidates[0]} (component {name}, source {comp.source}); "
                f"build it with `python build_fmus.py --out {fmu_dir}`")
        check_connectors(comp, read_fmu(path, name), path)
        members[member] = path

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    except OSError as exc:
        raise PackError(f"--out {out}: cannot write ({exc.strerror})") from None
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for member, path in members.items():
                # FMUs are zips already: store them as they are
                kind = zipfile.ZIP_STORED if member.endswith(".fmu") else zipfile.ZIP_DEFLATED
                z.write(path, member, compress_type=kind)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
