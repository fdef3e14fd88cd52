"""The package's architecture, read from its source: layers, the model boundary, unit sizes.

Each module belongs to a layer; a module may import only from its own layer or below, and the
import graph has no cycles. The model package (what goes into every FMU) imports nothing but
numpy, the standard library and, in its slave adapter only, pythonfmu.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "auvcosim"

#: Layer of each top-level module or subpackage (lower is more basic).
LAYERS = {
    "model": 0,
    "errors": 1, "files": 1, "fmu": 1, "progress": 1, "interrupt": 1, "packaged": 1,
    # the file format and the scenario catalogue it writes share a layer: the catalogue's
    # records use ssp.system's Connection, and ssp.write writes the catalogue's variants
    "ssp": 2, "scenarios": 2, "cosim": 2, "export": 2,
    "results": 3,
    "simulation": 4,
    "analysis": 5,
    "campaign": 6,
    "study": 7,
    "cli": 8, "__main__": 8,
}
MAX_LINES = 120
#: Parameters a function may take before it should take an options object instead, and how
#: many functions may still take more (the master's run, a unit's constructor, the
#: computed-torque law in the paper's symbols).
MAX_PARAMETERS = 8
MAX_WIDE_FUNCTIONS = 3


def _modules() -> dict[str, Path]:
    """Dotted name (``auvcosim.ssp.read``) -> file, for every module of the package."""
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The package modules ``name`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # ``from pkg import mod`` imports the submodule; ``from pkg import name``, pkg
            candidates = [f"{target}.{a.name}" if f"{target}.{a.name}" in MODULES else target
                          for a in node.names]
        elif isinstance(node, ast.Import):
            candidates = [a.name for a in node.names]
        else:
            continue
        found |= {c for c in candidates if c in MODULES and c != name}
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> int | None:
    parts = name.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_every_module_has_a_layer():
    missing = sorted(n for n in MODULES if n != "auvcosim" and _layer(n) is None)
    assert not missing, f"add these to LAYERS: {missing}"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n != "auvcosim"))
def test_no_module_imports_one_above_it(name):
    above = sorted(m for m in GRAPH[name] if m != "auvcosim" and _layer(m) > _layer(name))
    assert not above, f"{name} (layer {_layer(name)}) imports {above}"


def test_the_import_graph_has_no_cycles():
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for m in sorted(GRAPH[n]):
            if state.get(m) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(m):] + [n, m]))
            if m not in state:
                visit(m, stack + [n])
        state[n] = 2

    for n in sorted(GRAPH):
        if n not in state:
            visit(n, [])


def _third_party(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != "__future__"}


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n.startswith("auvcosim.model")))
def test_the_model_imports_numpy_only(name):
    """What goes into an FMU: numpy and the standard library; pythonfmu in the slave adapter."""
    allowed = {"numpy", "pythonfmu"} if name == "auvcosim.model.slave" else {"numpy"}
    foreign = _third_party(MODULES[name]) - allowed
    assert not foreign, f"{name} imports {foreign}"
    outside = sorted(m for m in GRAPH[name] if not m.startswith("auvcosim.model"))
    assert not outside, f"{name} imports {outside} from outside the model package"


def _units():
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield f"{name}.{node.name} (line {node.lineno})", \
                    node.end_lineno - node.lineno + 1


def test_no_function_is_longer_than_the_limit():
    long = {k: n for k, n in _units() if n > MAX_LINES}
    assert not long, f"functions over {MAX_LINES} lines: {long}"


def _parameters(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    a = node.args
    names = [*a.posonlyargs, *a.args, *a.kwonlyargs]
    n = len(names) + (a.vararg is not None) + (a.kwarg is not None)
    return n - (1 if names and names[0].arg in ("self", "cls") else 0)


def test_at_most_three_functions_take_more_than_eight_parameters():
    """Keyword walls become option objects (``RunOptions``, ``CampaignOptions``)."""
    wide = {}
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if _parameters(node) > MAX_PARAMETERS:
                    wide[f"{name}.{node.name} (line {node.lineno})"] = _parameters(node)
    assert len(wide) <= MAX_WIDE_FUNCTIONS, f"functions over {MAX_PARAMETERS} parameters: {wide}"


def test_one_error_root():
    """Every exception class the package defines derives from AuvcosimError."""
    import importlib

    from auvcosim.errors import AuvcosimError

    strays = []
    for name in MODULES:
        if name.endswith("__main__"):
            continue
        module = importlib.import_module(name)
        for obj in vars(module).values():
            if isinstance(obj, type) and issubclass(obj, BaseException) \
                    and obj.__module__ == name and not issubclass(obj, AuvcosimError):
                strays.append(f"{name}.{obj.__name__}")
    assert not strays, strays


def test_every_module_imports_first_in_a_fresh_process():
    """Each module imports on its own, before any other of the package (an import cycle
    between packages shows only in the order that reaches it first): one process, the
    package's modules forgotten before each import."""
    import subprocess

    names = sorted(n for n in MODULES if not n.endswith("__main__"))
    code = ("import importlib, sys\n"
            f"for name in {names!r}:\n"
            "    for m in [m for m in sys.modules if m.split('.')[0] == 'auvcosim']:\n"
            "        del sys.modules[m]\n"
            "    try:\n"
            "        importlib.import_module(name)\n"
            "    except Exception as exc:\n"
            "        print(name, type(exc).__name__, exc)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env={**__import__("os").environ,
                                            "PYTHONPATH": str(SRC.parent)})
    assert proc.returncode == 0 and not proc.stdout, proc.stdout + proc.stderr[-2000:]
