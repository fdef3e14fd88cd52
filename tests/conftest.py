"""Shared fixtures.

``built_fmus``
    The six pythonfmu FMUs, built once per test session into a temporary folder by
    :func:`auvcosim.export.build_fmus` (what ``python build_fmus.py`` runs) from this checkout's
    ``fmu_src/``. A dict model name -> ``Path`` of the ``.fmu``::

        def test_something(built_fmus):
            plant = built_fmus["AuvPlant"]            # also "UnfalsifiedSupervisor",
            ...                                       # "ReferenceTrajectory", "Environment",
                                                      # "Sensor", "AdaptiveController"

    The files are shared by every test of the session: read them, copy them, extract them,
    but do not modify or delete them. Building takes well under a second.

``c_fmus``
    The six C FMUs (:func:`auvcosim.export.c.build_c_fmus`, from ``fmu_src/c/``), with a
    ``linux64`` binary, built once per session: a dict model name -> ``Path``, to be treated
    like ``built_fmus``.

``c_build``
    ``c_build(platforms=("linux64",), sanitize=False)``: the six C FMUs for that platform set
    and sanitizer flag, each combination built once per test session and shared by every test
    that asks for it (``c_fmus`` is ``c_build()``). Treat the files like ``built_fmus``.

Every test runs in a fresh, empty working directory (``_isolated_cwd``), so no test depends on
where pytest was started: name files through ``REPO`` (the checkout) or ``tmp_path``.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


#: A progress line off a terminal (auvcosim.progress): ``auvcosim: C build: 3/18 ...``.
PROGRESS_LINE = re.compile(r"auvcosim: [^:]+: \d+(/\d+)? ")


def assert_bad_input(rc: int, capsys, match: str) -> str:
    """The CLI's answer to bad input: exit 2 and one line on stderr containing ``match`` (the
    progress lines of the work done before it aside)."""
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if not PROGRESS_LINE.match(ln)]
    assert len(lines) == 1 and match in lines[0], err
    return lines[0]


def known_current_system(tmp_path: Path) -> Path:
    """A copy of ``ssp/`` whose ``current`` variant also wires the environment's current to the
    supervisor's ``vc_*`` inputs (a current known to it, e.g. from an ADCP)."""
    import dataclasses

    from auvcosim.scenarios.catalogue import VARIANTS
    from auvcosim.ssp import write_ssd
    from auvcosim.ssp.system import Connection

    folder = tmp_path / "system"
    shutil.copytree(REPO / "ssp", folder)
    var = VARIANTS["current"]
    known = dataclasses.replace(var, connections=var.connections + tuple(
        Connection("environment", f"vc_{d}", "supervisor", f"vc_{d}") for d in "xyz"))
    write_ssd(folder / "current.ssd", variant=known)
    return folder


@pytest.fixture(autouse=True)
def _isolated_cwd(tmp_path_factory, monkeypatch):
    """Each test starts in an empty folder of its own (relative paths resolve nowhere)."""
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))


@pytest.fixture(autouse=True)
def _fmpy_logger_proxy():
    """fmpy's native logger proxy forwards every FMU's log messages to ONE process-wide Python
    callback: the last one given to fmpy (``simulate_fmu(logger=...)``,
    ``instantiate(callbacks=...)``). A test's own logger dies with the test, and the next FMU
    that logs through the proxy would call freed memory (a segfault, seen in the full suite
    only, depending on what the garbage collector reused). After each test the proxy points
    at auvcosim's dispatcher again, which lives as long as the process."""
    yield
    from collections import deque

    from auvcosim.cosim import fmilog

    _, env = fmilog.callbacks(deque())
    fmilog.forget(env)


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """Model name -> path of the freshly built FMU (see the module docstring)."""
    from auvcosim.export import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"), REPO / "fmu_src")


@pytest.fixture(scope="session")
def c_build(tmp_path_factory):
    """``(platforms, sanitize) -> {model: Path}``, each combination built once (see above)."""
    from auvcosim.export.c import C_SOURCES, build_c_fmus

    cache: dict[tuple[tuple[str, ...], bool], dict[str, Path]] = {}

    def build(platforms: tuple[str, ...] = ("linux64",),
              sanitize: bool = False) -> dict[str, Path]:
        key = (tuple(platforms), bool(sanitize))
        if key not in cache:
            if sanitize and shutil.which("gcc") is None:
                pytest.skip("sanitize builds need gcc")
            cache[key] = build_c_fmus(tmp_path_factory.mktemp("fmus-c"), tuple(C_SOURCES),
                                      platforms=key[0], sanitize=key[1],
                                      source_dir=REPO / "fmu_src" / "c")
        return cache[key]

    return build


#: Every platform the C build targets, for the tests of the cross-compiled binaries.
ALL_PLATFORMS = ("linux64", "win64", "darwin64")


@pytest.fixture(scope="session")
def c_fmus(c_build) -> dict[str, Path]:
    """Model name -> path of the freshly built C FMU (see the module docstring)."""
    return c_build()


@pytest.fixture(scope="session")
def system_with_fmus(built_fmus, tmp_path_factory) -> Path:
    """A copy of the committed ``ssp/`` folder with the freshly built FMUs in its
    ``resources/`` (where the SSD's sources point). Read it; copy it to change it."""
    folder = tmp_path_factory.mktemp("system")
    shutil.copytree(REPO / "ssp", folder, dirs_exist_ok=True)
    for fmu in built_fmus.values():
        shutil.copy(fmu, folder / "resources" / fmu.name)
    return folder
