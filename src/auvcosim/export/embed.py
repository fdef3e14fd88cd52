"""The copy of :mod:`auvcosim.model` that a pythonfmu FMU carries, under a private name.

A pythonfmu FMU runs its Python in the host's interpreter. Were the model embedded as
``auvcosim``, a host that has imported auvcosim (our own master does) would run its installed
copy instead, and an FMU built from another version would silently run today's code. So the
package is copied whole under a name of its own, :func:`private_name`: the version and a hash of
its sources (``auvcosim_model_0_1_0_3fa2b1c4``). Two FMUs of the same build share it; FMUs of
different sources never do. The FMU scripts of ``fmu_src/`` are written against
``auvcosim.model``; :func:`rewrite_script` points them at the private name.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import sys
import tempfile
from pathlib import Path

from ..errors import BuildError
from ..model import __version__

__all__ = ["MODEL_DIR", "ALLOWED_IMPORTS", "model_files", "private_name", "stage",
           "rewrite_script", "foreign_imports", "preload", "carries"]

#: The package that goes into every pythonfmu FMU.
MODEL_DIR = Path(__file__).resolve().parents[1] / "model"
PUBLIC_NAME = "auvcosim.model"
#: Third-party imports a model module may make (pythonfmu is embedded by its builder; only
#: ``slave`` uses it).
ALLOWED_IMPORTS = frozenset({"numpy", "pythonfmu"})

_INIT_TAIL = '''
# Every module is imported at the first import: a host may delete the folder it extracted the
# FMU into once the FMU is freed (fmpy's simulate_fmu does), and another FMU of this build
# loaded later in the same process then finds all of them in ``sys.modules``.
from . import {modules}  # noqa: E402, F401
'''


def model_files(model_dir: Path = MODEL_DIR) -> list[Path]:
    """The package's modules, sorted (no caches, no other files)."""
    return sorted(p for p in model_dir.glob("*.py"))


def private_name(model_dir: Path = MODEL_DIR) -> str:
    """``auvcosim_model_<version>_<first 8 hex of the sha256 of the sources>``."""
    digest = hashlib.sha256()
    for path in model_files(model_dir):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    version = __version__.replace(".", "_").replace("-", "_")
    return f"auvcosim_model_{version}_{digest.hexdigest()[:8]}"


def foreign_imports(path: Path) -> set[str]:
    """Top-level absolute imports of a module that are neither the standard library nor
    :data:`ALLOWED_IMPORTS` (a model module must import nothing else)."""
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except SyntaxError as exc:
        raise BuildError(f"{path}:{exc.lineno}: SyntaxError: {exc.msg}") from None
    absolute: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            absolute.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            absolute |= {a.name.split(".")[0] for a in node.names}
    return {m for m in absolute if m not in sys.stdlib_module_names
            and m not in ALLOWED_IMPORTS and m != "__future__"}


def stage(dest: Path, model_dir: Path = MODEL_DIR) -> tuple[str, Path]:
    """Copy the model package to ``dest/<private name>/``; return (name, folder).

    Raises :class:`BuildError` if a module imports a third-party package that an FMU host does
    not have (only Python and numpy).
    """
    name = private_name(model_dir)
    pkg = Path(dest) / name
    pkg.mkdir(parents=True)
    modules = []
    for path in model_files(model_dir):
        foreign = foreign_imports(path)
        if foreign:
            raise BuildError(f"{path}: imports {', '.join(sorted(foreign))}, which an FMU host "
                             "does not have (only Python and numpy)")
        text = path.read_text(encoding="utf-8")
        if path.name == "__init__.py":
            continue
        (pkg / path.name).write_text(text, encoding="utf-8")
        modules.append(path.stem)
    init = (model_dir / "__init__.py").read_text(encoding="utf-8")
    (pkg / "__init__.py").write_text(init + _INIT_TAIL.format(modules=", ".join(modules)),
                                     encoding="utf-8")
    return name, pkg


def rewrite_script(source: str, name: str) -> str:
    """The FMU script with its imports of ``auvcosim.model`` pointed at the private ``name``.

    Only ``from auvcosim.model[.x] import ...`` and ``import auvcosim.model[.x]`` statements are
    rewritten (found by parsing, so a docstring that mentions the package is left alone).
    """
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules = [node.module]
        elif isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        else:
            continue
        for module in modules:
            if module == PUBLIC_NAME or module.startswith(PUBLIC_NAME + "."):
                for i in range(node.lineno - 1, (node.end_lineno or node.lineno)):
                    lines[i] = lines[i].replace(PUBLIC_NAME, name)
            elif module.split(".")[0] == "auvcosim":
                raise BuildError(f"import of {module}: an FMU script may import only "
                                 f"{PUBLIC_NAME} (what the FMU carries)")
    return "".join(lines)


def carries(fmu: Path, name: str) -> bool:
    """True if the FMU archive holds the private model package ``name`` (every entry checked,
    :func:`auvcosim.files.archive_names`; False for an archive that cannot be read)."""
    from ..errors import InputError
    from ..files import archive_names

    try:
        return f"resources/{name}/__init__.py" in archive_names(Path(fmu))
    except InputError:
        return False


def preload() -> str:
    """Import this installation's model package under its private name, staged as the build
    stages it into every FMU (:func:`stage`), and the installed pythonfmu, into this process;
    returns the name.

    For a process that forks a child per contained run (a campaign's worker,
    :mod:`auvcosim.campaign.execute`): each child then finds both in ``sys.modules`` instead of
    compiling the package again from its freshly extracted FMU (0.1 to 0.3 s a run, measured
    on the shared machine). The name is a hash of these very sources, so an FMU that carries it
    carries this code (the same bytes; the FMUs' ``resources/pythonfmu`` is the installed
    pythonfmu, byte for byte); an FMU built from other sources has another name and still runs
    its own copy. The staging folder is removed once the package is imported (every module is
    imported with the package, see ``_INIT_TAIL``).
    """
    name = private_name()
    if name in sys.modules:
        return name
    import pythonfmu  # noqa: F401 - the copy the FMUs carry (pythonfmu's builder embeds itself)

    with tempfile.TemporaryDirectory(prefix="auvcosim-preload-") as tmp:
        stage(Path(tmp))
        sys.path.insert(0, tmp)
        try:
            importlib.import_module(name)
        finally:
            sys.path.remove(tmp)
            sys.path_importer_cache.pop(tmp, None)
    return name
