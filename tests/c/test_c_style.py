"""The C sources of the FMUs (``fmu_src/c``) keep one shape: no function over
:data:`MAX_FUNCTION_LINES` lines (a small brace-matching scanner, comments and literals
blanked first), and the one style of the repository's ``.clang-format``
(``clang-format --dry-run --Werror``; the ``clang-format`` wheel of the ``test`` extra)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

C_DIR = REPO / "fmu_src" / "c"
SOURCES = sorted([*C_DIR.glob("*.c"), *C_DIR.glob("*.h")])
#: The longest a C function may be: from its opening brace to its closing one, both counted.
MAX_FUNCTION_LINES = 80


def _blanked(text: str) -> str:
    """``text`` with comments, string and character literals, preprocessor lines and the
    alternative branches of ``#if`` (``#else``/``#elif`` up to ``#endif``) replaced by spaces
    (newlines kept), so that only the code of one configuration counts."""
    pattern = re.compile(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\\n])*\"|'(?:\\.|[^'\\\n])*'",
                         re.DOTALL)
    s = pattern.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)
    out, skipping, continued = [], [], False  # skipping: per open #if, in an alternative
    for line in s.split("\n"):
        directive = line.lstrip().startswith("#") or continued
        if directive and not continued:
            word = line.lstrip()[1:].split()[0] if line.lstrip()[1:].split() else ""
            if word.startswith("if"):
                skipping.append(False)
            elif word in ("else", "elif") and skipping:
                skipping[-1] = True
            elif word == "endif" and skipping:
                skipping.pop()
        continued = directive and line.rstrip().endswith("\\")
        out.append(" " * len(line) if directive or any(skipping) else line)
    return "\n".join(out)


def function_lengths(text: str) -> list[tuple[str, int]]:
    """(name, lines) of every function defined at file scope in the C ``text``."""
    s = _blanked(text)
    out: list[tuple[str, int]] = []
    depth, start = 0, None
    for m in re.finditer(r"[{}]", s):
        if m.group() == "{":
            if depth == 0:
                # a function body follows a declarator `name(...)` after the last ; or }
                head = re.split(r"[;}]", s[:m.start()])[-1].rstrip()
                found = re.search(r"(\w+)\s*\(.*\)$", head, re.DOTALL)
                start = (found.group(1), s.count("\n", 0, m.start())) if found else None
            depth += 1
        else:
            depth -= 1
            if depth == 0 and start is not None:
                out.append((start[0], s.count("\n", 0, m.start()) - start[1] + 1))
                start = None
    return out


def test_the_scanner_measures_functions_and_ignores_braces_in_comments_and_strings():
    body = "\n".join(f"    x += {i};" for i in range(10))
    text = ("/* { not a function } */\nstatic const int T[2] = {1, 2};\n"
            f"static int f(int a,\n             int b)\n{{\n{body}\n    return '}}';\n}}\n"
            'void g(void) { puts("{"); }\n#define P(x) (1u << (x))\nint h(void)\n{\n'
            "#if A\n    if (a) {\n#else\n    if (b) {\n#endif\n    }\n}\n")
    assert function_lengths(text) == [("f", 13), ("g", 1), ("h", 8)]


@pytest.mark.parametrize("path", SOURCES, ids=[p.name for p in SOURCES])
def test_no_c_function_is_longer_than_80_lines(path):
    lengths = function_lengths(path.read_text())
    assert lengths or path.suffix == ".h", path  # the scanner found the file's functions
    long = [(name, n) for name, n in lengths if n > MAX_FUNCTION_LINES]
    assert not long, f"{path.name}: {long}"


def _clang_format() -> str | None:
    beside = Path(sys.executable).parent / "clang-format"
    return str(beside) if beside.is_file() else shutil.which("clang-format")


def test_the_c_sources_are_formatted_with_the_repositorys_clang_format():
    exe = _clang_format()
    if exe is None:
        pytest.skip("clang-format is not installed (pip install clang-format, the test extra)")
    assert (REPO / ".clang-format").is_file()
    proc = subprocess.run([exe, "--dry-run", "--Werror", *map(str, SOURCES)], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
