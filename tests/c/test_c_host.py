"""A host with no Python runs the C FMUs (issue 10).

``tests/c_host/host.c`` is a small Gauss-Seidel co-simulation host in C. The test compiles it
with gcc, runs it under ``env -i`` (no Python, no ``PYTHONPATH``, no ``LD_LIBRARY_PATH``) on the
three C FMUs of the paper's loop, extracted from their ``.fmu``, with the SSD's connections and
parameter bindings, and compares its CSV with our master running the same C FMUs: within 1e-9.
It also checks what the FMU binaries link: libc and libm only.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from fmpy import read_model_description

from auvcosim.cosim.algorithm import dependency_order
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp.read import load_system

LOOP = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory")
STOP, STEP = 2.0, 1e-3

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("host") / "host"
    subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{_fmi_headers()}",
                    "-o", str(exe), str(REPO / "tests" / "c_host" / "host.c")], check=True)
    return exe


@pytest.fixture(scope="module")
def c_system(c_fmus, tmp_path_factory) -> Path:
    """A copy of ``ssp/`` with the C FMUs in ``resources/``."""
    folder = tmp_path_factory.mktemp("c_system")
    shutil.copytree(REPO / "ssp", folder, dirs_exist_ok=True)
    for model in LOOP:
        shutil.copy(c_fmus[model], folder / "resources" / c_fmus[model].name)
    return folder


def _needed(library: Path) -> set[str]:
    out = subprocess.run(["readelf", "-d", str(library)], capture_output=True, text=True,
                         check=True).stdout
    return {line.split("[")[1].rstrip("]") for line in out.splitlines() if "(NEEDED)" in line}


def _write_plan(spec, c_fmus: dict[str, Path], where: Path, *, stop: float = STOP,
                overrides: dict[str, dict[str, object]] | None = None,
                replay: int | None = None, platform: str = "linux64", suffix: str = ".so",
                host_path=str) -> tuple[Path, list[str]]:
    """The host's plan from the SSD: units in dependency order, parameters (the SSD's bindings,
    then ``overrides``: component -> name -> value), connections, the recorded outputs. The
    binaries are those of ``platform`` (with ``suffix``), named as ``host_path`` gives a path to
    the host (for Wine, a Windows path)."""

    class _Unit:
        def __init__(self, feedthrough: bool):
            self.feedthrough = feedthrough

    mds, units = {}, {}
    for name, comp in spec.components.items():
        md = read_model_description(str(c_fmus[comp.model]))
        mds[name] = md
        units[name] = _Unit(any(u.dependencies for u in md.outputs))
    order = dependency_order(units, spec.connections)
    index = {name: i for i, name in enumerate(order)}
    lines = [f"step {STEP!r}", f"stop {stop!r}"]
    if replay is not None:
        lines.append(f"replay {replay}")
    for name in order:
        comp, md = spec.components[name], mds[name]
        folder = where / name
        with zipfile.ZipFile(c_fmus[comp.model]) as z:
            z.extractall(folder)
        library = folder / "binaries" / platform / f"{md.coSimulation.modelIdentifier}{suffix}"
        lines.append(f"fmu {name} {host_path(library)} {md.guid} "
                     f"{(folder / 'resources').as_uri()}")
    for name in order:
        md = mds[name]
        vrs = {v.name: v for v in md.modelVariables}
        values = {**spec.components[name].parameters, **(overrides or {}).get(name, {})}
        for pname, value in values.items():
            v = vrs[pname]
            if v.type == "Real":
                lines.append(f"real {index[name]} {v.valueReference} {float(value)!r}")
            elif v.type == "Integer":
                lines.append(f"integer {index[name]} {v.valueReference} {int(value)}")
            else:
                lines.append(f"string {index[name]} {v.valueReference} {value}")
    for c in spec.connections:
        src = {v.name: v for v in mds[c.src].modelVariables}[c.src_var]
        dst = {v.name: v for v in mds[c.dst].modelVariables}[c.dst_var]
        lines.append(f"connect {index[c.src]} {src.valueReference} "
                     f"{index[c.dst]} {dst.valueReference}")
    columns = []
    for name in ("plant", "supervisor"):
        for v in mds[name].modelVariables:
            if v.causality == "output" and v.type == "Real":
                columns.append(f"{name}.{v.name}")
                lines.append(f"record {index[name]} {v.valueReference} {name}.{v.name}")
    plan = where / "plan.txt"
    plan.write_text("\n".join(lines) + "\n")
    return plan, columns


def test_c_fmus_link_only_libc_and_libm(c_fmus, tmp_path):
    for model in LOOP:
        with zipfile.ZipFile(c_fmus[model]) as z:
            z.extractall(tmp_path / model)
        (library,) = (tmp_path / model / "binaries" / "linux64").glob("*.so")
        needed = _needed(library)
        assert needed <= {"libc.so.6", "libm.so.6"}, (model, needed)


@pytest.mark.slow
def test_host_without_python_equals_our_master(host, c_fmus, c_system, tmp_path):
    spec = load_system(c_system)
    plan, columns = _write_plan(spec, c_fmus, tmp_path)
    out = tmp_path / "host.csv"
    proc = subprocess.run(["env", "-i", str(host), str(plan), str(out)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _needed(host) <= {"libc.so.6", "libm.so.6"}
    header = out.read_text().split("\n", 1)[0].split(",")
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    got = {name: table[:, i] for i, name in enumerate(header)}
    ours = simulate(c_system, RunOptions(engine="fmi", algorithm="gauss-seidel", stop_time=STOP,
                                         base_step=STEP))
    assert len(table) == len(ours.data) == round(STOP / STEP) + 1
    np.testing.assert_array_equal(got["time"], ours["time"])
    for col in columns:
        np.testing.assert_allclose(got[col], ours[col], rtol=0, atol=1e-9, err_msg=col)
    # the loop did something: the supervisor's force moved the vehicle off its start
    assert np.ptp(ours["plant.x"]) > 1.0


# ----------------------------------------------------------------- memory safety (ASan, UBSan)

_SANITIZER_REPORT = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:")
_SANITIZER_ENV = ["ASAN_OPTIONS=detect_leaks=1:halt_on_error=1:abort_on_error=0",
                  "UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1"]


@pytest.fixture(scope="module")
def sanitized(tmp_path_factory, c_build) -> tuple[Path, dict[str, Path]]:
    """The host and the three C FMUs compiled with the builder's sanitizers (SANITIZE_FLAGS:
    -fsanitize=address,undefined,float-cast-overflow)."""
    from auvcosim.export.c import SANITIZE_FLAGS

    where = tmp_path_factory.mktemp("asan")
    exe = where / "host"
    subprocess.run(["gcc", "-O1", *SANITIZE_FLAGS, f"-I{_fmi_headers()}", "-o", str(exe),
                    str(REPO / "tests" / "c_host" / "host.c")], check=True)
    fmus = c_build(sanitize=True)
    return exe, {m: fmus[m] for m in LOOP}


def _run_sanitized(exe: Path, plan: Path, out: Path) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(["env", "-i", *_SANITIZER_ENV, str(exe), str(plan), str(out)],
                          capture_output=True, text=True, timeout=300)
    for report in _SANITIZER_REPORT:
        assert report not in proc.stderr, proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_sanitized_loop_and_state_replay_report_nothing(sanitized, c_system, tmp_path):
    """The closed loop for 1 s, with every unit's FMU state serialized at 0.5 s, deserialized
    and set at the end, and the second half run again: bit for bit, and no sanitizer report
    (no leak either: the host frees every instance)."""
    exe, fmus = sanitized
    spec = load_system(c_system)
    plan, _ = _write_plan(spec, fmus, tmp_path, stop=1.0, replay=500)
    proc = _run_sanitized(exe, plan, tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len((tmp_path / "out.csv").read_text().splitlines()) == 1002


@pytest.mark.slow
@pytest.mark.parametrize(("component", "name", "value"), [
    ("plant", "h_int", -1.0),
    ("plant", "h_int", 1e-300),
    ("plant", "M11", 0.0),
    ("supervisor", "n_candidates", 0),
    ("supervisor", "Lambda1", -2.0),
    ("supervisor", "bank_file", "/nonexistent/bank.csv"),
    ("supervisor", "bank_file", "/"),
    ("trajectory", "omega", float("nan")),
])
def test_sanitized_bad_input_is_refused_cleanly(sanitized, c_system, tmp_path, component,
                                                name, value):
    """A bad parameter: the FMU refuses it with a message naming it (the host stops, exit 1),
    and neither the refusal nor freeing the instances afterwards gives a sanitizer report."""
    exe, fmus = sanitized
    spec = load_system(c_system)
    plan, _ = _write_plan(spec, fmus, tmp_path, stop=0.01,
                          overrides={component: {name: value}})
    proc = _run_sanitized(exe, plan, tmp_path / "out.csv")
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert name in proc.stderr, proc.stderr[-3000:]
