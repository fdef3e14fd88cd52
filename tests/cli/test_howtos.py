"""The how-tos' commands, run from the text of the docs.

Every fenced block that follows a ``<!-- howto-test -->`` line in ``docs/howtos/*.md`` is run
as it stands (``bash`` blocks by bash, ``python`` blocks by this interpreter), in order, in a
folder holding what ``make demo`` leaves there: the C FMUs in ``build/fmus-c/`` (the session's
build of this checkout) and the loop packed with them, ``build/AUVUnfalsified-c.ssp``. Then the
page's results are checked against independent references: the closed form of the plant under a
constant thrust and the reference circle the loop must be tracking.
"""

from __future__ import annotations

import csv as csv_module
import ctypes.util
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

HOWTOS = REPO / "docs" / "howtos"
BLOCK = re.compile(r"^<!-- howto-test -->\n```(bash|python)[^\n]*\n(.*?)^```$",
                   re.MULTILINE | re.DOTALL)


def blocks(page: str) -> list[tuple[str, str]]:
    return BLOCK.findall((HOWTOS / page).read_text())


def on_circle(text: str, t: float = 2.0) -> tuple[float, float]:
    """The ``x = ... m, y = ... m`` a block printed, and its distance to the reference circle."""
    m = re.search(r"x = (-?[\d.]+) m, y = (-?[\d.]+) m", text)
    assert m, text
    x, y = float(m.group(1)), float(m.group(2))
    return x - 10 * math.sin(t), y - 10 * math.cos(t)


def _run_page(page: str, workspace: Path) -> list[str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = f"{REPO / 'src'}{os.pathsep}{env.get('PYTHONPATH', '')}"
    outputs = []
    found = blocks(page)
    assert found, f"{page}: no block marked <!-- howto-test -->"
    for lang, code in found:
        cmd = ["bash", "-euo", "pipefail", "-c", code] if lang == "bash" else \
            [sys.executable, "-c", code]
        proc = subprocess.run(cmd, cwd=workspace, env=env, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, f"{page}: block failed\n{code}\n{proc.stdout}\n{proc.stderr}"
        outputs.append(proc.stdout)
    return outputs


@pytest.fixture
def workspace(c_fmus, tmp_path) -> Path:
    from auvcosim.ssp.pack import pack

    fmus = tmp_path / "build" / "fmus-c"
    fmus.mkdir(parents=True)
    for path in c_fmus.values():
        shutil.copy(path, fmus / path.name)
    pack(tmp_path / "build" / "AUVUnfalsified-c.ssp", fmus, REPO / "ssp")
    return tmp_path


def test_every_page_with_runnable_commands_is_tested():
    marked = {p.name for p in HOWTOS.glob("*.md") if blocks(p.name)}
    assert marked == {"fmpy.md", "libcosim.md", "ecos.md"}


def test_fmpy(workspace):
    info, sim, me, loop = _run_page("fmpy.md", workspace)
    assert "No problems found." in info and "Co-Simulation" in info
    # constant thrust from rest: x_dot = sqrt(T/D) tanh(sqrt(T D) t / M), here 10 tanh(t)
    data = np.genfromtxt(workspace / "plant.csv", delimiter=",", names=True)
    np.testing.assert_allclose(data["x_dot"], 10 * np.tanh(data["time"]), atol=1e-6)
    # M11 = 200: 10 tanh(t / 2) at 2 s
    got = float(re.search(r"x_dot at 2 s: ([\d.]+) m/s", me).group(1))
    assert abs(got - 10 * math.tanh(1.0)) < 1e-3
    dx, dy = on_circle(loop)
    assert math.hypot(dx, dy) < 0.02, loop


@pytest.mark.slow
def test_libcosim(workspace):
    from auvcosim.cosim import libcosim

    if not libcosim.available():
        pytest.skip("libcosimpy (test extra) is not installed: the libcosim how-to is not run")
    loop, _, variant = _run_page("libcosim.md", workspace)
    dx, dy = on_circle(loop)
    assert math.hypot(dx, dy) < 0.02, loop
    assert (workspace / "build" / "unpacked" / "waves.ssd").is_file()
    assert "ran 1 s of the waves variant: True" in variant.splitlines()


def _ecos_missing() -> str | None:
    try:
        import ecospy  # type: ignore[import-not-found]  # noqa: F401
    except ImportError:
        return "ecospy (test extra) is not installed"
    if ctypes.util.find_library("tbb") is None:
        return "the TBB runtime is missing (apt-get install libtbb12)"
    return None


def test_ecos(workspace):
    missing = _ecos_missing()
    if missing:
        pytest.skip(f"{missing}: the ecos how-to is not run")
    _run_page("ecos.md", workspace)
    (csv,) = (workspace / "build" / "ecos").glob("*.csv")
    lines = [row for row in csv_module.reader(csv.read_text().splitlines()) if row]
    header = [h.strip().split("[")[0] for h in lines[0]]
    last = {name: float(value) for name, value in zip(header, lines[-1], strict=False)
            if name in ("time", "plant::x", "plant::y")}
    assert abs(last["time"] - 2.0) < 1e-9
    assert math.hypot(last["plant::x"] - 10 * math.sin(2.0),
                      last["plant::y"] - 10 * math.cos(2.0)) < 0.02
