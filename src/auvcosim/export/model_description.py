"""Complete the model description that pythonfmu 0.7 writes, from the variable tables.

pythonfmu leaves out units and ``ModelStructure/InitialUnknowns``, writes start values with 16
digits (they do not round-trip), a random guid and the build time. :func:`complete` adds units
and ``UnitDefinitions`` (SI base-unit exponents) from :mod:`auvcosim.model.variables`, exact
start values (``repr``), ``Outputs`` with their direct dependencies on inputs (none for the plant
and the trajectory; see :func:`output_dependencies` for the supervisor) and ``InitialUnknowns``
(every output, on the same inputs and on the parameters); it names the auvcosim version that
built the FMU in ``generationTool``, drops ``generationDateAndTime`` and sets the guid from the
content (:func:`content_guid`), so the same sources give the same model description.
"""

from __future__ import annotations

import hashlib
import uuid
import xml.etree.ElementTree as ET

from ..errors import BuildError
from ..model.variables import Interface
from ..model.variables import base_unit as variables_base_unit

__all__ = ["output_dependencies", "base_unit", "content_guid", "complete"]

#: Namespace of the content-derived guids (a uuid5 of the FMU's content hash).
GUID_NAMESPACE = uuid.UUID("8f6e1c52-5d1f-4a3e-9a53-0c2b7d4e6a10")


def content_guid(*parts: bytes) -> str:
    """A guid derived from the bytes an FMU is made of: the same content, the same guid."""
    digest = hashlib.sha256()
    for p in parts:
        digest.update(len(p).to_bytes(8, "little"))
        digest.update(p)
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, digest.hexdigest())) + "}"


def output_dependencies(itf: Interface) -> dict[str, tuple[str, ...]]:
    """For each output, the inputs it depends on at the same instant (direct feedthrough), as
    declared in :mod:`auvcosim.model.variables` (:meth:`Interface.output_dependencies`).

    The plant's and the trajectory's outputs depend on no input (the plant's acceleration is that
    of the end of the last step); the supervisor's on every measured input (its pending update:
    costs, switching) and its force ``T<dof>`` in addition on that DOF's reference.
    """
    try:
        return itf.output_dependencies()
    except ValueError as exc:
        raise BuildError(str(exc)) from None


def base_unit(unit: str) -> dict[str, int]:
    """:func:`auvcosim.model.variables.base_unit`, raising :class:`BuildError`."""
    try:
        return variables_base_unit(unit)
    except ValueError as exc:
        raise BuildError(str(exc)) from None


def complete(xml: bytes, itf: Interface, label: str = "", guid: str | None = None,
             tool: str = "") -> bytes:
    """Add units, ``UnitDefinitions`` and a complete ``ModelStructure`` to pythonfmu's output;
    set ``guid`` and ``generationTool`` (``tool``) and drop ``generationDateAndTime``.

    Checks first that the variables are those of ``itf`` (names, order, causality, type); a
    mismatch raises :class:`BuildError` mentioning ``label`` (the script).
    """
    root = ET.fromstring(xml)
    if guid is not None:
        root.set("guid", guid)
    if tool:
        root.set("generationTool", tool)
    root.attrib.pop("generationDateAndTime", None)
    where = label or itf.model
    svs = root.findall("./ModelVariables/ScalarVariable")
    names = [sv.get("name") for sv in svs]
    if names != [v.name for v in itf.variables]:
        raise BuildError(f"{where}: the FMU's variables {names} are not those of "
                         f"variables.py {[v.name for v in itf.variables]}")
    index = {}
    units = []
    for i, (sv, v) in enumerate(zip(svs, itf.variables, strict=True), start=1):
        typ = sv[0]
        if sv.get("causality") != v.causality or typ.tag != v.type:
            raise BuildError(f"{where}: variable {v.name} is a {sv.get('causality')} "
                             f"{typ.tag}, variables.py says {v.causality} {v.type}")
        index[v.name] = i
        if v.causality != "output":  # pythonfmu writes %.16g, which does not round-trip
            typ.set("start", repr(float(v.start)) if isinstance(v.start, (int, float))
                    and v.type == "Real" else str(v.start))
        if v.unit:
            typ.set("unit", v.unit)
            if v.unit not in units:
                units.append(v.unit)

    if units:
        defs = ET.Element("UnitDefinitions")
        for unit in units:
            ET.SubElement(ET.SubElement(defs, "Unit", name=unit), "BaseUnit",
                          {k: str(e) for k, e in base_unit(unit).items()})
        cosim = root.find("CoSimulation")
        assert cosim is not None, "pythonfmu writes a CoSimulation element"
        root.insert(list(root).index(cosim) + 1, defs)

    structure = root.find("ModelStructure")
    assert structure is not None, "pythonfmu writes a ModelStructure element"
    structure.clear()
    deps = output_dependencies(itf)
    parameters = [index[v.name] for v in itf.parameters]
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for name in itf.output_names:  # Unknowns in the order of ModelVariables
        on = sorted(index[n] for n in deps[name])
        ET.SubElement(outputs, "Unknown", index=str(index[name]),
                      dependencies=" ".join(map(str, on)))
        ET.SubElement(initial, "Unknown", index=str(index[name]),
                      dependencies=" ".join(map(str, sorted(on + parameters))))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


