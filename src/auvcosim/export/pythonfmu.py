"""Build the pythonfmu FMUs (the reference kind) from ``fmu_src/``.

For each model of :data:`auvcosim.export.MODELS` the build

1. stages :mod:`auvcosim.model` under its private name (:mod:`auvcosim.export.embed`) and points
   the script ``fmu_src/<Model>.py`` at it, so the FMU runs the code it carries in any host;
   the package goes into the FMU's ``resources/`` next to the script, so a host needs only
   Python and numpy (pythonfmu embeds its own Python files too);
2. runs pythonfmu's builder on the script with the capability flags the wrapper honours
   (variable communication step, get/set and serialise FMU state);
3. completes ``modelDescription.xml`` (:mod:`auvcosim.export.model_description`);
4. writes ``<out>/<Model>.fmu`` reproducibly and atomically (:func:`auvcosim.files.write_zip`):
   the same sources give the same bytes, and an interrupted build leaves the previous FMU.

A broken source (missing file, syntax error, failing import, no FMU class, variables that do not
match ``variables.py``) raises :class:`~auvcosim.errors.BuildError` naming the file.
"""

from __future__ import annotations

import sys
import tempfile
import zipfile
from pathlib import Path

from ..errors import BuildError
from ..files import write_zip
from ..model import __version__
from ..model.variables import INTERFACES, Interface
from . import embed
from .model_description import complete, content_guid

__all__ = ["FMU_OPTIONS", "build_fmu"]

#: Capability flags (the wrapper honours each; see :mod:`auvcosim.model.slave`).
FMU_OPTIONS = {
    "needsExecutionTool": True,  # a Python interpreter (libpython in the host process)
    "canHandleVariableCommunicationStepSize": True,
    "canInterpolateInputs": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
}

_PLACEHOLDER_GUID = "{00000000-0000-0000-0000-000000000000}"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _run_pythonfmu(script: Path, package: Path, dest: Path) -> Path:
    """pythonfmu's builder, leaving neither the script's module nor the staged package in this
    process (``sys.path`` and ``sys.modules`` are put back)."""
    from pythonfmu import FmuBuilder

    model = script.stem
    saved_path = list(sys.path)
    # A module of that name may be the script of an FMU loaded in this process: keep it aside
    # (the builder must import this script) and put it back afterwards.
    loaded = sys.modules.pop(model, None)
    before = set(sys.modules)
    sys.path.insert(0, str(package.parent))
    try:
        return Path(FmuBuilder.build_FMU(script, dest=dest, project_files=[package],
                                         **FMU_OPTIONS))
    finally:
        sys.path[:] = saved_path
        for name in set(sys.modules) - before:
            if name == model or name.split(".")[0] == package.name:
                del sys.modules[name]
        if loaded is not None:
            sys.modules[model] = loaded


def _check_source(script: Path) -> str:
    if not script.is_file():
        raise BuildError(f"{script}: no such file")
    source = script.read_text(encoding="utf-8")
    try:
        compile(source, str(script), "exec")
    except SyntaxError as exc:
        raise BuildError(f"{script}:{exc.lineno}: SyntaxError: {exc.msg}") from None
    return source


def build_fmu(script: Path, out_dir: Path, stage_dir: Path | None = None) -> Path:
    """Build one FMU from ``script`` (``fmu_src/<Model>.py``) into ``out_dir/<Model>.fmu``.

    ``stage_dir`` holds the staged private model package (made here if not given).
    """
    script = Path(script)
    model = script.stem
    itf = INTERFACES.get(model)
    if itf is None:
        raise BuildError(f"{script}: {model} is not one of the models {', '.join(INTERFACES)}")
    source = _check_source(script)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BuildError(f"{out_dir}: cannot create the output folder ({exc.strerror})") from None

    with tempfile.TemporaryDirectory(prefix=f"auvcosim_{model}_") as tmp_name:
        tmp = Path(tmp_name)
        if stage_dir is None:
            stage_dir = tmp / "stage"
            embed.stage(stage_dir)
        name = embed.private_name()
        package = Path(stage_dir) / name
        rewritten = tmp / "script" / script.name
        rewritten.parent.mkdir()
        rewritten.write_text(embed.rewrite_script(source, name), encoding="utf-8")
        try:
            built = _run_pythonfmu(rewritten, package, tmp / "fmu")
        except Exception as exc:  # noqa: BLE001 - anything the script does on import/instantiation
            raise BuildError(f"{script}: {_first_line(exc)}") from None
        if built.stem != model:
            raise BuildError(f"{script}: the FMU class is named {built.stem}, expected {model}")
        members = _members(built, itf, str(script), name)
    target = out_dir / f"{model}.fmu"
    try:
        return write_zip(target, members)
    except OSError as exc:
        raise BuildError(f"{target}: cannot write ({exc.strerror})") from None


def _members(built: Path, itf: Interface, label: str, package: str) -> dict[str, bytes | Path]:
    """The FMU's members, with the model description completed and its guid derived from the
    content."""
    from pythonfmu import __version__ as pythonfmu_version

    with zipfile.ZipFile(built) as src:
        members: dict[str, bytes | Path] = {i.filename: src.read(i) for i in src.infolist()
                                            if not i.is_dir()}
    tool = f"auvcosim {__version__} (model package {package}; pythonfmu {pythonfmu_version})"
    xml = members.pop("modelDescription.xml")
    assert isinstance(xml, bytes)
    described = complete(xml, itf, label=label, guid=_PLACEHOLDER_GUID, tool=tool)
    rest = [members[k] for k in sorted(members)]
    guid = content_guid(described, *(m for m in rest if isinstance(m, bytes)))
    members["modelDescription.xml"] = described.replace(_PLACEHOLDER_GUID.encode(),
                                                        guid.encode())
    return members
