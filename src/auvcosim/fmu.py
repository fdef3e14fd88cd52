"""FMU files: read a model description and check it against what a system expects.

Shared by the SSP packer (:mod:`auvcosim.ssp.pack`) and the FMI engine
(:mod:`auvcosim.cosim.fmi`); it loads no FMU binary.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import FmuError, SystemDescriptionError
from .files import parse_xml, read_member

__all__ = ["read_model_description", "check_connectors", "INTERFACE_KINDS", "offered_interfaces",
           "pick_interface", "FMI_VERSIONS", "base_type"]

#: The FMI versions the engine imports.
FMI_VERSIONS = ("2.0", "3.0")

#: FMI 3.0 types by the FMI 2.0 / SSP 1.0 type that carries them (``Real``, ``Integer``).
_BASE_TYPES = {"Float64": "Real", "Float32": "Real", **{
    f"{u}Int{n}": "Integer" for u in ("", "U") for n in (8, 16, 32, 64)}}


def base_type(type_name: str) -> str:
    """The FMI 2.0 (and SSP 1.0 connector) type of an FMI 3.0 type: Float64 and Float32 are
    Real, the integer types Integer; FMI 2.0 types, Boolean, String and Enumeration are
    themselves."""
    return _BASE_TYPES.get(type_name, type_name)


def _fmi_version(path: Path, component: str) -> None:
    """The archive checked within the limits (:func:`auvcosim.files.check_archive`) and its
    ``modelDescription.xml`` parsed safely: it must say ``fmiVersion="2.0"`` or ``"3.0"``."""
    label = f"component {component}: {path}"
    if Path(path).is_dir():
        raise FmuError(f"{label} is a folder, not an FMU (zip) archive")
    try:
        with zipfile.ZipFile(path):
            pass
    except (zipfile.BadZipFile, OSError):
        raise FmuError(f"{label} is not an FMU (zip) archive") from None
    try:
        data = read_member(Path(path), "modelDescription.xml", label)
        if data is None:
            raise FmuError(f"{label} has no modelDescription.xml")
        version = parse_xml(data, f"{label} (modelDescription.xml)").get("fmiVersion")
    except FmuError:
        raise
    except SystemDescriptionError as exc:
        raise FmuError(str(exc)) from None
    if version not in FMI_VERSIONS:
        raise FmuError(f"{label}: FMI {version} is not supported by this engine (FMI 2.0 "
                       "co-simulation and model exchange, FMI 3.0 co-simulation)")


#: The FMI 2.0 interfaces a component can run as: ``cs`` (Co-Simulation) or ``me`` (Model
#: Exchange, integrated by our master: :mod:`auvcosim.cosim.me`).
INTERFACE_KINDS = {"cs": "Co-Simulation", "me": "Model Exchange"}


def offered_interfaces(md: Any) -> tuple[str, ...]:
    """The interfaces the model description offers, of ``cs`` and ``me``."""
    return tuple(k for k, present in (("cs", md.coSimulation is not None),
                                      ("me", md.modelExchange is not None)) if present)


def pick_interface(md: Any, component: str, path: Path, asked: str | None = None) -> str:
    """``asked`` (``cs`` or ``me``) if the FMU offers it, else :class:`FmuError` naming the
    component; with nothing asked, Co-Simulation if offered, else Model Exchange."""
    offered = offered_interfaces(md)
    if asked is None:
        return offered[0]
    if asked not in INTERFACE_KINDS:
        raise FmuError(f"--interface {component}={asked}: choose cs or me")
    if asked not in offered:
        have = " and ".join(INTERFACE_KINDS[k] for k in offered)
        raise FmuError(f"--interface {component}={asked}: component {component}: {path} has "
                       f"no {INTERFACE_KINDS[asked]} interface (it offers {have} only)")
    return asked


def read_model_description(path: Path, component: str, interface: str | None = None) -> Any:
    """The FMU's model description (fmpy's ``ModelDescription``); it must be an FMI 2.0
    FMU with a co-simulation or model exchange interface (``interface`` ``cs`` or ``me``:
    that one, see :func:`pick_interface`). Raises :class:`~auvcosim.errors.FmuError` naming
    the component."""
    from fmpy import read_model_description as fmpy_read

    _fmi_version(path, component)
    try:
        md = fmpy_read(str(path), validate=False)
    except zipfile.BadZipFile:
        raise FmuError(f"component {component}: {path} is not an FMU (zip) archive") from None
    except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exception for a bad description
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise FmuError(f"component {component}: {path}: unreadable model description ({msg})") \
            from None
    if md.fmiVersion not in FMI_VERSIONS or (md.coSimulation is None
                                             and md.modelExchange is None):
        raise FmuError(f"component {component}: {path} is not an FMI 2.0 or 3.0 co-simulation "
                       f"or model exchange FMU (fmiVersion {md.fmiVersion})")
    if interface is not None:
        pick_interface(md, component, path, interface)
    return md


def check_connectors(component: str, connectors: Mapping[str, str | None], md: Any,
                     path: Path, types: Mapping[str, str] | None = None) -> None:
    """Every SSD connector of ``component`` must be a variable of the FMU with the same
    causality (and the same type, for the connectors in ``types``)."""
    variables = {v.name: v for v in md.modelVariables}
    for name, given in (types or {}).items():
        v = variables.get(name)
        if v is not None and given != base_type(v.type) \
                and (v.type, given) != ("Enumeration", "Integer"):
            raise FmuError(f"component {component}: connector {name} is {given} in the SSD but "
                           f"{v.type} in {path}")
    for name, kind in connectors.items():
        v = variables.get(name)
        if v is None:
            raise FmuError(f"component {component}: connector {name!r} is not a variable of "
                           f"{path}")
        if kind is not None and v.causality != kind:
            raise FmuError(f"component {component}: connector {name} is an {kind} in the SSD "
                           f"but an {v.causality} in {path}")
