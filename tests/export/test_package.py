"""The distributions: the sdist holds what its tests need, the wheel is self-sufficient.

``python -m build`` makes the sdist from a copy of this checkout and the wheel from that sdist
(offline: ``--no-isolation``, with the setuptools of this environment). The wheel goes into a
fresh venv (``--no-deps``; its dependencies come from this environment's site-packages, added
as a plain path so that this checkout's own editable install stays out), and the commands run
from an empty folder outside the repository, with no SYSTEM and no source folder given: what a
user who ran ``pip install auvcosim`` has. Their results are checked against the native engine
of this checkout (the same cores in the same order: equal bit for bit).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from email.parser import Parser
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
import pytest

from auvcosim import __version__
from auvcosim.results.summary import read_csv
from auvcosim.scenarios.catalogue import DEFAULT_FILE, NOMINAL_VARIANT
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow

#: Not part of a checkout's content (outputs, caches, environments).
_SKIP = ("build", "dist", ".venv", ".git", "__pycache__", "*.egg-info", ".pytest_cache",
         ".ruff_cache", ".mypy_cache", "*.pyc", "*.fmu")


def _tracked(folder: str) -> set[str]:
    """The files of ``folder`` in this checkout (no outputs or caches), relative to it."""
    return {p.relative_to(REPO).as_posix() for p in (REPO / folder).rglob("*")
            if p.is_file() and not any(fnmatch(part, pat) for part in
                                       p.relative_to(REPO).parts for pat in _SKIP)}


@pytest.fixture(scope="module")
def dists(tmp_path_factory) -> tuple[Path, Path]:
    """(sdist, wheel), the wheel built from the sdist."""
    tmp = tmp_path_factory.mktemp("dist")
    src = tmp / "checkout"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(*_SKIP))
    proc = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir",
                           str(tmp / "dist"), str(src)], capture_output=True, text=True,
                          timeout=600, env=_env())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (sdist,) = (tmp / "dist").glob("auvcosim-*.tar.gz")
    (wheel,) = (tmp / "dist").glob("auvcosim-*.whl")
    return sdist, wheel


def _env() -> dict[str, str]:
    """This environment without a PYTHONPATH (no checkout on the path)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


@pytest.fixture(scope="module")
def venv(dists, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; returns its bin folder."""
    root = tmp_path_factory.mktemp("venv") / "v"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True,
                   timeout=120)
    python = root / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; "
                              "print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    # a plain path line: the shared packages, without the .pth files (editable installs) there
    Path(purelib, "shared_site_packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                           "--quiet", "--no-deps", "--no-index", str(dists[1])],
                          capture_output=True, text=True, timeout=300, env=_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root / "bin"


def test_the_sdist_holds_what_its_tests_need(dists):
    with tarfile.open(dists[0]) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    for folder in ("tests", "fmu_src", "ssp", "src", "benchmarks"):
        missing = _tracked(folder) - names
        assert not missing, f"not in the sdist: {sorted(missing)[:10]}"
    for top in ("pyproject.toml", "setup.py", "build_fmus.py", "Makefile", "README.md",
                "LICENSE", "CHANGELOG.md", "CITATION.cff"):
        assert top in names, top
    assert "tests/conftest.py" in names and "tests/c_host/host.c" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


def test_the_wheel_carries_the_sources_and_the_system_as_package_data(dists):
    with zipfile.ZipFile(dists[1]) as z:
        names = set(z.namelist())
        for folder in ("fmu_src", "ssp"):
            for rel in _tracked(folder):
                member = f"auvcosim/data/{rel}"
                assert member in names, member
                assert z.read(member) == (REPO / rel).read_bytes(), member
        (meta_name,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        meta = Parser().parsestr(z.read(meta_name).decode())
    modules = {p.relative_to(REPO / "src").as_posix() for p in (REPO / "src").rglob("*.py")}
    assert modules <= names
    assert not [n for n in names if n.startswith("tests/") or "/tests/" in n]
    assert meta["Version"] == __version__
    core = [r for r in meta.get_all("Requires-Dist") if "extra ==" not in r]
    for heavy in ("ziglang", "dask", "pyarrow"):
        assert not [r for r in core if r.startswith(heavy)], heavy
    assert {"c", "campaign", "all", "test"} <= set(meta.get_all("Provides-Extra"))
    assert meta["License-Expression"] == "MIT" and meta.get_all("Project-URL")


def _run(bin_dir: Path, cwd: Path, *args: str, timeout: float = 600) -> str:
    proc = subprocess.run([str(bin_dir / "auvcosim"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=_env())
    assert proc.returncode == 0, (args, proc.stderr[-3000:])
    return proc.stdout


def test_the_installed_wheel_works_from_an_empty_folder(venv, tmp_path):
    """build-fmus (both kinds, linux64), pack, simulate, verify and variants, none given a
    SYSTEM or a source folder; the runs equal the native engine of this checkout."""
    where = subprocess.run([str(venv / "python"), "-c", "import auvcosim.packaged as p; "
                            "print(p.system()); print(p.fmu_sources())"], cwd=tmp_path,
                           capture_output=True, text=True, check=True, env=_env()).stdout
    assert all(Path(line).is_relative_to(venv.parent) for line in where.split()), where
    built = _run(venv, tmp_path, "build-fmus", "--platform", "linux64", "--out", "fmus")
    assert len(built.split()) == 12
    with zipfile.ZipFile(tmp_path / "fmus-c" / "AuvPlant.fmu") as z:
        assert [n for n in z.namelist() if n.startswith("binaries/")] == \
            ["binaries/linux64/AuvPlant.so"]
    _run(venv, tmp_path, "pack", "--fmu-dir", "fmus", "--out", "python.ssp")
    _run(venv, tmp_path, "pack", "--fmu-dir", "fmus-c", "--out", "c.ssp")
    native = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=1.0)).data
    for kind in ("python", "c"):
        _run(venv, tmp_path, "simulate", f"{kind}.ssp", "--stop-time", "1", "--quiet",
             "--output-file", f"{kind}.csv")
        got = read_csv(tmp_path / f"{kind}.csv")
        for name in ("plant.x", "plant.psi", "supervisor.Tx", "supervisor.selected"):
            np.testing.assert_array_equal(got[name], native[name], err_msg=f"{kind} {name}")
    _run(venv, tmp_path, "verify", "--stop-time", "2", "--output-dir", "verify")
    report = json.loads((tmp_path / "verify" / "verification.json").read_text())
    assert report["exit_code"] == 0
    listed = [line.split(":")[0] for line in _run(venv, tmp_path, "variants").splitlines()]
    assert sorted(listed) == sorted(NOMINAL_VARIANT if p.name == DEFAULT_FILE else p.stem
                                    for p in (REPO / "ssp").glob("*.ssd"))
    assert sorted(p.name for p in tmp_path.iterdir()) == \
        ["c.csv", "c.ssp", "fmus", "fmus-c", "python.csv", "python.ssp", "verify"]
