"""Build the C FMUs (the kind any FMI host can run) from ``fmu_src/c/``.

Every C FMU is the shared FMI 2.0 layer ``fmi2.c`` + the model's own files (:data:`C_SOURCES`)
+ the headers ``fmu.h``, ``random.h``, the FMI 2.0 headers of the installed fmpy (its
``c-code`` folder) and a ``variables.h`` generated here from
:data:`auvcosim.model.variables.INTERFACES` (value references, types, causalities, start
values; there is no hand-written second variable table). The model description is generated
from the same table (units, ``ModelStructure`` and the content guid through
:mod:`auvcosim.export.model_description`).

Each FMU is a *source FMU* (``sources/`` and ``<SourceFiles>``) with binaries for
``linux64`` (``.so``), ``win64`` (``.dll``) and ``darwin64`` (``.dylib``), all compiled with the
zig toolchain of the ``ziglang`` package (``python -m ziglang cc``) for an explicit target, with
``-O2 -ffp-contract=off`` (IEEE evaluation, no FMA contraction: bit-identical with the numpy
cores). ``sanitize=True`` builds ``linux64`` only, with gcc and
``-fsanitize=address,undefined`` (for the memory-safety tests).

The plant and the trajectory are Co-Simulation *and* Model Exchange FMUs. Builds are
reproducible: the same sources give byte-identical ``.fmu`` files.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from ..errors import BuildError
from ..files import write_zip
from ..model import __version__
from ..model.plant import MAX_SUBSTEPS
from ..model.variables import DOF, INTERFACES, Interface
from ..packaged import c_sources, require
from .model_description import complete, content_guid

__all__ = ["C_SOURCES", "COMMON_SOURCES", "ME_MODELS", "PLATFORMS",
           "state_names", "variables_h", "model_description", "build_c_fmu", "build_c_fmus",
           "compile_binary", "fmi2_header_dir"]

#: Model -> its own C files (besides the layer).
C_SOURCES: dict[str, tuple[str, ...]] = {
    "AuvPlant": ("plant.c",),
    "ReferenceTrajectory": ("trajectory.c",),
    "UnfalsifiedSupervisor": ("supervisor.c", "random.c"),
    "Environment": ("environment.c", "random.c"),
    "Sensor": ("sensor.c", "random.c"),
    "AdaptiveController": ("adaptive.c",),
}
#: What every C FMU gets besides its model files.
COMMON_SOURCES: tuple[str, ...] = ("fmi2.c", "fmu.h", "random.h")
#: The FMI 2.0 headers, copied from fmpy's ``c-code`` folder.
FMI2_HEADERS: tuple[str, ...] = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: Models that are Model Exchange FMUs too.
ME_MODELS: frozenset[str] = frozenset({"AuvPlant", "ReferenceTrajectory"})

#: FMI 2.0 platform -> (zig target, binary suffix).
PLATFORMS: dict[str, tuple[str, str]] = {
    "linux64": ("x86_64-linux-gnu", ".so"),
    "win64": ("x86_64-windows-gnu", ".dll"),
    "darwin64": ("x86_64-macos", ".dylib"),
}
FLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-ffp-contract=off", "-fvisibility=hidden",
                          "-Wall", "-Wextra", "-shared")
SANITIZE_FLAGS: tuple[str, ...] = ("-fsanitize=address,undefined", "-fno-omit-frame-pointer",
                                   "-g")

_PLACEHOLDER_GUID = "{00000000-0000-0000-0000-000000000000}"
_CAUSALITY = {"input": "VAR_INPUT", "output": "VAR_OUTPUT", "parameter": "VAR_PARAMETER"}
_TYPE = {"Real": "VAR_REAL", "Integer": "VAR_INTEGER", "String": "VAR_STRING"}

#: The fmi2* functions an FMU of each interface type exports (the layer exports all of them).
COMMON_FUNCTIONS: tuple[str, ...] = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative")
CS_FUNCTIONS: tuple[str, ...] = (
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
    "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus")
ME_FUNCTIONS: tuple[str, ...] = (
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates",
    "fmi2GetDerivatives", "fmi2GetEventIndicators", "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates")


def state_names(model: str) -> tuple[str, ...]:
    """The continuous states of ``model`` in Model Exchange, in their order: the plant's
    ``x y z psi x_dot y_dot z_dot psi_dot`` (eta, then eta_d); none for the others."""
    if model == "AuvPlant":
        return tuple(DOF) + tuple(f"{d}_dot" for d in DOF)
    return ()


def fmi2_header_dir() -> Path:
    """fmpy's ``c-code`` folder (the FMI 2.0 headers)."""
    import fmpy

    folder = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI2_HEADERS if not (folder / h).is_file()]
    if missing:
        raise BuildError(f"{folder}: fmpy's FMI 2.0 headers {', '.join(missing)} are missing")
    return folder


def _c_string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{out}"'


def _c_real(x: float) -> str:
    r = repr(float(x))  # shortest round-trip form, exact
    if r in ("inf", "-inf", "nan"):
        raise BuildError(f"start value {r} is not finite")
    return r


def variables_h(itf: Interface, guid: str) -> str:
    """The text of ``variables.h`` for ``itf`` (see ``fmu_src/c/fmu.h``)."""
    model = itf.model
    states = state_names(model)
    lines = [
        f"/* Generated by auvcosim {__version__} (auvcosim.export.c) from "
        "auvcosim/model/variables.py: do not edit. */",
        "#ifndef AUVCOSIM_VARIABLES_H",
        "#define AUVCOSIM_VARIABLES_H",
        "",
        f"#define MODEL_IDENTIFIER {model}",
        f"#define MODEL_IDENTIFIER_STRING {_c_string(model)}",
        f"#define MODEL_GUID {_c_string(guid)}",
        f"#define N_VARS {len(itf.variables)}",
        f"#define N_STATES {len(states)}",
        "#define N_EVENT_INDICATORS 0",
        f"#define FEEDTHROUGH {1 if itf.feedthrough else 0}",
    ]
    if model in ME_MODELS:
        lines.append("#define MODEL_EXCHANGE 1")
    if model == "AuvPlant":
        lines.append(f"#define MAX_SUBSTEPS {MAX_SUBSTEPS}  /* auvcosim.model.plant */")
    if states:
        lines.append("/* continuous states (Model Exchange), in this order: "
                     + " ".join(states) + " */")
        lines.append("#define STATE_VRS {" + ", ".join(f"VR_{s}" for s in states) + "}")
    lines.append("")
    for vr, v in enumerate(itf.variables):
        lines.append(f"#define VR_{v.name} {vr}")
    lines += ["", '#include "fmu.h"', "",
              "static const VarInfo MODEL_VARS[N_VARS] = {"]
    for v in itf.variables:
        real, integer, string = "0.0", "0", "NULL"
        if v.type == "Real" and v.start is not None:
            real = _c_real(float(v.start))
        elif v.type == "Integer" and v.start is not None:
            integer = str(int(v.start))
        elif v.type == "String":
            string = _c_string(str(v.start or ""))
        lines.append(f"    {{{_c_string(v.name)}, {_TYPE[v.type]}, {_CAUSALITY[v.causality]}, "
                     f"{real}, {integer}, {string}}},")
    lines += ["};", "", "#endif", ""]
    return "\n".join(lines)


def _skeleton(itf: Interface, guid: str) -> bytes:
    """The model description before :func:`complete` adds units and ``ModelStructure``."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": itf.model, "guid": guid,
        "description": itf.description, "author": "auvcosim", "version": __version__,
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": itf.model, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true"})
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", name="logAll", description="every message")
    ET.SubElement(cats, "Category", name="logError",
                  description="messages with status fmi2Warning, fmi2Discard, fmi2Error or "
                              "fmi2Fatal")
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(itf.variables):
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.causality == "output":
            attrs["initial"] = "calculated"
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        typ = ET.SubElement(sv, v.type)
        if v.causality != "output":
            typ.set("start", str(v.start if v.start is not None else ""))
    ET.SubElement(root, "ModelStructure")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _me_dependencies(itf: Interface) -> dict[str, tuple[str, ...]]:
    """Output -> the knowns (inputs and states) it depends on in Model Exchange: the plant's
    eta and eta_d are states; eta_dd of a DOF depends on its velocity and on T, TE, vc of that
    DOF, and T*_applied on T*; the trajectory depends on time only."""
    if itf.model != "AuvPlant":
        return {n: () for n in itf.output_names}
    deps: dict[str, tuple[str, ...]] = {}
    for d in DOF:
        current = (f"vc_{d}",) if f"vc_{d}" in itf.input_names else ()
        deps[d] = (d,)
        deps[f"{d}_dot"] = (f"{d}_dot",)
        deps[f"{d}_ddot"] = (f"{d}_dot", f"T{d}", f"TE{d}") + current
        deps[f"T{d}_applied"] = (f"T{d}",)
    return {n: deps[n] for n in itf.output_names}


def model_description(itf: Interface, sources: Sequence[str], guid: str = _PLACEHOLDER_GUID
                      ) -> bytes:
    """``modelDescription.xml`` of the C FMU of ``itf`` with the C files ``sources``."""
    tool = f"auvcosim {__version__} (C FMU, fmu_src/c)"
    xml = complete(_skeleton(itf, guid), itf, label=f"C FMU {itf.model}", guid=guid, tool=tool)
    root = ET.fromstring(xml)
    cosim = root.find("CoSimulation")
    assert cosim is not None
    me = None
    if itf.model in ME_MODELS:
        me = ET.Element("ModelExchange", {
            "modelIdentifier": itf.model, "needsExecutionTool": "false",
            "completedIntegratorStepNotNeeded": "true",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true"})
        root.insert(list(root).index(cosim), me)
    for element in (me, cosim):
        if element is None:
            continue
        files = ET.SubElement(element, "SourceFiles")
        for name in sources:
            ET.SubElement(files, "File", name=name)
    if me is not None:
        _me_structure(root, itf)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _me_structure(root: ET.Element, itf: Interface) -> None:
    """States, derivatives and the Model Exchange dependencies (see :func:`_me_dependencies`)."""
    index = {v.name: i for i, v in enumerate(itf.variables, start=1)}
    svs = root.findall("./ModelVariables/ScalarVariable")
    states = state_names(itf.model)
    for d in DOF if states else ():  # der(eta) = eta_d, der(eta_d) = eta_dd
        svs[index[f"{d}_dot"] - 1][0].set("derivative", str(index[d]))
        svs[index[f"{d}_ddot"] - 1][0].set("derivative", str(index[f"{d}_dot"]))
    deps = _me_dependencies(itf)
    parameters = [index[v.name] for v in itf.parameters]
    structure = root.find("ModelStructure")
    assert structure is not None
    structure.clear()
    # One ModelStructure serves both interfaces (FMI 2.0 has no other): the outputs' direct
    # dependencies differ (CS: on no input at a communication point; ME: eta_dd and T*_applied
    # on T, TE, vc at every instant), so Outputs leaves them undeclared ("may depend on every
    # known", true of both), and Derivatives and InitialUnknowns give them exactly.
    outputs = ET.SubElement(structure, "Outputs")
    for name in itf.output_names:
        ET.SubElement(outputs, "Unknown", index=str(index[name]))
    if states:
        derivatives = ET.SubElement(structure, "Derivatives")
        for d in DOF:
            for name in (f"{d}_dot",):
                ET.SubElement(derivatives, "Unknown", index=str(index[name]),
                              dependencies=str(index[name]))
        for d in DOF:
            name = f"{d}_ddot"
            ET.SubElement(derivatives, "Unknown", index=str(index[name]),
                          dependencies=" ".join(str(i) for i in
                                                sorted(index[n] for n in deps[name])))
    initial = ET.SubElement(structure, "InitialUnknowns")
    for name in itf.output_names:
        on = sorted(index[n] for n in deps[name] if n in itf.input_names)
        ET.SubElement(initial, "Unknown", index=str(index[name]),
                      dependencies=" ".join(map(str, sorted(on + parameters))))


def _first_error(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower():
            return ln
    return lines[0] if lines else "no message"


def compile_binary(model: str, sources_dir: Path, c_files: Sequence[str], platform: str,
                   out: Path, sanitize: bool = False) -> Path:
    """Compile ``c_files`` of ``sources_dir`` into the shared library ``out`` for ``platform``
    (zig; gcc with the sanitizers if ``sanitize``); :class:`BuildError` with the compiler's
    first error line, naming ``model``."""
    if platform not in PLATFORMS:
        raise BuildError(f"{model}: unknown platform {platform!r} (known: "
                         f"{', '.join(PLATFORMS)})")
    target, _ = PLATFORMS[platform]
    # paths relative to the folder of sources_dir (the cwd), and the binary written there
    # under its own name (a dylib records it): no build path ends up in the binary
    work = out.parent
    files = [str((Path(sources_dir) / f).relative_to(work)) for f in c_files]
    if sanitize:
        if platform != "linux64":
            raise BuildError(f"{model}: sanitize builds are for linux64 only, not {platform}")
        cmd = ["gcc", *FLAGS, *SANITIZE_FLAGS, "-fPIC"]
    else:
        cmd = [sys.executable, "-m", "ziglang", "cc", "-target", target, *FLAGS, "-g0", "-s"]
        if platform != "win64":
            cmd.append("-fPIC")
    include = str(Path(sources_dir).relative_to(work))
    cmd += [f"-I{include}", *files, "-o", out.name, "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=work, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"{model}: cannot run the compiler {cmd[0]} ({exc})") from None
    if proc.returncode != 0 or not out.is_file():
        raise BuildError(f"{model} ({platform}): {_first_error(proc.stderr or proc.stdout)}")
    warnings = [ln for ln in proc.stderr.splitlines() if "warning:" in ln]
    if warnings:
        raise BuildError(f"{model} ({platform}): compiler warning: {warnings[0].strip()}")
    return out


def build_c_fmu(model: str, out_dir: Path, platforms: Sequence[str] = tuple(PLATFORMS),
                sanitize: bool = False, source_dir: Path | None = None) -> Path:
    """Build the C FMU of ``model`` into ``out_dir/<model>.fmu`` (see the module docstring)
    from ``source_dir`` (default: the packaged ``fmu_src/c``)."""
    itf = INTERFACES.get(model)
    if itf is None or model not in C_SOURCES:
        raise BuildError(f"{model}: not one of the models {', '.join(C_SOURCES)}")
    source_dir = c_sources() if source_dir is None else Path(source_dir)
    names = COMMON_SOURCES + C_SOURCES[model]
    missing = [n for n in names if not (source_dir / n).is_file()]
    if missing:
        raise BuildError(f"{model}: {', '.join(str(source_dir / n) for n in missing)}: "
                         "no such file")
    c_files = tuple(dict.fromkeys(n for n in ("fmi2.c",) + C_SOURCES[model]))
    sources: dict[str, bytes] = {n: (source_dir / n).read_bytes() for n in names}
    headers = fmi2_header_dir()
    for h in FMI2_HEADERS:
        sources[h] = (headers / h).read_bytes()
    # the guid: a hash of everything the FMU is made of (with a placeholder for itself)
    md = model_description(itf, c_files)
    sources["variables.h"] = variables_h(itf, _PLACEHOLDER_GUID).encode()
    guid = content_guid(md, *(sources[k] for k in sorted(sources)),
                        ",".join(platforms).encode(), b"sanitize" if sanitize else b"")
    md = md.replace(_PLACEHOLDER_GUID.encode(), guid.encode())
    sources["variables.h"] = variables_h(itf, guid).encode()

    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BuildError(f"{out_dir}: cannot create the output folder ({exc.strerror})") from None
    members: dict[str, bytes | Path] = {"modelDescription.xml": md}
    with tempfile.TemporaryDirectory(prefix=f"auvcosim_c_{model}_") as tmp_name:
        # a fixed path inside the temporary folder: nothing of it ends up in the binaries
        src = Path(tmp_name) / "sources"
        src.mkdir()
        for name, data in sources.items():
            (src / name).write_bytes(data)
            members[f"sources/{name}"] = data
        for platform in ("linux64",) if sanitize else platforms:
            _, suffix = PLATFORMS[platform]
            binary = Path(tmp_name) / f"{model}{suffix}"
            compile_binary(model, src, c_files, platform, binary, sanitize=sanitize)
            members[f"binaries/{platform}/{model}{suffix}"] = binary.read_bytes()
            binary.unlink()
    target = out_dir / f"{model}.fmu"
    try:
        return write_zip(target, members)
    except OSError as exc:
        raise BuildError(f"{target}: cannot write ({exc.strerror})") from None


def build_c_fmus(out_dir: Path, models: Sequence[str] = tuple(C_SOURCES),
                 platforms: Sequence[str] = tuple(PLATFORMS), sanitize: bool = False,
                 source_dir: Path | None = None) -> dict[str, Path]:
    """Build the C FMUs of ``models`` from ``source_dir`` (default: the packaged
    ``fmu_src/c``); returns model name -> FMU path. Needs the ``c`` extra (zig), or gcc for
    ``sanitize``."""
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        raise BuildError(f"unknown platform {unknown[0]!r} (known: {', '.join(PLATFORMS)})")
    if sanitize and shutil.which("gcc") is None:
        raise BuildError("sanitize builds need gcc on PATH")
    if not sanitize:
        require("c", "building the C FMUs")
    return {m: build_c_fmu(m, out_dir, platforms, sanitize, source_dir) for m in models}
