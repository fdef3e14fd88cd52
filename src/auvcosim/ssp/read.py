"""Read SSP 1.0 systems: an ``.ssp`` archive, an ``.ssd`` file or a folder, with their SSVs.

Every SSD and SSV is parsed safely (:func:`auvcosim.files.parse_xml`: no DTD, no entities, no
network) and checked against the SSP 1.0 schema (fmpy's copy) on load. An archive is extracted
within :func:`auvcosim.files.current_limits`, and a ``source`` in it (of a component or a
parameter set) must be a relative path inside it. Every parameter value keeps its SSV type
(``ComponentSpec.parameter_types``), which must be the connector's and the variable's.
Step sizes are read from the Open Simulation Platform's annotations, as libcosim does.
:func:`locate_fmu` is the one place that decides where a component's FMU file is.
"""

from __future__ import annotations

import functools
import importlib.util
import posixpath
import re
import shutil
import tempfile
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import FmuNotFoundError, SystemDescriptionError
from ..files import archive_names, extract_archive, parse_xml, unsafe_member
from ..model.parameters import finite_float
from ..scenarios.catalogue import DEFAULT_FILE, NOMINAL_VARIANT, VARIANTS
from .system import (
    DEFAULT_STOP_TIME,
    NS,
    OSP_ANNOTATION,
    ComponentSpec,
    Connection,
    SystemSpec,
    tag,
)

__all__ = [
    "FMU_FALLBACK_DIR",
    "validate_schema",
    "read_ssv",
    "read_ssv_typed",
    "load_system",
    "list_variants",
    "variants",
    "fmu_candidates",
    "locate_fmu",
]

#: Where ``auvcosim build-fmus`` puts the FMUs; searched when the SSD's folder lacks them.
FMU_FALLBACK_DIR = Path("build") / "fmus"


def _parse(path: Path, label: object = None) -> Any:
    return parse_xml(Path(path), path if label is None else label)


_SCHEMA_FILES = {"ssd": "SystemStructureDescription.xsd",
                 "ssv": "SystemStructureParameterValues.xsd"}


@functools.cache
def _schema(kind: str) -> Any:
    """The SSP 1.0 XML schema (the copy that ships with fmpy), loaded once."""
    from lxml import etree

    spec = importlib.util.find_spec("fmpy")
    assert spec is not None and spec.submodule_search_locations is not None
    folder = Path(next(iter(spec.submodule_search_locations))) / "ssp" / "schema"
    return etree.XMLSchema(etree.parse(str(folder / _SCHEMA_FILES[kind])))


def validate_schema(path: Path | Any, kind: str, label: object = None) -> None:
    """Check an SSD (``kind="ssd"``) or SSV (``"ssv"``) file, or its parsed root, against the
    SSP 1.0 schema.

    Raises :class:`SystemDescriptionError` naming the file, line and the first violation.
    """
    label = path if label is None else label
    doc = _parse(path, label) if isinstance(path, Path) else path
    schema = _schema(kind)
    if not schema.validate(doc):
        err = schema.error_log[0]
        msg = err.message
        for prefix, uri in NS.items():
            msg = msg.replace(f"{{{uri}}}", f"{prefix}:")
        raise SystemDescriptionError(
            f"{label}: not valid against the SSP 1.0 schema (line {err.line}: {msg})")


def _float_attr(el: Any, name: str, path: Path, default: float | None = None) -> float:
    raw = el.get(name)
    if raw is None:
        if default is None:
            raise SystemDescriptionError(f"{path}: <{_local(el.tag)}> needs attribute {name}")
        return default
    try:
        return finite_float(raw)
    except ValueError as exc:
        raise SystemDescriptionError(f"{path}: {name}={raw!r}: {exc}") from None


def _local(name: str) -> str:
    return name.rsplit("}", 1)[-1]


def _ssv_boolean(raw: str) -> bool:
    if raw not in ("true", "false", "1", "0"):
        raise ValueError(raw)
    return raw in ("true", "1")


_SSV_TYPES: dict[str, Callable[[str], object]] = {
    "Real": float, "Integer": int, "String": str, "Boolean": _ssv_boolean}


def read_ssv(path: Path | Any) -> dict[str, object]:
    """Parameter name -> value of an SSV file (or an inline ``ssv:ParameterSet`` element)."""
    return {name: value for name, (_, value) in read_ssv_typed(path).items()}


def read_ssv_typed(path: Path | Any, label: object = None) -> dict[str, tuple[str, object]]:
    """Parameter name -> ``(SSV type, value)`` of an SSV file or inline parameter set; the
    type is the element's name (``Real``, ``Integer``, ``Boolean``, ``String``)."""
    if not isinstance(path, Path):
        return _parameter_set(path, path if label is None else label)
    label = path if label is None else label
    root = _parse(path, label)
    if root.tag == tag("ssv", "ParameterSet"):
        validate_schema(root, "ssv", label)
    return _parameter_set(root, label)


def _parameter_set(root: Any, path: object) -> dict[str, tuple[str, object]]:
    if root.tag != tag("ssv", "ParameterSet"):
        raise SystemDescriptionError(f"{path}: root element is not ssv:ParameterSet")
    values: dict[str, tuple[str, object]] = {}
    params = root.find("ssv:Parameters", NS)
    for p in params if params is not None else []:
        name = p.get("name")
        typed = list(p)
        if not name or len(typed) != 1 or _local(typed[0].tag) not in _SSV_TYPES:
            raise SystemDescriptionError(f"{path}: malformed parameter {name!r}")
        raw = typed[0].get("value")
        if raw is None:
            raise SystemDescriptionError(f"{path}: parameter {name} has no value")
        kind = _local(typed[0].tag)
        try:
            values[name] = (kind, _SSV_TYPES[kind](raw))
        except ValueError:
            raise SystemDescriptionError(f"{path}: parameter {name} = {raw!r} is not a "
                                         f"{kind}") from None
    return values


class _Extracted:
    """A temporary folder holding an extracted ``.ssp``: removed by :meth:`cleanup` or, silently,
    when the :class:`SystemSpec` that holds it is garbage collected (``TemporaryDirectory``
    warns in that case, which a test suite with ``filterwarnings = error`` turns into noise)."""

    def __init__(self, prefix: str):
        self.name = tempfile.mkdtemp(prefix=prefix)
        self._finalizer = weakref.finalize(self, shutil.rmtree, self.name, ignore_errors=True)

    def cleanup(self) -> None:
        self._finalizer()


def list_variants(folder: Path) -> dict[str, Path]:
    """Variant name -> SSD of a system folder (or extracted archive): every ``.ssd`` at its
    root, named by its file stem; ``SystemStructure.ssd``, the default, is ``nominal``."""
    out = {}
    for ssd in sorted(Path(folder).glob("*.ssd")):
        name = NOMINAL_VARIANT if ssd.name == DEFAULT_FILE else ssd.stem
        out[name] = ssd
    return out


def variants(system: str | Path) -> list[str]:
    """The variant names of an ``.ssp`` archive, a folder or the folder of an ``.ssd``."""
    p = Path(system)
    if p.suffix == ".ssp" and p.is_file():
        names = [n for n in archive_names(p) if "/" not in n.replace("\\", "/")
                 and n.endswith(".ssd")]
        return sorted(NOMINAL_VARIANT if n == DEFAULT_FILE else n[:-4] for n in names)
    return sorted(list_variants(p if p.is_dir() else p.parent))


def _pick(root: Path, variant: str | None, label: Path) -> Path:
    """The SSD of ``variant`` in ``root`` (``SystemStructure.ssd`` for None or nominal)."""
    found = list_variants(root)
    key = NOMINAL_VARIANT if variant in (None, "SystemStructure") else variant
    if key not in found:
        if variant is None:
            raise SystemDescriptionError(f"{label}: has no {DEFAULT_FILE}")
        waiting = VARIANTS[key].missing if key in VARIANTS else {}
        why = "".join(f"; {key} needs {', '.join(names)} in {ssv}, which the models do not "
                      "have yet" for ssv, names in waiting.items())
        raise SystemDescriptionError(f"{label}: no variant {variant!r} (it has "
                                     f"{', '.join(sorted(found)) or 'none'}){why}")
    return found[key]


def _is_fmu(name: str) -> bool:
    return name.lower().endswith(".fmu")


def _member(source: str) -> str:
    """The archive entry a component's ``source`` names (relative to the root)."""
    return posixpath.normpath(source.replace("\\", "/"))


def _resolve(system: str | Path, variant: str | None = None) -> tuple[Path, object]:
    p = Path(system)
    if not p.exists():
        raise SystemDescriptionError(f"{p}: no such file or folder")
    if p.is_dir():
        if variant is None and not (p / DEFAULT_FILE).exists():
            raise SystemDescriptionError(f"{p}: folder has no {DEFAULT_FILE}")
        return _pick(p, variant, p), None
    if p.suffix == ".ssp":  # all but the FMUs: load_system extracts those the SSD uses
        tmp = _Extracted(prefix="auvcosim-ssp-")
        try:
            extract_archive(p, Path(tmp.name), p, only=lambda n: not _is_fmu(n))
        except SystemDescriptionError:
            tmp.cleanup()
            raise
        if not (Path(tmp.name) / DEFAULT_FILE).exists():
            tmp.cleanup()
            raise SystemDescriptionError(f"{p}: archive has no {DEFAULT_FILE}")
        try:
            return _pick(Path(tmp.name), variant, p), tmp
        except SystemDescriptionError:
            tmp.cleanup()
            raise
    if p.suffix == ".ssd":
        return (p if variant is None else _pick(p.parent, variant, p.parent)), None
    raise SystemDescriptionError(f"{p}: expected an .ssp archive, an .ssd file or a folder")


def load_system(system: str | Path, variant: str | None = None) -> SystemSpec:
    """Read an ``.ssp`` archive, an ``.ssd`` file or a folder holding ``SystemStructure.ssd``.

    ``variant`` picks another SSD at the root of the archive or folder (``<variant>.ssd``;
    ``nominal`` is ``SystemStructure.ssd``, the default); see :mod:`auvcosim.scenarios.catalogue`.
    Whichever SSD is picked is read as untrusted (see the module docstring).
    """
    ssd, tmp = _resolve(system, variant)
    label = ssd
    if tmp is not None:  # SSP's reference to an archive's variant: archive.ssp#variant.ssd
        label = Path(system) if ssd.name == DEFAULT_FILE else Path(f"{system}#{ssd.name}")
    root = _parse(ssd, label)
    if root.tag != tag("ssd", "SystemStructureDescription"):
        raise SystemDescriptionError(f"{label}: root element is not ssd:SystemStructureDescription")
    validate_schema(root, "ssd", label)
    sys_el = root.find("ssd:System", NS)
    if sys_el is None:
        raise SystemDescriptionError(f"{label}: no ssd:System element")
    components: dict[str, ComponentSpec] = {}
    for el in sys_el.findall("ssd:Elements/ssd:Component", NS):
        comp = _component(el, ssd, label, archive=tmp is not None)
        if comp.name in components:
            raise SystemDescriptionError(f"{label}: component {comp.name!r} declared twice")
        components[comp.name] = comp
    if not components:
        raise SystemDescriptionError(f"{label}: the system has no components")
    if tmp is not None:  # the FMUs this SSD uses, and only those
        wanted = {_member(c.source) for c in components.values()}
        extract_archive(Path(system), ssd.parent, Path(system),
                        only=lambda n: _is_fmu(n) and posixpath.normpath(n) in wanted)
    spec = SystemSpec(path=ssd, components=components,
                      connections=_connections(sys_el, components, label), _tmp=tmp,
                      origin=Path(system),
                      variant=NOMINAL_VARIANT if ssd.name == DEFAULT_FILE else ssd.stem,
                      description=sys_el.get("description") or "")
    exp = root.find("ssd:DefaultExperiment", NS)
    if exp is not None:
        spec.start_time = _float_attr(exp, "startTime", label, 0.0)
        spec.stop_time = _float_attr(exp, "stopTime", label, DEFAULT_STOP_TIME)
        alg = exp.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']"
                       "/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if alg is not None:
            spec.base_step = _float_attr(alg, "baseStepSize", label)
    return spec


def _inside(source: str, label: object, what: str) -> None:
    """A ``source`` in an archive must be a relative path inside it."""
    why = unsafe_member(source)
    if why is not None:
        raise SystemDescriptionError(f"{label}: {what} source {source!r} {why}; a source in an "
                                     "archive must be a relative path inside it")


def _connector_type(c: Any) -> str | None:
    """The type element of an SSD connector (``Real``, ``Integer``...), if any."""
    for child in c:
        if isinstance(child.tag, str) and child.tag.startswith(f"{{{NS['ssc']}}}"):
            return _local(child.tag)
    return None


def _component(el: Any, ssd: Path, label: Path, archive: bool) -> ComponentSpec:
    """One ``ssd:Component``: source, connectors, parameter bindings and step-size hint."""
    name, source = el.get("name"), el.get("source")
    if not name or not source:
        raise SystemDescriptionError(f"{label}: a Component needs name and source")
    if archive:
        _inside(source, label, f"component {name}:")
    model = re.sub(r"\.fmu$", "", Path(source).name)
    comp = ComponentSpec(name=name, source=source, model=model)
    for c in el.findall("ssd:Connectors/ssd:Connector", NS):
        comp.connectors[c.get("name") or ""] = c.get("kind")
        kind = _connector_type(c)
        if kind is not None:
            comp.connector_types[c.get("name") or ""] = kind
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        src = b.get("source")
        if src:
            if archive:
                _inside(src, label, f"component {name}: parameter set")
            ssv = ssd.parent / src
            if not ssv.exists():
                raise SystemDescriptionError(
                    f"{label}: component {name}: parameter set {src} not found")
            origin = f"{src} in {label}" if archive else str(ssv)
            comp.set_typed_parameters(read_ssv_typed(ssv, origin), origin)
        else:
            inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if inline is not None:
                comp.set_typed_parameters(_parameter_set(inline, f"{label} ({name})"),
                                          str(label))
    hint = el.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']/osp:StepSizeHint",
                   NS)
    if hint is not None:
        comp.step = _float_attr(hint, "value", label)
    return comp


def _connections(sys_el: Any, components: dict[str, ComponentSpec],
                 label: Path) -> list[Connection]:
    """The system's connections, each checked; at most one into any input."""
    connections: list[Connection] = []
    driven: dict[tuple[str, str], str] = {}
    for c in sys_el.findall("ssd:Connections/ssd:Connection", NS):
        conn = Connection(c.get("startElement") or "", c.get("startConnector") or "",
                          c.get("endElement") or "", c.get("endConnector") or "")
        _check_connection(conn, components, label)
        end = (conn.dst, conn.dst_var)
        if end in driven:
            raise SystemDescriptionError(
                f"{label}: connection {conn}: input {conn.dst}.{conn.dst_var} is already "
                f"driven by {driven[end]} (one connection per input)")
        driven[end] = f"{conn.src}.{conn.src_var}"
        connections.append(conn)
    return connections


def _check_connection(conn: Connection, components: dict[str, ComponentSpec],
                      label: object) -> None:
    for comp, var, kinds, end in ((conn.src, conn.src_var, ("output", "parameter"), "start"),
                                  (conn.dst, conn.dst_var, ("input",), "end")):
        if comp not in components:
            raise SystemDescriptionError(f"{label}: connection {conn}: unknown component {comp!r}")
        kind = components[comp].connectors.get(var)
        if kind is None:
            raise SystemDescriptionError(
                f"{label}: connection {conn}: {comp} has no connector {var!r}")
        if kind not in kinds:
            raise SystemDescriptionError(
                f"{label}: connection {conn}: {comp}.{var} is an {kind}, cannot be the {end}")


def fmu_candidates(spec: SystemSpec, component: str,
                   fmu_dir: str | Path | None = None) -> list[Path]:
    """Where the FMU of ``component`` may be, in the order they are tried.

    1. ``fmu_dir / <name of the source>``, if a folder of built FMUs is given (``auvcosim pack
       --fmu-dir``);
    2. the component's ``source``, relative to the SSD;
    3. with no ``fmu_dir``, for a folder or an ``.ssd`` (not an archive, which is
       self-contained): ``build/fmus/<name>`` from the working directory, then
       ``build/fmus/<name>`` beside the SSD's folder (so ``auvcosim simulate
       /path/to/repo/ssp`` works from anywhere).
    """
    source = spec.components[component].source
    name = Path(source).name
    found: list[Path] = []
    if fmu_dir is not None:
        found.append(Path(fmu_dir) / name)
    found.append(spec.root / source)
    if fmu_dir is None and not spec.is_archive:
        found += [FMU_FALLBACK_DIR / name, spec.root.parent / FMU_FALLBACK_DIR / name]
    unique: list[Path] = []
    for p in found:
        if p.resolve() not in {q.resolve() for q in unique}:
            unique.append(p)
    return unique


def locate_fmu(spec: SystemSpec, component: str, fmu_dir: str | Path | None = None) -> Path:
    """The first of :func:`fmu_candidates` that exists, or :class:`FmuNotFoundError`."""
    looked = fmu_candidates(spec, component, fmu_dir)
    for path in looked:
        if path.is_file():
            return path
    source = spec.components[component].source
    if spec.is_archive and fmu_dir is None:
        where = f"not in the archive {spec.origin or spec.path}"
    else:
        build_dir = fmu_dir if fmu_dir is not None else FMU_FALLBACK_DIR
        where = (f"looked in {', '.join(str(p) for p in looked)}; build them with "
                 f"`auvcosim build-fmus --out {build_dir}`")
    raise FmuNotFoundError(f"FMU not found: {source} (component {component}; {where})")
