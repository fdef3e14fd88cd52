"""``auvcosim pack``: the closed loop as one SSP 1.0 archive (``.ssp``).

Layout of the archive (SSP 1.0, section 2.1)::

    SystemStructure.ssd          the system (root of the archive), the default variant
    <variant>.ssd                the other variants (SSP 1.0, section 3: more SSDs at the root)
    resources/AuvPlant.fmu       each component's FMU, at its ``source`` path in the SSD
    resources/*.ssv              the parameter sets (bound ones and alternatives)

The SSD and every SSV are checked against the SSP 1.0 XML schema, every component's FMU must
exist and match its connectors (names and causalities) in the SSD; any problem is an
:class:`~auvcosim.errors.InputError` with a one-line message that names the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath

from ..errors import PackError, SystemDescriptionError
from ..files import parse_xml, write_zip
from ..fmu import check_connectors, read_model_description
from .read import list_variants, load_system, locate_fmu, validate_schema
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


def pack(out: Path, fmu_dir: Path, system: Path,
         fmus: Mapping[str, str | Path] | None = None) -> Path:
    """Write ``out`` (an ``.ssp`` zip) from the system folder (or ``.ssd``) and built FMUs.

    Parameters
    ----------
    out
        The archive to write (parent folders are created; written atomically and
        reproducibly: the same inputs give the same bytes).
    fmu_dir
        Where ``auvcosim build-fmus`` put the FMUs; a component's FMU is found by
        :func:`auvcosim.ssp.read.locate_fmu` (``fmu_dir`` first).
    system
        A folder holding ``SystemStructure.ssd`` (``ssp/``), whose every root-level ``.ssd``
        (the variants, :mod:`auvcosim.scenarios.catalogue`) goes into the archive; or one ``.ssd``
        file, packed as the archive's ``SystemStructure.ssd``.
    fmus
        ``{component: FMU file}`` taken instead of ``fmu_dir``'s for that component in every
        SSD (``auvcosim pack --fmu plant=build/fmus-c/AuvPlant.fmu``: the C plant with the
        pythonfmu supervisor, a mixed loop); every name must be a component of some SSD.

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
    root = ssd.parent
    ssds = {SSD_NAME: ssd}
    if system.is_dir():
        ssds |= {p.name: p for p in list_variants(system).values() if p.name != SSD_NAME}
    members: dict[str, bytes | Path] = {}
    chosen = {name: Path(f) for name, f in (fmus or {}).items()}
    for name, f in chosen.items():
        if not f.is_file():
            raise PackError(f"--fmu {name}={f}: file not found")
    used: set[str] = set()
    for member, path in ssds.items():
        members[member] = path
        used |= _pack_ssd(path, root, fmu_dir, members, chosen)
    unknown = sorted(set(chosen) - used)
    if unknown:
        raise PackError(f"--fmu {unknown[0]}={chosen[unknown[0]]}: no component "
                        f"{unknown[0]!r} in {ssd} or its variants")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        return write_zip(out, members)
    except OSError as exc:
        raise PackError(f"--out {out}: cannot write ({exc.strerror})") from None


def _pack_ssd(ssd: Path, root: Path, fmu_dir: Path, members: dict[str, bytes | Path],
              chosen: Mapping[str, Path]) -> set[str]:
    """Check one SSD (schema, parameter sets, connections, each FMU against its connectors)
    and add what it refers to, and every SSV of ``resources/``, to ``members``; returns the
    components of ``chosen`` it has."""
    validate_schema(ssd, "ssd")
    spec = load_system(ssd)  # reads and schema-checks the bound SSVs, checks the connections
    ssvs = [_relative_member(s, ssd, "parameter set") for s in _binding_sources(ssd)]
    ssvs += [f"resources/{p.name}" for p in sorted((root / "resources").glob("*.ssv"))]
    for member in ssvs:
        if member not in members:
            path = root / member
            validate_schema(path, "ssv")
            members[member] = path
    for name, comp in spec.components.items():
        member = _relative_member(comp.source, ssd, f"component {name}: source")
        path = chosen[name] if name in chosen else locate_fmu(spec, name, fmu_dir)
        check_connectors(name, comp.connectors, read_model_description(path, name), path)
        previous = members.get(member)
        if isinstance(previous, Path) and previous.resolve() != path.resolve():
            raise PackError(f"{ssd}: component {name}: {member} would be both {previous} and "
                            f"{path}; give --fmu for every component with that source")
        members[member] = path
    return set(chosen) & set(spec.components)
