"""The C FMUs' binaries for other platforms are run, not only compiled (issue 24).

``tests/c_host/host.c`` (a portable C host: dlopen, or LoadLibrary on Windows) is cross-compiled
with zig and runs the paper's closed loop over the three C FMUs:

* for ``x86_64-windows-gnu``, under Wine (Debian ``wine64``), on the FMUs' ``win64`` DLLs;
* for ``aarch64-linux-gnu``, under qemu-user (Debian ``qemu-user`` and ``libc6-arm64-cross``),
  on their ``aarch64-linux`` shared libraries.

Each run's CSV equals the same host's run on ``linux64`` (built with gcc, run natively) within
1e-12 of each column's scale: most values bit for bit, the rest differing in the last bits where
the platforms' C libraries round sin, cos or exp differently. darwin binaries can be
compiled and checked (tests/c/test_c_scenarios.py) but not run here. The tests skip with a message
where ``wine``, ``qemu-aarch64`` or the aarch64 C library is absent (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from test_c_host import LOOP, _fmi_headers, _write_plan

from auvcosim.ssp.read import load_system

STOP = 1.0
AARCH64_ROOT = Path("/usr/aarch64-linux-gnu")


def _zig_host(target: str, out: Path) -> Path:
    r = subprocess.run([sys.executable, "-m", "ziglang", "cc", "-target", target, "-std=c99",
                        "-O2", "-Wall", "-Wextra", "-Werror", f"-I{_fmi_headers()}", "-o",
                        str(out), str(REPO / "tests" / "c_host" / "host.c"),
                        *(["-ldl"] if "linux" in target else [])],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def system(c_build, tmp_path_factory) -> tuple[object, dict[str, Path]]:
    """The paper's SSD and the loop's C FMUs with linux64, win64 and aarch64-linux binaries."""
    fmus = c_build(("linux64", "win64", "aarch64-linux"))
    return load_system(REPO / "ssp"), {m: fmus[m] for m in LOOP}


def _table(csv: Path) -> dict[str, np.ndarray]:
    header = csv.read_text().split("\n", 1)[0].strip().split(",")
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    return {name: table[:, i] for i, name in enumerate(header)}


@pytest.fixture(scope="module")
def linux64(system, tmp_path_factory) -> dict[str, np.ndarray]:
    """The native host (gcc) on the linux64 binaries: the reference run."""
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    where = tmp_path_factory.mktemp("linux64")
    exe = where / "host"
    subprocess.run(["gcc", "-std=c99", "-O2", f"-I{_fmi_headers()}", "-o", str(exe),
                    str(REPO / "tests" / "c_host" / "host.c"), "-ldl"], check=True)
    spec, fmus = system
    plan, _ = _write_plan(spec, fmus, where, stop=STOP)
    proc = subprocess.run([str(exe), str(plan), str(where / "out.csv")], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return _table(where / "out.csv")


def _compare(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> None:
    """Every column within 1e-12 of its own scale (max |value|): the platforms' C libraries
    round sin, cos and exp differently in the last bit, and a force that is a small difference
    of large terms (Tx ~ 1e2 from terms ~ 4e4) shows that at about 1e-12 relative to it."""
    assert list(got) == list(ref)
    assert len(ref["time"]) == round(STOP / 1e-3) + 1
    np.testing.assert_array_equal(got["time"], ref["time"])
    for name in ref:
        scale = max(1.0, float(np.max(np.abs(ref[name]))))
        np.testing.assert_allclose(got[name], ref[name], rtol=0, atol=1e-12 * scale,
                                   err_msg=name)
    assert np.ptp(ref["plant.x"]) > 0.5  # the loop did something


@pytest.mark.slow
def test_the_win64_binaries_run_under_wine(system, linux64, tmp_path):
    wine = shutil.which("wine") or shutil.which("wine64")
    if wine is None:
        pytest.skip("needs Wine (Debian package wine64; .ci/run installs it)")
    exe = _zig_host("x86_64-windows-gnu", tmp_path / "host.exe")
    spec, fmus = system
    plan, _ = _write_plan(spec, fmus, tmp_path, stop=STOP, platform="win64", suffix=".dll",
                          host_path=lambda p: "Z:" + str(p).replace("/", "\\"))
    env = {**os.environ, "WINEPREFIX": str(tmp_path / "wineprefix"), "WINEDEBUG": "-all",
           "WINEDLLOVERRIDES": "mscoree,mshtml="}
    proc = subprocess.run([wine, str(exe), "Z:" + str(plan).replace("/", "\\"),
                           "Z:" + str(tmp_path / "out.csv").replace("/", "\\")],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, (proc.stdout[-1000:], proc.stderr[-2000:])
    _compare(_table(tmp_path / "out.csv"), linux64)


@pytest.mark.slow
def test_the_aarch64_binaries_run_under_qemu(system, linux64, tmp_path):
    qemu = shutil.which("qemu-aarch64")
    if qemu is None or not (AARCH64_ROOT / "lib").is_dir():
        pytest.skip("needs qemu-user and libc6-arm64-cross (Debian; .ci/run installs them)")
    exe = _zig_host("aarch64-linux-gnu.2.17", tmp_path / "host")
    spec, fmus = system
    plan, _ = _write_plan(spec, fmus, tmp_path, stop=STOP, platform="aarch64-linux")
    proc = subprocess.run([qemu, "-L", str(AARCH64_ROOT), str(exe), str(plan),
                           str(tmp_path / "out.csv")], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _compare(_table(tmp_path / "out.csv"), linux64)
