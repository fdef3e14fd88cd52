"""Write the closed loop's SSD and SSV files (SSP 1.0).

The SSDs are generated from the variable tables (:mod:`auvcosim.model.variables`) and the
variants (:mod:`auvcosim.scenarios.catalogue`), so connectors, units and connections can never
disagree with the FMUs. Step sizes are written in the Open
Simulation Platform's annotations (``osp:FixedStepAlgorithm baseStepSize``,
``osp:StepSizeHint``), which libcosim reads; our master reads the same annotations.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ..model.variables import INTERFACES, Interface, base_unit
from ..scenarios.catalogue import NOMINAL_VARIANT, PARAMETER_SETS, VARIANTS, Variant, available
from .system import (
    DEFAULT_BASE_STEP,
    DEFAULT_STEPS,
    DEFAULT_STOP_TIME,
    OSP_ANNOTATION,
    Connection,
)
from .system import tag as _tag

__all__ = ["CONNECTIONS", "write_ssv", "write_ssd", "write_system_folder"]


#: The nominal closed loop: measured signals and the reference into the supervisor, forces back.
CONNECTIONS: list[Connection] = list(VARIANTS[NOMINAL_VARIANT].connections)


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
              stop_time: float = DEFAULT_STOP_TIME, fmu_dir: str = "resources",
              variant: str | Variant = NOMINAL_VARIANT) -> None:
    """Write the SSD of a variant of the closed loop (SSP 1.0; default: the nominal
    ``SystemStructure.ssd``), named or given as a :class:`~auvcosim.scenarios.catalogue.Variant`.
    ``steps`` maps component names to communication steps."""
    var = VARIANTS[variant] if isinstance(variant, str) else variant
    steps = {**{c: DEFAULT_BASE_STEP for c, _, _ in var.components}, **DEFAULT_STEPS,
             **(steps or {})}
    root = ET.Element(_tag("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": var.ssd_name})
    system = ET.SubElement(root, _tag("ssd", "System"),
                           {"name": "closed_loop", "description": var.description})
    elements = ET.SubElement(system, _tag("ssd", "Elements"))
    used_units: set[str] = set()
    for comp, model, ssv in var.components:
        _component(elements, comp, INTERFACES[model], ssv, float(steps[comp]), fmu_dir,
                   used_units)
    conns = ET.SubElement(system, _tag("ssd", "Connections"))
    for conn in var.connections:
        ET.SubElement(conns, _tag("ssd", "Connection"), {
            "startElement": conn.src, "startConnector": conn.src_var,
            "endElement": conn.dst, "endConnector": conn.dst_var})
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


def _component(elements: ET.Element, comp: str, itf: Interface, ssv: str, step: float,
               fmu_dir: str, used_units: set[str]) -> None:
    """One ``ssd:Component``: connectors with units, its parameter set, its step hint."""
    el = ET.SubElement(elements, _tag("ssd", "Component"), {
        "name": comp, "type": "application/x-fmu-sharedlibrary",
        "source": f"{fmu_dir}/{itf.model}.fmu"})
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
    ET.SubElement(bindings, _tag("ssd", "ParameterBinding"), {"source": f"resources/{ssv}"})
    ann = ET.SubElement(ET.SubElement(el, _tag("ssd", "Annotations")),
                        _tag("ssc", "Annotation"), {"type": OSP_ANNOTATION})
    ET.SubElement(ann, _tag("osp", "StepSizeHint"), {"value": _fmt(step)})


def write_system_folder(folder: Path) -> None:
    """Write every available variant's SSD (``SystemStructure.ssd`` and ``<variant>.ssd``) and
    the parameter sets they bind (plus the alternative ``supervisor_paper_cost.ssv``) into
    ``folder`` (e.g. ``ssp/``)."""
    folder = Path(folder)
    res = folder / "resources"
    res.mkdir(parents=True, exist_ok=True)
    for name, var in available().items():
        write_ssd(folder / var.file, variant=name)
    for file, pset in PARAMETER_SETS.items():
        if not pset.missing:
            write_ssv(res / file, pset.name, pset.values, pset.interface)
