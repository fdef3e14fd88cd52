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

from pathlib import Path, PurePosixPath

from ..errors import PackError, SystemDescriptionError
from ..files import parse_xml, write_zip
from ..fmu import check_connectors, read_model_description
from .read import load_system, locate_fmu, validate_schema
from .system import NS

__all__ = ["pack", "SSD_NAME"]

SSD_NAME = "SystemStructure.ssd"


def _relative_member(source: str, ssd: Path, what: str) -> str:
    """A path in the SSD as an archive member name: relative, forward slashes, inside."""
    p = PurePosixPath(source.replace("\\", "/"))
    if p.is_absolute() or ":" in source or ".." in p.parts or not p.parts:
        raise PackError(f"{ssd}: {what} {source!r} must be a relative path inside the archive")
    return str(p)


def _binding_sources(ssd: Path) -> list[str]:
    root = parse_xml(ssd)
    return [s for b in root.iter(f"{{{NS['ssd']}}}ParameterBinding")
            if (s := b.get("source"))]


def pack(out: Path, fmu_dir: Path, system: Path) -> Path:
    """Write ``out`` (an ``.ssp`` zip) from the system folder (or ``.ssd``) and built FMUs.

    Parameters
    ----------
    out
        The archive to write (parent folders are created; written atomically and
        reproducibly: the same inputs give the same bytes).
    fmu_dir
        Where ``build_fmus.py`` put the FMUs; a component's FMU is found by
        :func:`auvcosim.ssp.read.locate_fmu` (``fmu_dir`` first).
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

    members: dict[str, bytes | Path] = {SSD_NAME: ssd}
    ssvs = [_relative_member(s, ssd, "parameter set") for s in _binding_sources(ssd)]
    ssvs += [f"resources/{p.name}" for p in sorted((root / "resources").glob("*.ssv"))]
    for member in ssvs:
        path = root / member
        validate_schema(path, "ssv")
        members[member] = path

    for name, comp in spec.components.items():
        member = _relative_member(comp.source, ssd, f"component {name}: source")
        path = locate_fmu(spec, name, fmu_dir)
        check_connectors(name, comp.connectors, read_model_description(path, name), path)
        members[member] = path

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        return write_zip(out, members)
    except OSError as exc:
        raise PackError(f"--out {out}: cannot write ({exc.strerror})") from None
