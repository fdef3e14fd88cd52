"""Build the three FMUs from ``fmu_src/`` with pythonfmu and complete their model descriptions.

``python build_fmus.py [--out build/fmus]`` calls :func:`main`. For each model of
:data:`MODELS` the build

1. stages the auvcosim cores (the modules ``fmu_adapter``, ``plant``, ``supervisor`` and
   ``trajectory`` import, found by reading their imports) as a package ``auvcosim`` whose
   ``__init__`` imports them all at once; they go into the FMU's ``resources/`` next to the
   script, so a host needs only Python and numpy (pythonfmu embeds its own Python files too);
2. runs pythonfmu's builder on ``fmu_src/<Model>.py`` with the capability flags the wrapper
   honours (variable communication step, get/set and serialise FMU state);
3. completes ``modelDescription.xml``, which pythonfmu 0.7 leaves without units and without
   ``ModelStructure/InitialUnknowns``: units and ``UnitDefinitions`` (with SI base-unit exponents)
   from ``variables.py``, start values that round-trip exactly (``repr``, where pythonfmu
   writes 16 digits), ``Outputs`` with their direct dependencies on inputs (none for the plant
   and the trajectory; the supervisor's outputs on the measurements, its force also on its own
   DOF's reference, see :func:`output_dependencies`), and ``InitialUnknowns`` (every output, on
   the same inputs and on the parameters);
4. writes ``<out>/<Model>.fmu`` atomically (a temporary file renamed into place), so re-running
   is safe and an interrupted build leaves the previous FMU intact.

A broken source (missing file, syntax error, failing import, no FMU class, variables that do not
match ``variables.py``) raises :class:`BuildError` naming the file; :func:`main` prints it on
one line and returns 2.
"""

from __future__ import annotations

import argparse
import ast
import os
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import InputError
from .variables import DOF, INTERFACES, SUPERVISOR, Interface
from .variables import base_unit as variables_base_unit

__all__ = [
    "MODELS",
    "DEFAULT_OUT",
    "BuildError",
    "core_modules",
    "output_dependencies",
    "base_unit",
    "complete_model_description",
    "build_fmu",
    "build_fmus",
    "main",
]

#: The FMUs, by model name (= script stem in ``fmu_src/`` = class name = model identifier).
MODELS: tuple[str, ...] = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory")

DEFAULT_OUT = Path("build") / "fmus"
PACKAGE_DIR = Path(__file__).resolve().parent
#: ``fmu_src/`` of a source checkout (``build_fmus.py`` passes its own).
DEFAULT_SOURCE_DIR = PACKAGE_DIR.parents[1] / "fmu_src"

#: Modules the FMU scripts import; the cores they need are found from these.
_ENTRY_MODULES = ("fmu_adapter", "plant", "supervisor", "trajectory")
#: Third-party imports an FMU may make (pythonfmu is embedded by its builder).
_ALLOWED_THIRD_PARTY = {"numpy", "pythonfmu"}

#: Capability flags (the wrapper honours each; see ``fmu_adapter``).
FMU_OPTIONS = {
    "needsExecutionTool": True,  # a Python interpreter (libpython in the host process)
    "canHandleVariableCommunicationStepSize": True,
    "canInterpolateInputs": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
}

_INIT_PY = '''"""auvcosim cores embedded in an FMU by build_fmus.py (numpy only).

Every module is imported here, at the first import: a host may delete the folder it extracted
the FMU into once the FMU is freed (fmpy's simulate_fmu does), and another FMU of this family
loaded later in the same process then finds all of them in ``sys.modules``.
"""

__version__ = "{version}"

from . import {modules}  # noqa: E402, F401
'''


class BuildError(InputError):
    """An FMU that cannot be built; the message names the file."""


# ------------------------------------------------------------------------------ the cores


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(sibling modules imported relatively, top-level absolute imports) of a module."""
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except SyntaxError as exc:
        raise BuildError(f"{path}:{exc.lineno}: SyntaxError: {exc.msg}") from None
    except OSError as exc:
        raise BuildError(f"{path}: cannot read ({exc.strerror})") from None
    siblings, absolute = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                siblings.add(node.module.split(".")[0])
            else:
                siblings |= {a.name for a in node.names if (path.parent / f"{a.name}.py").exists()}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            absolute.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            absolute |= {a.name.split(".")[0] for a in node.names}
    return siblings, absolute


def core_modules(package_dir: Path = PACKAGE_DIR) -> list[str]:
    """The package's modules an FMU needs (closure of the entry modules' relative imports).

    Raises :class:`BuildError` if one of them imports a third-party package other than numpy
    and pythonfmu (an FMU host has only Python and numpy).
    """
    todo, seen = list(_ENTRY_MODULES), set()
    while todo:
        name = todo.pop()
        if name in seen or name == "__init__":
            continue
        seen.add(name)
        path = package_dir / f"{name}.py"
        if not path.is_file():
            raise BuildError(f"{path}: no such module (needed by the FMUs)")
        siblings, absolute = _imports(path)
        foreign = {m for m in absolute
                   if m not in sys.stdlib_module_names and m not in _ALLOWED_THIRD_PARTY}
        if foreign:
            raise BuildError(f"{path}: imports {', '.join(sorted(foreign))}, which an FMU host "
                             "does not have (only Python and numpy)")
        todo.extend(siblings)
    return sorted(seen)


def _stage_package(dest: Path) -> Path:
    """Write ``dest/auvcosim/`` (the core modules and a minimal ``__init__``); return it."""
    pkg = dest / "auvcosim"
    pkg.mkdir(parents=True)
    modules = core_modules()
    for name in modules:
        shutil.copyfile(PACKAGE_DIR / f"{name}.py", pkg / f"{name}.py")
    init = _INIT_PY.format(version=__version__, modules=", ".join(modules))
    (pkg / "__init__.py").write_text(init, encoding="utf-8")
    return pkg


# ------------------------------------------------------------------------------ model description


def output_dependencies(itf: Interface) -> dict[str, tuple[str, ...]]:
    """For each output, the inputs it depends on at the same instant (direct feedthrough).

    The plant's and the trajectory's outputs depend on no input (the plant's acceleration is that
    of the end of the last step). The supervisor evaluates its pending update from the measured
    ``eta, eta_d, eta_dd`` and the applied force ``T<dof>_applied``, which every output depends
    on (through the costs and the switching);
    its force ``T<dof>`` depends in addition on that DOF's reference ``<dof>_des``,
    ``<dof>_des_dot``, ``<dof>_des_ddot`` (computed torque, eq. 13), and on no other reference.
    """
    if not itf.feedthrough:
        return {name: () for name in itf.output_names}
    if itf.model != SUPERVISOR.model:
        raise BuildError(f"{itf.model}: declared with feedthrough but no dependency rule in "
                         f"{Path(__file__).name}")
    measured = tuple(f"{d}{s}" for s in ("", "_dot", "_ddot") for d in DOF)
    measured += tuple(f"T{d}_applied" for d in DOF)  # the force paired with the measurement
    deps = {}
    for name in itf.output_names:
        extra = ()
        if name in {f"T{d}" for d in DOF}:
            d = name[1:]
            extra = (f"{d}_des", f"{d}_des_dot", f"{d}_des_ddot")
        deps[name] = measured + extra
    missing = {n for ds in deps.values() for n in ds} - set(itf.input_names)
    if missing:
        raise BuildError(f"{itf.model}: dependency rule names unknown inputs {sorted(missing)}")
    return deps


def base_unit(unit: str) -> dict[str, int]:
    """:func:`auvcosim.variables.base_unit`, raising :class:`BuildError`."""
    try:
        return variables_base_unit(unit)
    except ValueError as exc:
        raise BuildError(str(exc)) from None


def complete_model_description(xml: bytes, itf: Interface, label: str = "") -> bytes:
    """Add units, ``UnitDefinitions`` and a complete ``ModelStructure`` to pythonfmu's output.

    Checks first that the variables are those of ``itf`` (names, order, causality, type); a
    mismatch raises :class:`BuildError` mentioning ``label`` (the script).
    """
    root = ET.fromstring(xml)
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
            typ.set("start", repr(float(v.start)) if v.type == "Real" else str(v.start))
        if v.unit:
            typ.set("unit", v.unit)
            if v.unit not in units:
                units.append(v.unit)

    if units:
        defs = ET.Element("UnitDefinitions")
        for unit in units:
            ET.SubElement(ET.SubElement(defs, "Unit", name=unit), "BaseUnit",
                          {k: str(e) for k, e in base_unit(unit).items()})
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, defs)

    structure = root.find("ModelStructure")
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


# ------------------------------------------------------------------------------ the build


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _run_pythonfmu(script: Path, package: Path, dest: Path) -> Path:
    """pythonfmu's builder, without leaving the script's module or folder in this process."""
    from pythonfmu import FmuBuilder

    model = script.stem
    saved_path = list(sys.path)
    # A module of that name may be the script of an FMU loaded in this process: keep it aside
    # (the builder must import this script) and put it back afterwards.
    loaded = sys.modules.pop(model, None)
    try:
        return Path(FmuBuilder.build_FMU(script, dest=dest, project_files=[package],
                                         **FMU_OPTIONS))
    finally:
        sys.path[:] = saved_path
        sys.modules.pop(model, None)
        if loaded is not None:
            sys.modules[model] = loaded


def build_fmu(script: Path, out_dir: Path, package: Path | None = None) -> Path:
    """Build one FMU from ``script`` (``fmu_src/<Model>.py``) into ``out_dir/<Model>.fmu``.

    ``package`` is a staged ``auvcosim`` folder (made here if not given).
    """
    script = Path(script)
    model = script.stem
    itf = INTERFACES.get(model)
    if itf is None:
        raise BuildError(f"{script}: {model} is not one of the models {', '.join(MODELS)}")
    if not script.is_file():
        raise BuildError(f"{script}: no such file")
    try:
        compile(script.read_bytes(), str(script), "exec")
    except SyntaxError as exc:
        raise BuildError(f"{script}:{exc.lineno}: SyntaxError: {exc.msg}") from None
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BuildError(f"{out_dir}: cannot create the output folder ({exc.strerror})") from None

    with tempfile.TemporaryDirectory(prefix=f"auvcosim_{model}_") as tmp:
        tmp = Path(tmp)
        if package is None:
            package = _stage_package(tmp / "stage")
        try:
            built = _run_pythonfmu(script, package, tmp / "fmu")
        except Exception as exc:  # noqa: BLE001 - anything the script does on import/instantiation
            raise BuildError(f"{script}: {_first_line(exc)}") from None
        if built.stem != model:
            raise BuildError(f"{script}: the FMU class is named {built.stem}, expected {model}")

        target = out_dir / f"{model}.fmu"
        partial = out_dir / f".{model}.fmu.partial"
        try:
            with zipfile.ZipFile(built) as src, \
                    zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as dst:
                for info in src.infolist():
                    data = src.read(info)
                    if info.filename == "modelDescription.xml":
                        data = complete_model_description(data, itf, label=str(script))
                    dst.writestr(info.filename, data)
            os.replace(partial, target)
        except OSError as exc:
            raise BuildError(f"{target}: cannot write ({exc.strerror})") from None
        finally:
            partial.unlink(missing_ok=True)
    return target


def build_fmus(out_dir: Path = DEFAULT_OUT, source_dir: Path = DEFAULT_SOURCE_DIR,
               models: Sequence[str] = MODELS) -> dict[str, Path]:
    """Build ``models`` from ``source_dir/<Model>.py``; returns model name -> FMU path."""
    source_dir = Path(source_dir)
    with tempfile.TemporaryDirectory(prefix="auvcosim_cores_") as tmp:
        package = _stage_package(Path(tmp))
        return {m: build_fmu(source_dir / f"{m}.py", out_dir, package) for m in models}


def main(argv: Sequence[str] | None = None, source_dir: Path = DEFAULT_SOURCE_DIR) -> int:
    """``build_fmus.py [--out DIR]``: 0 on success, 2 on a broken source (one-line message)."""
    parser = argparse.ArgumentParser(
        prog="build_fmus.py",
        description="Build the AuvPlant, UnfalsifiedSupervisor and ReferenceTrajectory FMUs.")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output folder (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    try:
        built = build_fmus(args.out, source_dir)
    except BuildError as exc:
        print(f"build_fmus.py: error: {exc}", file=sys.stderr)
        return 2
    for path in built.values():
        print(path)
    return 0
