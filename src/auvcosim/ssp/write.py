"""Write the closed loop's SSD and SSV files (SSP 1.0).

The SSD is generated from the variable tables (:mod:`auvcosim.model.variables`) so connectors,
units and connections can never disagree with the FMUs. Step sizes are written in the Open
Simulation Platform's annotations (``osp:FixedStepAlgorithm baseStepSize``,
``osp:StepSizeHint``), which libcosim reads; our master reads the same annotations.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ..model.parameters import PAPER_COST
from ..model.variables import (
    COMPONENT_MODELS,
    DOF,
    INTERFACES,
    PLANT,
    SUPERVISOR,
    TRAJECTORY,
    Interface,
    base_unit,
)
from .system import (
    DEFAULT_BASE_STEP,
    DEFAULT_STEPS,
    DEFAULT_STOP_TIME,
    OSP_ANNOTATION,
    SYSTEM_NAME,
    Connection,
)
from .system import tag as _tag

__all__ = ["CONNECTIONS", "write_ssv", "write_ssd", "write_system_folder"]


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
    for conn in CONNECTIONS:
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


