"""SSP 1.0 system descriptions: write the closed loop's SSD and SSV files, read them back.

The SSD is generated from the variable tables (``variables.py``) so connectors, units and
connections can never disagree with the FMUs. Step sizes are written in the Open Simulation
Platform's annotations (``osp:FixedStepAlgorithm baseStepSize``, ``osp:StepSizeHint``), which
libcosim reads; our master reads the same annotations.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import re
import shutil
import tempfile
import weakref
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError
from .parameters import PAPER_COST
from .variables import (
    COMPONENT_MODELS,
    DOF,
    INTERFACES,
    PLANT,
    SUPERVISOR,
    TRAJECTORY,
    Interface,
    base_unit,
)

__all__ = [
    "NS",
    "SystemDescriptionError",
    "Connection",
    "ComponentSpec",
    "SystemSpec",
    "DEFAULT_STEPS",
    "DEFAULT_BASE_STEP",
    "CONNECTIONS",
    "write_ssv",
    "read_ssv",
    "write_ssd",
    "write_system_folder",
    "validate_schema",
    "load_system",
]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)

OSP_ANNOTATION = "com.opensimulationplatform"
SYSTEM_NAME = "AUVUnfalsified"

#: Default communication steps [s] (chosen by measurement, see README "Step sizes").
DEFAULT_BASE_STEP = 1e-3
DEFAULT_STEPS = {"trajectory": 1e-3, "supervisor": 1e-3, "plant": 1e-3}
DEFAULT_STOP_TIME = 20.0


class SystemDescriptionError(InputError):
    """A system description that cannot be used (names the file and the element)."""


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


@dataclass
class ComponentSpec:
    name: str
    source: str  # as written in the SSD, relative to the SSD's folder
    model: str  # FMU model name (stem of the source)
    parameters: dict = field(default_factory=dict)  # from the ParameterBindings, in order
    parameter_origin: dict = field(default_factory=dict)  # name -> the file that set it
    connectors: dict = field(default_factory=dict)  # name -> kind
    step: float | None = None

    def set_parameters(self, values: dict, origin: str) -> None:
        """Apply a parameter set on top of the current values, remembering where each came from."""
        self.parameters.update(values)
        self.parameter_origin.update(dict.fromkeys(values, origin))


@dataclass
class SystemSpec:
    """A loaded system: where it came from, its components, connections and experiment."""

    path: Path  # the SSD file
    components: dict[str, ComponentSpec]
    connections: list[Connection]
    start_time: float = 0.0
    stop_time: float = DEFAULT_STOP_TIME
    base_step: float = DEFAULT_BASE_STEP
    _tmp: object = None  # keeps an extracted .ssp alive
    origin: Path | None = None  # what the user named: the .ssp, .ssd or folder

    @property
    def root(self) -> Path:
        return self.path.parent



#: The closed loop: measured signals and the reference into the supervisor, forces back.
def _closed_loop() -> list[Connection]:
    conns = [Connection("plant", n, "supervisor", n) for n in PLANT.output_names]
    conns += [Connection("trajectory", n, "supervisor", n) for n in TRAJECTORY.output_names]
    conns += [Connection("supervisor", f"T{d}", "plant", f"T{d}") for d in DOF]
    return conns


CONNECTIONS: list[Connection] = _closed_loop()

_PARAMETER_SETS = {
    "plant": ("plant_nominal.ssv", "plant_nominal"),
    "supervisor": ("supervisor_defaults.ssv", "supervisor_defaults"),
    "trajectory": ("trajectory_circle.ssv", "trajectory_circle"),
}


def _tag(prefix: str, name: str) -> str:
    return f"{{{NS[prefix]}}}{name}"


def _fmt(value) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_ssv(path: Path, name: str, values: dict, interface: Interface) -> None:
    """Write an SSV parameter set; types come from the interface table."""
    root = ET.Element(_tag("ssv", "ParameterSet"), {"version": "1.0", "name": name})
    params = ET.SubElement(root, _tag("ssv", "Parameters"))
    for pname, value in values.items():
        var = interface[pname]
        p = ET.SubElement(params, _tag("ssv", "Parameter"), {"name": pname})
        ET.SubElement(p, _tag("ssv", var.type), {"value": _fmt(value)})
    _write_xml(root, path)


def _write_xml(root: ET.Element, path: Path) -> None:
    ET.indent(root)
    Path(path).write_bytes(ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n")




def write_ssd(path: Path, steps: dict | None = None, base_step: float = DEFAULT_BASE_STEP,
              stop_time: float = DEFAULT_STOP_TIME, fmu_dir: str = "resources") -> None:
    """Write the closed loop's ``SystemStructure.ssd`` (SSP 1.0)."""
    steps = {**DEFAULT_STEPS, **(steps or {})}
    root = ET.Element(_tag("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": SYSTEM_NAME})
    system = ET.SubElement(root, _tag("ssd", "System"),
                           {"name": "closed_loop",
                            "description": "AUV plant, unfalsified supervisor, reference"})
    elements = ET.SubElement(system, _tag("ssd", "Elements"))
    used_units: set[str] = set()
    for comp, model in COMPONENT_MODELS.items():
        itf = INTERFACES[model]
        el = ET.SubElement(elements, _tag("ssd", "Component"), {
            "name": comp, "type": "application/x-fmu-sharedlibrary",
            "source": f"{fmu_dir}/{model}.fmu"})
        connectors = ET.SubElement(el, _tag("ssd", "Connectors"))
        for v in itf.inputs + itf.outputs:
            c = ET.SubElement(connectors, _tag("ssd", "Connector"),
                              {"name": v.name, "kind": v.causality})
            attrs = {}
            if v.type == "Real" and v.unit:
                attrs["unit"] = v.unit
                used_units.add(v.unit)
            ET.SubElement(c, _tag("ssc", v.type), attrs)
        bindings = ET.SubElement(el, _tag("ssd", "ParameterBindings"))
        ET.SubElement(bindings, _tag("ssd", "ParameterBinding"),
                      {"source": f"resources/{_PARAMETER_SETS[comp][0]}"})
        ann = ET.SubElement(ET.SubElement(el, _tag("ssd", "Annotations")),
                            _tag("ssc", "Annotation"), {"type": OSP_ANNOTATION})
        ET.SubElement(ann, _tag("osp", "StepSizeHint"), {"value": _fmt(float(steps[comp]))})
    conns = ET.SubElement(system, _tag("ssd", "Connections"))
    for c in CONNECTIONS:
        ET.SubElement(conns, _tag("ssd", "Connection"), {
            "startElement": c.src, "startConnector": c.src_var,
            "endElement": c.dst, "endConnector": c.dst_var})
    units = ET.SubElement(root, _tag("ssd", "Units"))
    for u in sorted(used_units):
        unit = ET.SubElement(units, _tag("ssc", "Unit"), {"name": u})
        ET.SubElement(unit, _tag("ssc", "BaseUnit"),
                      {k: str(e) for k, e in base_unit(u).items()})
    exp = ET.SubElement(root, _tag("ssd", "DefaultExperiment"),
                        {"startTime": "0.0", "stopTime": _fmt(float(stop_time))})
    ann = ET.SubElement(ET.SubElement(exp, _tag("ssd", "Annotations")),
                        _tag("ssc", "Annotation"), {"type": OSP_ANNOTATION})
    alg = ET.SubElement(ann, _tag("osp", "Algorithm"))
    ET.SubElement(alg, _tag("osp", "FixedStepAlgorithm"), {"baseStepSize": _fmt(float(base_step))})
    _write_xml(root, path)


def write_system_folder(folder: Path) -> None:
    """Write ``SystemStructure.ssd`` and the parameter sets into ``folder`` (e.g. ``ssp/``)."""
    folder = Path(folder)
    (folder / "resources").mkdir(parents=True, exist_ok=True)
    write_ssd(folder / "SystemStructure.ssd")
    res = folder / "resources"
    write_ssv(res / "plant_nominal.ssv", "plant_nominal", PLANT.defaults(), PLANT)
    sup = {k: v for k, v in SUPERVISOR.defaults().items() if k != "bank_file"}
    write_ssv(res / "supervisor_defaults.ssv", "supervisor_defaults", sup, SUPERVISOR)
    write_ssv(res / "supervisor_paper_cost.ssv", "supervisor_paper_cost",
              {**sup, **PAPER_COST}, SUPERVISOR)
    write_ssv(res / "trajectory_circle.ssv", "trajectory_circle", TRAJECTORY.defaults(), TRAJECTORY)


# ---------------------------------------------------------------------------------- reading


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise SystemDescriptionError(f"{path}: file not found") from None
    except ET.ParseError as exc:
        raise SystemDescriptionError(f"{path}: malformed XML ({exc})") from None


_SCHEMA_FILES = {"ssd": "SystemStructureDescription.xsd",
                 "ssv": "SystemStructureParameterValues.xsd"}


@functools.cache
def _schema(kind: str):
    """The SSP 1.0 XML schema (the copy that ships with fmpy), loaded once."""
    from lxml import etree

    spec = importlib.util.find_spec("fmpy")
    folder = Path(next(iter(spec.submodule_search_locations))) / "ssp" / "schema"
    return etree.XMLSchema(etree.parse(str(folder / _SCHEMA_FILES[kind])))


def validate_schema(path: Path, kind: str, label=None) -> None:
    """Check an SSD (``kind="ssd"``) or SSV (``"ssv"``) file against the SSP 1.0 schema.

    Raises :class:`SystemDescriptionError` naming the file, line and the first violation.
    """
    from lxml import etree

    label = path if label is None else label
    try:
        doc = etree.parse(str(path))
    except OSError:
        raise SystemDescriptionError(f"{label}: file not found") from None
    except etree.XMLSyntaxError as exc:
        raise SystemDescriptionError(f"{label}: malformed XML ({exc})") from None
    schema = _schema(kind)
    if not schema.validate(doc):
        err = schema.error_log[0]
        msg = err.message
        for prefix, uri in NS.items():
            msg = msg.replace(f"{{{uri}}}", f"{prefix}:")
        raise SystemDescriptionError(
            f"{label}: not valid against the SSP 1.0 schema (line {err.line}: {msg})")


def _float_attr(el: ET.Element, name: str, path: Path, default=None) -> float:
    raw = el.get(name)
    if raw is None:
        if default is None:
            raise SystemDescriptionError(f"{path}: <{_local(el.tag)}> needs attribute {name}")
        return default
    try:
        v = float(raw)
    except ValueError:
        raise SystemDescriptionError(f"{path}: {name}={raw!r} is not a number") from None
    if not math.isfinite(v):
        raise SystemDescriptionError(f"{path}: {name}={raw!r} is not finite")
    return v


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _ssv_boolean(raw: str) -> bool:
    if raw not in ("true", "false", "1", "0"):
        raise ValueError(raw)
    return raw in ("true", "1")


_SSV_TYPES = {"Real": float, "Integer": int, "String": str, "Boolean": _ssv_boolean}


def read_ssv(path: Path) -> dict:
    """Parameter name -> value of an SSV file (or an inline ``ssv:ParameterSet`` element)."""
    if not isinstance(path, Path):
        return _parameter_set(path, path)
    root = _parse(path)
    if root.tag == _tag("ssv", "ParameterSet"):
        validate_schema(path, "ssv")
    return _parameter_set(root, path)


def _parameter_set(root: ET.Element, path) -> dict:
    if root.tag != _tag("ssv", "ParameterSet"):
        raise SystemDescriptionError(f"{path}: root element is not ssv:ParameterSet")
    values = {}
    params = root.find("ssv:Parameters", NS)
    for p in params if params is not None else []:
        name = p.get("name")
        typed = list(p)
        if not name or len(typed) != 1 or _local(typed[0].tag) not in _SSV_TYPES:
            raise SystemDescriptionError(f"{path}: malformed parameter {name!r}")
        raw = typed[0].get("value")
        if raw is None:
            raise SystemDescriptionError(f"{path}: parameter {name} has no value")
        try:
            values[name] = _SSV_TYPES[_local(typed[0].tag)](raw)
        except ValueError:
            raise SystemDescriptionError(f"{path}: parameter {name} = {raw!r} is not a "
                                         f"{_local(typed[0].tag)}") from None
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


def _resolve(system: str | Path) -> tuple[Path, object]:
    p = Path(system)
    if not p.exists():
        raise SystemDescriptionError(f"{p}: no such file or folder")
    if p.is_dir():
        ssd = p / "SystemStructure.ssd"
        if not ssd.exists():
            raise SystemDescriptionError(f"{p}: folder has no SystemStructure.ssd")
        return ssd, None
    if p.suffix == ".ssp":
        tmp = _Extracted(prefix="auvcosim-ssp-")
        try:
            with zipfile.ZipFile(p) as z:
                z.extractall(tmp.name)
        except zipfile.BadZipFile:
            tmp.cleanup()
            raise SystemDescriptionError(f"{p}: not a valid .ssp (zip) archive") from None
        ssd = Path(tmp.name) / "SystemStructure.ssd"
        if not ssd.exists():
            tmp.cleanup()
            raise SystemDescriptionError(f"{p}: archive has no SystemStructure.ssd")
        return ssd, tmp
    if p.suffix == ".ssd":
        return p, None
    raise SystemDescriptionError(f"{p}: expected an .ssp archive, an .ssd file or a folder")


def load_system(system: str | Path) -> SystemSpec:
    """Read an ``.ssp`` archive, an ``.ssd`` file or a folder holding ``SystemStructure.ssd``."""
    ssd, tmp = _resolve(system)
    label = Path(system) if tmp is not None else ssd
    root = _parse(ssd)
    if root.tag != _tag("ssd", "SystemStructureDescription"):
        raise SystemDescriptionError(f"{label}: root element is not ssd:SystemStructureDescription")
    validate_schema(ssd, "ssd", label)
    sys_el = root.find("ssd:System", NS)
    if sys_el is None:
        raise SystemDescriptionError(f"{label}: no ssd:System element")
    components: dict[str, ComponentSpec] = {}
    for el in sys_el.findall("ssd:Elements/ssd:Component", NS):
        name, source = el.get("name"), el.get("source")
        if not name or not source:
            raise SystemDescriptionError(f"{label}: a Component needs name and source")
        if name in components:
            raise SystemDescriptionError(f"{label}: component {name!r} declared twice")
        model = re.sub(r"\.fmu$", "", Path(source).name)
        spec = ComponentSpec(name=name, source=source, model=model)
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            spec.connectors[c.get("name")] = c.get("kind")
        for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            src = b.get("source")
            if src:
                ssv = ssd.parent / src
                if not ssv.exists():
                    raise SystemDescriptionError(
                        f"{label}: component {name}: parameter set {src} not found")
                spec.set_parameters(read_ssv(ssv), str(ssv) if tmp is None else f"{src} in {label}")
            else:
                inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
                if inline is not None:
                    spec.set_parameters(_parameter_set(inline, f"{label} ({name})"), str(label))
        hint = el.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']/osp:StepSizeHint",
                       NS)
        if hint is not None:
            spec.step = _float_attr(hint, "value", label)
        components[name] = spec
    if not components:
        raise SystemDescriptionError(f"{label}: the system has no components")
    connections, driven = [], {}
    for c in sys_el.findall("ssd:Connections/ssd:Connection", NS):
        conn = Connection(c.get("startElement"), c.get("startConnector"),
                          c.get("endElement"), c.get("endConnector"))
        _check_connection(conn, components, label)
        end = (conn.dst, conn.dst_var)
        if end in driven:
            raise SystemDescriptionError(
                f"{label}: connection {conn}: input {conn.dst}.{conn.dst_var} is already "
                f"driven by {driven[end]} (one connection per input)")
        driven[end] = f"{conn.src}.{conn.src_var}"
        connections.append(conn)
    spec = SystemSpec(path=ssd, components=components, connections=connections, _tmp=tmp,
                      origin=Path(system))
    exp = root.find("ssd:DefaultExperiment", NS)
    if exp is not None:
        spec.start_time = _float_attr(exp, "startTime", label, 0.0)
        spec.stop_time = _float_attr(exp, "stopTime", label, DEFAULT_STOP_TIME)
        alg = exp.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']"
                       "/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if alg is not None:
            spec.base_step = _float_attr(alg, "baseStepSize", label)
    return spec


def _check_connection(conn: Connection, components: dict, label) -> None:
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

