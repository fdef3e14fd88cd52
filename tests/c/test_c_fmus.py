"""The C FMUs' shared FMI 2.0 layer, the C plant and trajectory (CS and ME), and the C build.

References are independent of the C code: the pythonfmu FMUs (the numpy cores, a second
implementation), ``scipy.integrate.solve_ivp`` on the paper's equation written out here,
fmpy's and fmu-manipulation-toolbox's checkers, the FMI 2.0 header's function list and the
binary formats themselves (``tests/binfmt.py``).

Co-Simulation agreement with the pythonfmu FMUs is asserted **bit for bit**: the C code does the
numpy cores' IEEE operations in the same order, compiled with ``-ffp-contract=off`` for an
explicit x86-64 target (no FMA contraction), and ``sin``/``cos`` come from the same libm.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import read_model_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import binfmt  # noqa: E402

from auvcosim.errors import BuildError  # noqa: E402
from auvcosim.export.c import build_c_fmus  # noqa: E402
from auvcosim.model.parameters import NOMINAL  # noqa: E402
from auvcosim.model.plant import MAX_SUBSTEPS  # noqa: E402
from auvcosim.model.variables import DOF, INTERFACES, PLANT  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
OWN = ("AuvPlant", "ReferenceTrajectory")


@pytest.fixture(scope="module")
def cross(c_build):
    """The C FMUs with binaries for linux64, win64 and darwin64 (the session's one build)."""
    from conftest import ALL_PLATFORMS

    return c_build(ALL_PLATFORMS)


def _fmi2_functions() -> set[str]:
    """Every function of the FMI 2.0 standard, from fmpy's copy of fmi2Functions.h."""
    text = (Path(fmpy.__file__).parent / "c-code" / "fmi2Functions.h").read_text()
    return set(re.findall(r"FMI2_Export\s+fmi2\w+TYPE\s+(fmi2\w+);", text))


class Log:
    """An fmpy logger callback that keeps (status, message)."""

    def __init__(self):
        self.records: list[tuple[int, str]] = []

    def __call__(self, env, name, status, category, message):
        self.records.append((status, message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, m in self.records)


def _callbacks(log: Log):
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = defaultCallbacks.allocateMemory
    cb.freeMemory = defaultCallbacks.freeMemory
    return cb


class Unit:
    """One FMU instance through fmpy's FMI 2.0 classes, with a logger."""

    def __init__(self, fmu: Path, unzip: Path, name: str = "u", me: bool = False,
                 params: dict | None = None, stop: float | None = None, init: bool = True):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = Log()
        self._cb = _callbacks(self.log)  # kept alive with the instance
        cls = FMU2Model if me else FMU2Slave
        iface = self.md.modelExchange if me else self.md.coSimulation
        self.fmu = cls(guid=self.md.guid, unzipDirectory=str(unzip),
                       modelIdentifier=iface.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=False)
        self.fmu.setupExperiment(startTime=0.0, stopTime=stop)
        self.time = 0.0
        for k, v in (params or {}).items():
            self.set(k, v)
        if init:
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()

    def set(self, name, value):
        self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, names):
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def step(self, h):
        self.fmu.doStep(self.time, h)
        self.time += h

    def free(self):
        self.fmu.freeInstance()


@pytest.fixture(scope="module")
def unzipped(c_fmus, tmp_path_factory):
    """Model -> extracted folder of the session's C FMU."""
    root = tmp_path_factory.mktemp("unzipped")
    return {m: Path(fmpy.extract(str(p), str(root / m))) for m, p in c_fmus.items() if m in OWN}


def _plant_input() -> np.ndarray:
    t = np.arange(0.0, 2.0 + 1e-9, 0.01)
    names = [v.name for v in PLANT.inputs]
    sig = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    sig["time"] = t
    sig["Tx"] = 60.0 * np.sin(2.0 * t)
    sig["Ty"] = -40.0 + 10.0 * t
    sig["Tz"] = 25.0 * np.cos(t)
    sig["Tpsi"] = 4.0 * np.sin(5.0 * t)
    sig["TEx"] = 3.0 * np.cos(7.0 * t)
    sig["TEpsi"] = -0.5
    sig["vc_x"] = 0.3
    sig["vc_y"] = -0.2 * t
    return sig


# ----------------------------------------------------------------- agreement with pythonfmu


@pytest.mark.parametrize("params", [
    {},
    {"T_max_x": 30.0, "T_max_y": 25.0, "h_int": 0.003, "change_time": 1.005,
     "M11_after": 300.0, "D22_after": 200.0, "x_dot0": 0.4, "psi0": -1.0},
    # changed from the start: the start acceleration is the changed plant's too
    {"change_time": 0.0, "M11_after": 300.0, "D11_after": 40.0, "x_dot0": 2.0},
], ids=["nominal", "saturated-changing", "changed-at-start"])
def test_c_plant_equals_the_pythonfmu_plant_bit_for_bit(c_fmus, built_fmus, params):
    sig = _plant_input()
    runs = [fmpy.simulate_fmu(str(f["AuvPlant"]), stop_time=2.0, output_interval=0.01,
                              input=sig, start_values=params) for f in (c_fmus, built_fmus)]
    c, py = runs
    assert c.dtype.names == py.dtype.names and len(c) == 201
    for name in c.dtype.names:
        np.testing.assert_array_equal(c[name], py[name], err_msg=name)
    if "T_max_x" in params:  # the case exercised saturation and the change
        assert np.max(np.abs(c["Tx_applied"])) == 30.0
        assert not np.array_equal(c["Tx_applied"], np.interp(c["time"], sig["time"], sig["Tx"]))
    if params.get("change_time") == 0.0:  # the changed plant from the first row on
        v = params["x_dot0"]
        assert c["x_ddot"][0] == -params["D11_after"] * abs(v) * v / params["M11_after"]


@pytest.mark.parametrize("params", [{}, {"radius": 3.5, "omega": -0.7, "x_center": 2.0,
                                         "y_center": -1.0, "depth": 4.0, "heading": 0.25}])
def test_c_trajectory_equals_the_pythonfmu_trajectory_bit_for_bit(c_fmus, built_fmus, params):
    c, py = (fmpy.simulate_fmu(str(f["ReferenceTrajectory"]), stop_time=7.0, output_interval=0.05,
                               start_values=params) for f in (c_fmus, built_fmus))
    for name in c.dtype.names:
        np.testing.assert_array_equal(c[name], py[name], err_msg=name)
    p = {"radius": 10.0, "omega": 1.0, "x_center": 0.0, "y_center": 0.0, **params}
    t = c["time"]
    np.testing.assert_allclose(c["x_des"], p["x_center"] + p["radius"] * np.sin(p["omega"] * t),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["y_des_ddot"], -p["radius"] * p["omega"] ** 2
                               * np.cos(p["omega"] * t), rtol=0, atol=1e-12)


def test_variables_and_value_references_are_those_of_the_pythonfmu_fmus(c_fmus, built_fmus):
    for model, path in c_fmus.items():
        c = read_model_description(str(path))
        py = read_model_description(str(built_fmus[model]))
        key = [(v.name, v.valueReference, v.causality, v.type, v.variability, v.unit)
               for v in c.modelVariables]
        assert key == [(v.name, v.valueReference, v.causality, v.type, v.variability, v.unit)
                       for v in py.modelVariables], model
        assert [v.valueReference for v in c.modelVariables] == list(range(len(key)))


def test_generated_start_values_are_exact_and_max_substeps_is_the_cores(unzipped):
    for model, folder in unzipped.items():
        text = (folder / "sources" / "variables.h").read_text()
        rows = re.findall(r'\{"(\w+)", VAR_(\w+), VAR_\w+, ([^,]+), (-?\d+), ', text)
        itf = INTERFACES[model]
        assert [r[0] for r in rows] == [v.name for v in itf.variables]
        for (name, typ, real, integer), v in zip(rows, itf.variables, strict=True):
            if typ == "REAL" and v.start is not None:
                assert float(real) == v.start, name
            if typ == "INTEGER":
                assert int(integer) == v.start, name
    plant_h = (unzipped["AuvPlant"] / "sources" / "variables.h").read_text()
    assert re.search(r"#define MAX_SUBSTEPS (\d+)", plant_h).group(1) == str(MAX_SUBSTEPS)


# ------------------------------------------------------------------------- Model Exchange


def _auv_rhs(T, TE, vc, m, d):
    """The paper's eq. 4/35/36 with a current: M eta_dd + D |eta_d - v_c| (eta_d - v_c) = T + TE."""
    T, TE, vc, m, d = map(np.asarray, (T, TE, vc, m, d))

    def f(t, x):
        v = x[4:]
        r = v - vc
        return np.concatenate([v, (T + TE - d * np.abs(r) * r) / m])
    return f


@pytest.mark.parametrize("change", [False, True], ids=["constant", "changing-at-1.3s"])
def test_me_plant_under_cvode_matches_solve_ivp(c_fmus, change):
    forces = {"Tx": 120.0, "Ty": -80.0, "Tz": 40.0, "Tpsi": 6.0, "TEx": -5.0, "TEpsi": 1.0,
              "vc_x": 0.25, "vc_z": -0.1}
    params = {"M11": 215.0, "D11": 70.0, "M22": 265.0, "D22": 100.0, "M33": 265.0, "D33": 100.0,
              "M44": 80.0, "D44": 50.0}
    after = {"M11_after": 400.0, "D11_after": 30.0, "D44_after": 90.0}
    start = {**forces, **params, **({"change_time": 1.3, **after} if change else {})}
    res = fmpy.simulate_fmu(str(c_fmus["AuvPlant"]), fmi_type="ModelExchange", solver="CVode",
                            relative_tolerance=1e-10, stop_time=3.0, output_interval=0.05,
                            start_values=start)
    T = [forces.get(f"T{d}", 0.0) for d in DOF]
    TE = [forces.get(f"TE{d}", 0.0) for d in DOF]
    vc = [forces.get("vc_x", 0.0), 0.0, forces.get("vc_z", 0.0), 0.0]

    def md(p):
        return ([p[f"M{i}{i}"] for i in range(1, 5)], [p[f"D{i}{i}"] for i in range(1, 5)])

    x0 = [1.0, 1.0, 0.5, 0.1, 0.0, 0.0, 0.0, 0.0]
    t = res["time"]
    names = list(DOF) + [f"{d}_dot" for d in DOF]
    got = np.column_stack([res[n] for n in names])
    # from change_time on: the *_after parameters (their defaults are the nominal plant)
    changed = {**NOMINAL, **{k.removesuffix("_after"): v for k, v in after.items()}}
    pieces = [(0.0, 1.3, params), (1.3, 3.0, changed)] if change else [(0.0, 3.0, params)]
    x = np.array(x0)
    for a, b, p in pieces:
        sel = (t >= a) & (t <= b)
        if change and a == 0.0:
            sel &= t < 1.3  # fmpy records the event instant twice; take the later from the 2nd
        sol = solve_ivp(_auv_rhs(T, TE, vc, *md(p)), (a, b), x, method="DOP853", rtol=1e-12,
                        atol=1e-12, dense_output=True)
        np.testing.assert_allclose(got[sel], sol.sol(t[sel]).T, rtol=0, atol=1e-6)
        x = sol.y[:, -1]
    # the acceleration outputs are the right-hand side at the recorded state (feedthrough)
    last = pieces[-1][2]
    sel = t > pieces[-1][0] + 1e-9
    m, d = md(last)
    for i, dof in enumerate(DOF):
        r = res[f"{dof}_dot"][sel] - vc[i]
        np.testing.assert_allclose(res[f"{dof}_ddot"][sel],
                                   (T[i] + TE[i] - d[i] * np.abs(r) * r) / m[i], rtol=1e-12,
                                   atol=1e-12)


def test_me_model_structure_declares_states_derivatives_and_feedthrough(c_fmus):
    md = read_model_description(str(c_fmus["AuvPlant"]))
    assert md.modelExchange is not None and md.coSimulation is not None
    by_name = {v.name: v for v in md.modelVariables}
    assert [u.variable.name for u in md.derivatives] == \
        [f"{d}_dot" for d in DOF] + [f"{d}_ddot" for d in DOF]
    for d in DOF:
        assert by_name[f"{d}_dot"].derivative is by_name[d]
        assert by_name[f"{d}_ddot"].derivative is by_name[f"{d}_dot"]
    # the outputs depend on the inputs in ME only: undeclared ("every known") in Outputs, the
    # acceleration's exact dependencies in Derivatives, those at initialization exactly too
    assert [u.variable.name for u in md.outputs] == [v.name for v in PLANT.outputs]
    assert all(u.dependencies is None for u in md.outputs)
    derivatives = {u.variable.name: {v.name for v in u.dependencies} for u in md.derivatives}
    initial = {u.variable.name: {v.name for v in u.dependencies} for u in md.initialUnknowns}
    parameters = {v.name for v in PLANT.parameters}
    for d in DOF:
        expected = {f"{d}_dot", f"T{d}", f"TE{d}"} | ({f"vc_{d}"} if d != "psi" else set())
        assert derivatives[f"{d}_ddot"] == expected
        assert derivatives[f"{d}_dot"] == {f"{d}_dot"}
        assert initial[f"{d}_ddot"] == (expected - {f"{d}_dot"}) | parameters
        assert initial[f"T{d}_applied"] == {f"T{d}"} | parameters
        assert initial[d] == parameters
    traj = read_model_description(str(c_fmus["ReferenceTrajectory"]))
    assert traj.modelExchange is not None and not traj.derivatives
    for m in ("AuvPlant", "ReferenceTrajectory"):
        root = ET.fromstring(zipfile.ZipFile(c_fmus[m]).read("modelDescription.xml"))
        for iface in ("ModelExchange", "CoSimulation"):
            files = [f.get("name") for f in root.find(iface).find("SourceFiles")]
            # the layer, the model file and its generated parameter checks
            assert files == ["fmi2.c", {"AuvPlant": "plant.c"}.get(m, "trajectory.c"),
                             "checks.c"]


def test_me_time_event_at_change_time(c_fmus, unzipped):
    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], me=True,
             params={"change_time": 0.5, "M11_after": 50.0, "Tx": 10.0})
    info = u.fmu.newDiscreteStates()
    assert info[4] and info[5] == 0.5  # nextEventTimeDefined, nextEventTime
    u.fmu.enterContinuousTimeMode()
    dx = (ctypes.c_double * 8)()
    u.fmu.getDerivatives(dx, 8)
    assert dx[4] == 10.0 / NOMINAL["M11"]  # M11 before the change (at rest: no damping)
    u.fmu.setTime(0.5)
    u.fmu.enterEventMode()
    info = u.fmu.newDiscreteStates()
    assert not info[4]  # no further event
    u.fmu.getDerivatives(dx, 8)
    assert dx[4] == 10.0 / 50.0
    u.free()


# ------------------------------------------------------------------------------ compliance


def test_fmpy_validate_is_clean_for_every_c_fmu(c_fmus):
    for model, path in c_fmus.items():
        assert validate_fmu(str(path)) == [], model


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("fmutool") is None
                    and not (Path(sys.executable).parent / "fmutool").exists(),
                    reason="fmu-manipulation-toolbox is not installed")
def test_fmutool_check_is_clean_for_every_c_fmu(c_fmus):
    exe = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    for path in c_fmus.values():
        proc = subprocess.run([exe, "-input", str(path), "-check"], capture_output=True,
                              text=True, timeout=120)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0, out
        assert "seems to be compliant with FMI-2.0" in out, out
        assert "No semantic error" in out, out
        assert not re.search(r"\b(ERROR|WARNING)\b", out), out


def test_linux_binaries_need_only_libc_and_libm_and_export_only_fmi2(c_fmus):
    functions = _fmi2_functions()
    assert len(functions) == 44  # 25 common + 9 Co-Simulation + 10 Model Exchange
    for model, path in c_fmus.items():
        data = zipfile.ZipFile(path).read(f"binaries/linux64/{model}.so")
        assert set(binfmt.elf_needed(data)) <= {"libc.so.6", "libm.so.6"}, model
        assert binfmt.elf_exports(data) == functions, model


@pytest.mark.slow
def test_cross_compiled_binaries_export_every_fmi2_function(cross):
    functions = _fmi2_functions()
    linker = {"__dso_handle", "_mh_dylib_header"}  # the linker puts these in every dylib
    for model, path in cross.items():
        z = zipfile.ZipFile(path)
        dll = z.read(f"binaries/win64/{model}.dll")
        assert binfmt.pe_exports(dll) == functions, model
        dylib = z.read(f"binaries/darwin64/{model}.dylib")
        exported = binfmt.macho_exports(dylib)
        assert functions <= exported and exported - functions <= linker, model
        assert dll[:2] == b"MZ" and dylib[:4] == b"\xcf\xfa\xed\xfe"
        # what they load: the Windows kernel and Universal C Runtime; macOS's libSystem
        imports = binfmt.pe_imports(dll)
        assert "KERNEL32.dll" in imports, imports
        assert all(d == "KERNEL32.dll" or d.startswith("api-ms-win-crt-") for d in imports)
        assert binfmt.macho_dylibs(dylib) == ["/usr/lib/libSystem.B.dylib"]


@pytest.mark.slow
def test_builds_are_reproducible(cross, tmp_path):
    again = build_c_fmus(tmp_path, OWN, platforms=("linux64", "win64", "darwin64"))
    for model in OWN:
        assert again[model].read_bytes() == cross[model].read_bytes(), model


@pytest.mark.slow
def test_source_fmu_compiles_with_fmpy_and_runs(c_fmus, tmp_path, monkeypatch):
    from fmpy.build import build_platform_binary

    # fmpy compiles with CMake: the one the test extra installs beside this interpreter
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    assert shutil.which("cmake"), "cmake (the test extra's) is not installed"
    sig = _plant_input()
    for model in OWN:
        folder = Path(fmpy.extract(str(c_fmus[model]), str(tmp_path / model)))
        shutil.rmtree(folder / "binaries")
        build = tmp_path / f"build-{model}"  # fmpy's own temporary folder would leak
        build.mkdir()
        build_platform_binary(folder, build_dir=build)
        assert (folder / "binaries" / "linux64" / f"{model}.so").is_file()
        kw = {"input": sig} if model == "AuvPlant" else {}
        compiled = fmpy.simulate_fmu(str(folder), stop_time=2.0, output_interval=0.01, **kw)
        ours = fmpy.simulate_fmu(str(c_fmus[model]), stop_time=2.0, output_interval=0.01, **kw)
        for name in ours.dtype.names:  # another compiler and -O3: same operations, 1e-12
            np.testing.assert_allclose(compiled[name], ours[name], rtol=1e-12, atol=1e-12)


def test_a_compiler_error_is_a_build_error_naming_the_model(tmp_path):
    src = tmp_path / "c"
    shutil.copytree(REPO / "fmu_src" / "c", src)
    (src / "trajectory.c").write_text("int broken(void) { return undeclared_thing; }\n")
    with pytest.raises(BuildError, match=r"ReferenceTrajectory.*error.*undeclared_thing"):
        build_c_fmus(tmp_path / "out", ("ReferenceTrajectory",), platforms=("linux64",),
                     source_dir=src)


# ------------------------------------------------------------------------------- the layer


def test_fmu_state_round_trip_is_exact(c_fmus, unzipped):
    params = {"T_max_y": 20.0, "change_time": 0.37}
    a = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "a", params=params)
    outs = [v.name for v in PLANT.outputs]

    def run(u, n):
        rows = []
        for k in range(n):
            u.set("Tx", 50.0 * math.sin(0.1 * k))
            u.set("Ty", -30.0)
            u.step(0.01)
            rows.append(u.get(outs))
        return np.array(rows)

    run(a, 20)
    state = a.fmu.getFMUstate()
    t_saved = a.time
    first = run(a, 40)
    a.fmu.setFMUstate(state)
    a.time = t_saved
    np.testing.assert_array_equal(run(a, 40), first)
    # serialized into a fresh instance of the same FMU: the same continuation
    a.fmu.setFMUstate(state)
    blob = a.fmu.serializeFMUstate(state)
    b = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "b", init=False)
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.time = t_saved
    np.testing.assert_array_equal(run(b, 40), first)
    # a corrupt or truncated state is refused, the instance unchanged
    for bad in (blob[:-3], b"XXXXXXXX" + bytes(blob[8:])):
        with pytest.raises(FMICallException) as exc:
            b.fmu.deSerializeFMUstate(bad)
        assert exc.value.status == 3
    assert "not a state of this FMU" in b.log.text() or "corrupt" in b.log.text()
    a.fmu.freeFMUstate(state)
    a.free()
    b.free()


def test_two_instances_in_one_process_are_independent(c_fmus, unzipped):
    outs = [v.name for v in PLANT.outputs]
    alone = []
    for force in (80.0, -20.0):
        u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "alone")
        u.set("Tx", force)
        rows = []
        for _ in range(30):
            u.step(0.01)
            rows.append(u.get(outs))
        alone.append(np.array(rows))
        u.free()
    a = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "a")
    b = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "b")
    a.set("Tx", 80.0)
    b.set("Tx", -20.0)
    ra, rb = [], []
    for _ in range(30):
        a.step(0.01)
        b.step(0.01)
        ra.append(a.get(outs))
        rb.append(b.get(outs))
    np.testing.assert_array_equal(np.array(ra), alone[0])
    np.testing.assert_array_equal(np.array(rb), alone[1])
    a.free()
    b.free()


PLANT_BAD = [("M11", -1.0), ("D33", 0.0), ("h_int", 0.0), ("x0", math.nan),
             ("psi_dot0", math.inf), ("T_max_y", -1.0), ("change_time", math.nan),
             ("D44_after", -2.0)]
TRAJECTORY_BAD = [("radius", 0.0), ("omega", math.nan), ("depth", -math.inf)]


@pytest.mark.parametrize("model,name,value",
                         [("AuvPlant", n, v) for n, v in PLANT_BAD]
                         + [("ReferenceTrajectory", n, v) for n, v in TRAJECTORY_BAD])
def test_a_bad_parameter_is_fmi2Error_naming_it(c_fmus, model, name, value):
    log = Log()
    with pytest.raises(FMICallException) as exc:
        fmpy.simulate_fmu(str(c_fmus[model]), stop_time=0.1, start_values={name: value},
                          logger=log)
    assert exc.value.function == "fmi2ExitInitializationMode"
    assert exc.value.status == 3  # fmi2Error, not fmi2Fatal
    errors = [m for s, m in log.records if s == 3]
    assert len(errors) == 1 and f"parameter {name}" in errors[0], log.records


def _discarded(u: Unit, call, match: str):
    before = u.get(["x", "x_dot", "x_ddot"])
    with pytest.raises(FMICallException) as exc:
        call()
    assert exc.value.status == 2, exc.value  # fmi2Discard
    assert re.search(match, u.log.records[-1][1]), u.log.records[-1]
    np.testing.assert_array_equal(u.get(["x", "x_dot", "x_ddot"]), before)


def test_bad_steps_are_discarded_and_the_state_kept(c_fmus, unzipped):
    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], params={"Tx": 10.0}, stop=1.0)
    ref = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "ref", params={"Tx": 10.0})
    u.step(0.5)
    ref.step(0.5)
    _discarded(u, lambda: u.fmu.doStep(0.5, 0.0), r"step size h = 0 must be > 0")
    _discarded(u, lambda: u.fmu.doStep(0.5, -0.1), r"step size h = -0.1 must be > 0")
    _discarded(u, lambda: u.fmu.doStep(0.4, 0.1), r"step from t = 0.4.* the FMU is at t = 0.5")
    _discarded(u, lambda: u.fmu.doStep(0.5, 0.6), r"past the stop time 1")
    u.set("Ty", math.nan)
    _discarded(u, lambda: u.fmu.doStep(0.5, 0.1), r"non-finite input Ty")
    u.set("Ty", 0.0)
    u.fmu.doStep(0.5 + 1e-12, 0.5)  # within the tolerance of the communication point
    ref.step(0.5)
    np.testing.assert_array_equal(u.get(["x", "x_dot"]), ref.get(["x", "x_dot"]))
    u.free()
    ref.free()


def test_status_queries_after_a_discarded_step(c_fmus, unzipped):
    """After a discarded step a host may ask for the status (FMI 2.0 section 4.2.3): the last
    successful time is the one before the step; what the FMU cannot tell (it never returns
    fmi2Pending) is fmi2Discard, not fmi2Error (which would mean a broken instance)."""
    from fmpy.fmi2 import fmi2Real, fmi2Status

    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], params={"Tx": 10.0}, stop=1.0)
    u.step(0.5)
    _discarded(u, lambda: u.fmu.doStep(0.5, 0.0), r"step size h = 0 must be > 0")
    last = fmi2Real()
    assert u.fmu.dll.fmi2GetRealStatus(u.fmu.component, 2, ctypes.byref(last)) == 0
    assert last.value == 0.5  # fmi2LastSuccessfulTime
    status = fmi2Status()
    assert u.fmu.dll.fmi2GetStatus(u.fmu.component, 0, ctypes.byref(status)) == 2
    assert "not available" in u.log.records[-1][1]
    u.step(0.5)  # the instance is fine
    u.free()


def test_a_step_that_would_commit_a_non_finite_state_is_discarded(c_fmus, unzipped):
    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], params={"Tx": 1e308, "TEx": 1e308})
    _discarded(u, lambda: u.fmu.doStep(0.0, 0.01), r"state became non-finite")
    u.free()


def test_too_many_substeps_are_discarded_naming_h_int(c_fmus, unzipped):
    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], params={"h_int": 1e-6})
    u.step(0.1)  # 1e5 RK4 steps: the limit
    _discarded(u, lambda: u.fmu.doStep(0.1, 0.2), rf"h_int = 1e-06 .*limit of {MAX_SUBSTEPS}")
    u.free()


def test_setting_an_output_or_an_unknown_reference_is_fmi2Error(c_fmus, unzipped):
    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"])
    with pytest.raises(FMICallException) as exc:
        u.set("x", 1.0)
    assert exc.value.status == 3 and "x is an output" in u.log.records[-1][1]
    with pytest.raises(FMICallException) as exc:
        u.fmu.getReal([10_000])
    assert exc.value.status == 3 and "unknown value reference 10000" in u.log.records[-1][1]
    with pytest.raises(FMICallException) as exc:
        u.fmu.setReal([u.vr["M11"]], [1.0])  # a fixed parameter after initialization
    assert exc.value.status == 3 and "M11" in u.log.records[-1][1]
    u.free()


def test_a_wrong_guid_is_refused_at_instantiate(c_fmus, unzipped):
    md = read_model_description(str(c_fmus["AuvPlant"]))
    log = Log()
    cb = _callbacks(log)
    fmu = FMU2Slave(guid="{not-the-guid}", unzipDirectory=str(unzipped["AuvPlant"]),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="g")
    with pytest.raises(Exception, match="(?i)instantiate"):
        fmu.instantiate(callbacks=cb)
    assert "guid {not-the-guid} does not match" in log.text()


def test_me_non_finite_input_is_discarded_naming_it(c_fmus, unzipped):
    u = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], me=True)
    with pytest.raises(FMICallException) as exc:
        u.set("TEz", math.nan)
    assert exc.value.status == 2 and "non-finite input TEz" in u.log.records[-1][1]
    u.free()


def test_me_trajectory_is_the_circle_at_the_solver_times(c_fmus):
    res = fmpy.simulate_fmu(str(c_fmus["ReferenceTrajectory"]), fmi_type="ModelExchange",
                            stop_time=4.0, output_interval=0.1, start_values={"omega": 0.5})
    t = res["time"]
    np.testing.assert_allclose(res["x_des"], 10.0 * np.sin(0.5 * t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["y_des_dot"], -10.0 * 0.5 * np.sin(0.5 * t), rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(res["psi_des"], math.pi / 3)


def test_a_sanitize_build_is_linux64_only_and_links_the_sanitizers(c_build):
    if shutil.which("gcc") is None:
        pytest.skip("sanitize builds need gcc")
    fmu = c_build(sanitize=True)["ReferenceTrajectory"]
    z = zipfile.ZipFile(fmu)
    binaries = [n for n in z.namelist() if n.startswith("binaries/")]
    assert binaries == ["binaries/linux64/ReferenceTrajectory.so"]
    needed = binfmt.elf_needed(z.read(binaries[0]))
    assert any(n.startswith("libasan") for n in needed)
    assert any(n.startswith("libubsan") for n in needed)


def test_build_fmus_kind_folders_and_a_broken_c_source_exits_2(tmp_path, capsys):
    from conftest import assert_bad_input

    from auvcosim.cli import main
    from auvcosim.export import c_out_dir

    assert c_out_dir(Path("build/fmus"), "all") == Path("build/fmus-c")
    assert c_out_dir(Path("out"), "c") == Path("out")
    src = tmp_path / "fmu_src"
    shutil.copytree(REPO / "fmu_src", src)
    (src / "c" / "trajectory.c").write_text("int broken(void) { return nope; }\n")
    rc = main(["build-fmus", "--kind", "c", "--platform", "linux64", "--out",
               str(tmp_path / "out"), "--source-dir", str(src)])
    assert_bad_input(rc, capsys, "ReferenceTrajectory")


def test_a_co_simulation_state_is_refused_by_a_model_exchange_instance(c_fmus, unzipped):
    cs = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "cs")
    cs.step(0.1)
    state = cs.fmu.getFMUstate()
    blob = cs.fmu.serializeFMUstate(state)
    me = Unit(c_fmus["AuvPlant"], unzipped["AuvPlant"], "me", me=True)
    with pytest.raises(FMICallException) as exc:
        me.fmu.deSerializeFMUstate(blob)
    assert exc.value.status == 3
    assert "Co-Simulation instance, this one is Model Exchange" in me.log.records[-1][1]
    cs.fmu.freeFMUstate(state)
    cs.free()
    me.free()


def test_variable_steps_start_time_and_a_change_at_a_point_bit_for_bit(c_fmus, built_fmus,
                                                                      unzipped, tmp_path):
    """Variable communication steps (substep counts ceil(h / h_int) on either side of an
    integer), a start time other than 0 and a change_time within 1e-9 h of a communication
    point: the C plant steps exactly as the pythonfmu plant."""
    py_dir = Path(fmpy.extract(str(built_fmus["AuvPlant"]), str(tmp_path / "py")))
    params = {"h_int": 0.1, "change_time": 2.3 + 1e-12, "M22_after": 50.0, "T_max_z": 5.0}
    units = []
    for fmu, folder in ((c_fmus["AuvPlant"], unzipped["AuvPlant"]),
                        (built_fmus["AuvPlant"], py_dir)):
        u = Unit(fmu, folder, init=False)
        u.fmu.reset()
        u.fmu.setupExperiment(startTime=1.5)
        for k, v in params.items():
            u.set(k, v)
        u.fmu.enterInitializationMode()
        u.fmu.exitInitializationMode()
        u.time = 1.5
        units.append(u)
    outs = [v.name for v in PLANT.outputs]
    steps = [0.3, 0.5, 0.7, 0.1, 0.25, 1e-3, 0.45, 0.05, 1.0]  # 1.5 + 0.3 + 0.5: change_time
    for k, h in enumerate(steps):
        rows = []
        for u in units:
            u.set("Ty", 30.0 * math.cos(k))
            u.set("Tz", -12.0)
            u.set("vc_y", 0.1 * k)
            u.step(h)
            rows.append(u.get(outs))
        np.testing.assert_array_equal(rows[0], rows[1], err_msg=f"step {k} (h = {h!r})")
    for u in units:
        u.free()
