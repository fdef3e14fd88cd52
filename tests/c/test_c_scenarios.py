"""The scenario and baseline FMUs in C (``fmu_src/c/environment.c``, ``sensor.c``,
``adaptive.c``) against their pythonfmu FMUs, the second implementation.

* The same input signals under fmpy give the same outputs: bit for bit for the Sensor, the
  AdaptiveController and the Environment's current; within 1e-12 for the waves (numpy sums them
  with BLAS dot products of its own SIMD sin/cos/exp/pow, C sequentially with libm).
* The Environment against the closed form of one sinusoid.
* Bad parameters give fmi2Error naming the variable (and the numpy core refuses them too); a
  step that would commit a non-finite output is discarded by both kinds.
* Refused steps (non-finite input, h <= 0, another time, past the stop time) leave the state
  as it was; the FMU state round trips, also into a fresh instance; two instances in one
  process keep their own state; the source FMU compiles with fmpy's CMake project.
* Closed loops of all-C FMUs equal the all-pythonfmu loops (2 s at 1 ms) on the waves and
  sensor-noise variants, with the supervisor and with the baseline; under ASan/UBSan in the C
  host of ``tests/c_host`` the scenario loops (with an FMU-state replay) and bad parameters
  give no sanitizer report.
"""

from __future__ import annotations

import io
import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import REPO
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from test_c_host import _run_sanitized  # the sanitized C host's runner and its checks

from auvcosim.export import MODELS as ALL_MODELS
from auvcosim.export.c import SANITIZE_FLAGS
from auvcosim.model.adaptive import AdaptiveController
from auvcosim.model.environment import Environment
from auvcosim.model.errors import ParameterError
from auvcosim.model.sensor import Sensor
from auvcosim.model.variables import INTERFACES, PLANT
from auvcosim.scenarios.catalogue import CURRENT, NOISE, WAVES

MODELS = ("Environment", "Sensor", "AdaptiveController")
CORES = {"Environment": Environment, "Sensor": Sensor, "AdaptiveController": AdaptiveController}
H = 0.01     # communication step of the single-FMU runs [s]
STOP = 2.0   # their stop time [s]


# c_fmus (every C FMU, linux64) and built_fmus (every pythonfmu FMU): conftest's, per session


@pytest.fixture(scope="module")
def py_fmus(built_fmus):
    return built_fmus


# ---------------------------------------------------------------------------- input signals


def _signals(model: str) -> np.ndarray:
    """Smooth, distinct signals on every input at the communication points (a structured array
    for fmpy's ``input``): the Environment's vehicle crosses the surface (z < 0 clips), the
    Sensor's channels span several quanta per step, the controller sees a moving error."""
    t = np.arange(round(STOP / H) + 1) * H
    names = INTERFACES[model].input_names
    cols = {}
    for i, name in enumerate(names):
        if model == "Environment":
            cols[name] = {"x": 10.0 * t, "y": 3.0 * np.sin(t), "z": 0.5 - np.cos(2.0 * t)}[name]
        else:
            cols[name] = (1.0 + 0.3 * i) * np.sin((0.7 + 0.11 * i) * t + 0.4 * i)
    rows = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    rows["time"] = t
    for n in names:
        rows[n] = cols[n]
    return rows


def _run(fmu, model: str, params: dict, **kw):
    return simulate_fmu(str(fmu), start_time=0.0, stop_time=STOP, step_size=H,
                        output_interval=H, start_values=params, input=_signals(model),
                        output=list(INTERFACES[model].output_names), **kw)


#: (model, parameters, bit for bit?) — the waves' sums are numpy BLAS dot products of its own
#: SIMD sin/cos/exp/pow values, which C's sequential sums of libm values match to rounding only.
CASES = [
    ("Environment", {**CURRENT, "seed": 7}, True),
    ("Environment", {**WAVES, "seed": 3}, False),
    ("Environment", {**CURRENT, **WAVES, "n_waves": 1000, "gamma": 1.0,
                     "wave_direction": 2.5, "wave_band_min": 0.3, "Mw22": 50.0}, False),
    ("Sensor", dict(NOISE), True),
    ("Sensor", {**NOISE, "seed": 4, "delay_velocity": 3, "delay_acceleration": 5,
                "dropout_position": 0.3, "dropout_acceleration": 0.5}, True),
    ("Sensor", {"quantum_x": 0.25, "quantum_psi_ddot": 0.1, "delay_position": 250}, True),
    ("AdaptiveController", {}, True),
    ("AdaptiveController", {"Gamma_M11": 1e5, "Gamma_D22": 1e4, "Gamma_M44": 1e3,
                            "Lambda": 5.0, "Kd_z": 100.0}, True),
]



def _set_parameters(fmu, itf, vr, params) -> None:
    """``params`` set on an fmpy slave, each by its type in the interface ``itf``."""
    for k, v in params.items():
        if itf[k].type == "Integer":
            fmu.setInteger([vr[k]], [int(v)])
        else:
            fmu.setReal([vr[k]], [float(v)])

@pytest.mark.parametrize("model,params,exact", CASES,
                         ids=[f"{m}-{i}" for i, (m, _, _) in enumerate(CASES)])
def test_c_fmu_equals_the_pythonfmu_fmu(c_fmus, py_fmus, model, params, exact):
    c = _run(c_fmus[model], model, params)
    py = _run(py_fmus[model], model, params)
    assert len(c) == len(py) == round(STOP / H) + 1
    np.testing.assert_array_equal(c["time"], py["time"])
    moving = 0
    for name in INTERFACES[model].output_names:
        if exact:
            np.testing.assert_array_equal(c[name], py[name], err_msg=name)
        else:
            scale = np.maximum(1.0, np.abs(py[name]))
            assert np.max(np.abs(c[name] - py[name]) / scale) <= 1e-12, name
        moving += np.ptp(py[name]) > 0
    assert moving >= 3  # the comparison is not of constants


def test_the_projection_and_the_dropouts_are_exercised(c_fmus):
    """The CASES above are not vacuous: a large Gamma drives estimates onto their bounds (and
    holds them there), and dropped samples hold the previous output."""
    from auvcosim.model.parameters import BOUNDS

    r = _run(c_fmus["AdaptiveController"], "AdaptiveController", CASES[7][1])
    lo, hi = BOUNDS["M11"]
    assert np.any(r["M11_hat"] == lo) or np.any(r["M11_hat"] == hi)
    assert np.all((r["M11_hat"] >= lo) & (r["M11_hat"] <= hi))
    s = _run(c_fmus["Sensor"], "Sensor", CASES[4][1])
    held = np.diff(s["x"]) == 0
    assert 0.1 < held.mean() < 0.6  # dropout_position = 0.3, plus quantisation ties


def test_environment_forces_follow_the_wave_equations(c_fmus):
    """The C Environment against the closed form of one sinusoid (n_waves = 1, vehicle held at
    depth z): zeta = a cos th, TEx = -Mw11 cos(b) g a sin th, TEy = -Mw22 sin(b) g a sin th,
    TEz = Mw33 g a cos th with g = w^2 e^{-w^2 z / 9.81}; so TEz / (Mw33 zeta) is the constant
    g, which fixes w (inside the band), and a = sqrt(2 S(w) dw) with the JONSWAP S."""
    from auvcosim.model.environment import jonswap

    beta, z, Tp, Hs = 0.3, 3.0, 6.0, 1.5
    params = {"Hs": Hs, "Tp": Tp, "n_waves": 1, "wave_direction": beta, "Mw11": 80.0,
              "Mw22": 90.0, "Mw33": 120.0, "wave_band_min": 0.9, "wave_band_max": 1.1}
    n = 2001
    rows = np.zeros(n, dtype=[("time", float), ("x", float), ("y", float), ("z", float)])
    rows["time"] = np.arange(n) * 0.01
    rows["z"] = z
    r = simulate_fmu(str(c_fmus["Environment"]), stop_time=20.0, step_size=0.01,
                     output_interval=0.01, start_values=params, input=rows,
                     output=["TEx", "TEy", "TEz", "TEpsi", "zeta"])
    big = np.abs(r["zeta"]) > 0.5 * np.max(np.abs(r["zeta"]))
    g = r["TEz"][big] / (120.0 * r["zeta"][big])
    np.testing.assert_allclose(g, g[0], rtol=1e-12)
    g = float(g[0])
    # w from g = w^2 e^{-w^2 z / 9.81} (increasing in w for w^2 < 9.81 / z): bisection
    lo, hi = 0.9 * 2 * math.pi / Tp, 1.1 * 2 * math.pi / Tp
    assert lo**2 * math.exp(-lo**2 * z / 9.81) < g < hi**2 * math.exp(-hi**2 * z / 9.81)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid**2 * math.exp(-mid**2 * z / 9.81) < g else (lo, mid)
    w = 0.5 * (lo + hi)
    a2 = r["zeta"] ** 2 + (r["TEx"] / (80.0 * math.cos(beta) * g)) ** 2
    np.testing.assert_allclose(a2, a2[0], rtol=1e-9)
    dw = 0.2 * 2 * math.pi / Tp
    np.testing.assert_allclose(math.sqrt(a2[0]), math.sqrt(2 * jonswap(np.array([w]), Hs, Tp,
                                                                       3.3)[0] * dw), rtol=1e-9)
    np.testing.assert_allclose(r["TEy"] * 80.0 * math.cos(beta),
                               r["TEx"] * 90.0 * math.sin(beta), rtol=1e-12, atol=1e-12)
    assert np.all(r["TEpsi"] == 0.0)


@pytest.mark.slow
def test_the_source_fmu_compiles_with_fmpy_and_runs(c_fmus, tmp_path):
    """With its binaries removed, the Environment's sources/ (the model, random.c, the layer)
    build with fmpy's own CMake project (its compiler and flags) into an FMU that gives the
    same outputs on the waves and the current (same operations: 1e-12). The three models'
    sources/ are made the same way; this one uses the most of them."""

    from fmpy.build import build_platform_binary

    if shutil.which("cmake") is None:
        pytest.skip("fmpy compile needs cmake")
    model, params, _ = CASES[2]
    folder = Path(extract(str(c_fmus[model]), str(tmp_path / model)))
    shutil.rmtree(folder / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(folder, build_dir=tmp_path / "build")
    assert (folder / "binaries" / "linux64" / f"{model}.so").is_file()
    compiled, ours = _run(folder, model, params), _run(c_fmus[model], model, params)
    for name in INTERFACES[model].output_names:
        np.testing.assert_allclose(compiled[name], ours[name], rtol=1e-12, atol=1e-12,
                                   err_msg=name)


@pytest.mark.slow
def test_cross_compiled_binaries_export_every_cs_function(c_build):
    """win64 (PE) and darwin64 (Mach-O) builds of the three, read with tests/binfmt.py: every
    fmi2* function a Co-Simulation FMU promises is exported, nothing else of ours is, and they
    load only the system's C runtime."""
    import binfmt

    from auvcosim.export.c import COMMON_FUNCTIONS, CS_FUNCTIONS

    promised = set(COMMON_FUNCTIONS) | set(CS_FUNCTIONS)
    from conftest import ALL_PLATFORMS

    built = c_build(ALL_PLATFORMS)
    for model in MODELS:
        path = built[model]
        z = zipfile.ZipFile(path)
        dll = z.read(f"binaries/win64/{model}.dll")
        dylib = z.read(f"binaries/darwin64/{model}.dylib")
        assert dll[:2] == b"MZ" and dylib[:4] == b"\xcf\xfa\xed\xfe", model
        for exported in (binfmt.pe_exports(dll), binfmt.macho_exports(dylib)):
            ours = {f for f in exported if not f.startswith("_") or f.startswith("_fmi2")}
            assert promised <= {f.lstrip("_") for f in ours}, (model, promised - ours)
            assert all(f.lstrip("_").startswith("fmi2") for f in ours), (model, ours)
        assert all(d == "KERNEL32.dll" or d.startswith("api-ms-win-crt-")
                   for d in binfmt.pe_imports(dll)), model
        assert binfmt.macho_dylibs(dylib) == ["/usr/lib/libSystem.B.dylib"], model


# ---------------------------------------------------------------------------- bad parameters

BAD = [
    ("Environment", {"current_tau": 0.0}, "current_tau"),
    ("Environment", {"current_sigma": -0.1}, "current_sigma"),
    ("Environment", {"Hs": float("nan")}, "Hs"),
    ("Environment", {"Tp": -8.0}, "Tp"),
    ("Environment", {"gamma": 0.5}, "gamma"),
    ("Environment", {"n_waves": 0}, "n_waves"),
    ("Environment", {"n_waves": 100_001}, "n_waves"),
    ("Environment", {"wave_band_min": 5.0, "wave_band_max": 5.0}, "wave_band_min"),
    ("Environment", {"wave_direction": float("inf")}, "wave_direction"),
    ("Environment", {"Mw22": 0.0}, "Mw22"),
    ("Environment", {"vc_y_mean": float("-inf")}, "vc_y_mean"),
    ("Environment", {"seed": -1}, "seed"),
    ("Sensor", {"sigma_z_dot": -0.1}, "sigma_z_dot"),
    ("Sensor", {"sigma_x": float("inf")}, "sigma_x"),
    ("Sensor", {"quantum_psi": -1.0}, "quantum_psi"),
    ("Sensor", {"delay_velocity": -1}, "delay_velocity"),
    ("Sensor", {"delay_acceleration": 100_001}, "delay_acceleration"),
    ("Sensor", {"dropout_position": 1.0}, "dropout_position"),
    ("Sensor", {"dropout_acceleration": -0.01}, "dropout_acceleration"),
    ("Sensor", {"seed": -2}, "seed"),
    ("AdaptiveController", {"Lambda": 0.0}, "Lambda"),
    ("AdaptiveController", {"Kd_psi": -1.0}, "Kd_psi"),
    ("AdaptiveController", {"Gamma_D22": -1.0}, "Gamma_D22"),
    ("AdaptiveController", {"M33_min": 0.0}, "M33_min"),
    ("AdaptiveController", {"D11_min": 30.0}, "D11_min"),
    ("AdaptiveController", {"M44_hat0": 50.0}, "M44_hat0"),
    ("AdaptiveController", {"D44_hat0": float("nan")}, "D44_hat0"),
]


@pytest.mark.parametrize("model,params,name", BAD,
                         ids=[f"{m}-{n}-{i}" for i, (m, _, n) in enumerate(BAD)])
def test_a_bad_parameter_is_fmi2Error_naming_it(c_fmus, model, params, name):
    # the numpy core refuses it too, naming the same variable
    with pytest.raises(ParameterError, match=name) as refused:
        CORES[model](params)
    messages = []

    def logger(env, instance, status, category, message):
        messages.append((status, message.decode()))

    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode") as exc:
        simulate_fmu(str(c_fmus[model]), stop_time=0.1, step_size=0.01, start_values=params,
                     logger=logger)
    assert exc.value.status == 3  # fmi2Error, not fmi2Fatal
    errors = [m for s, m in messages if s == 3]
    assert any(name in m for m in errors), messages
    assert all(len(m.splitlines()) == 1 for m in errors)
    assert str(refused.value) in errors  # word for word the core's message


def test_a_step_that_would_commit_non_finite_outputs_is_discarded(c_fmus, py_fmus, tmp_path):
    """A finite but huge velocity makes |nu| nu overflow: both kinds refuse the step
    (fmi2Discard) and keep their state."""
    for kind, fmus in (("c", c_fmus), ("py", py_fmus)):
        path = str(fmus["AdaptiveController"])
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, str(tmp_path / kind)),
                        modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="huge")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setReal([vr["x_dot"]], [1e200])
        with pytest.raises(FMICallException) as exc:
            fmu.doStep(0.0, 0.01)
        assert exc.value.status == 2  # fmi2Discard
        assert fmu.getReal([vr["M11_hat"]]) == [100.0]
        fmu.setReal([vr["x_dot"]], [1.0])
        fmu.doStep(0.0, 0.01)  # the state was kept at t = 0
        fmu.terminate()
        fmu.freeInstance()


@pytest.mark.parametrize("model,params", [
    ("Environment", {**CURRENT, **WAVES}),
    ("Sensor", {**NOISE, "delay_velocity": 2}),
    ("AdaptiveController", {}),
])
def test_refused_steps_leave_the_state_as_it_was(c_fmus, model, params, tmp_path):
    """A non-finite input, h <= 0, a step from another time and one past the stop time are
    each refused with fmi2Discard and a message; the run then goes on exactly as one that
    never tried them (the random streams did not advance)."""

    path = str(c_fmus[model])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    itf = INTERFACES[model]
    unzipped = extract(path, unzipdir=str(tmp_path / "x"))
    ins, outs = [vr[n] for n in itf.input_names], [vr[n] for n in itf.output_names]
    signals = _signals(model)

    from fmpy.fmi2 import (
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        free,
    )

    logged: list[tuple[int, str]] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, category, message: logged.append((status, message.decode())))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def run(tries: bool) -> list[list[float]]:
        logged.clear()
        refused = 0
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=model)
        fmu.instantiate(callbacks=callbacks)
        fmu.setupExperiment(startTime=0.0, stopTime=20 * H)
        fmu.enterInitializationMode()
        _set_parameters(fmu, itf, vr, params)
        fmu.exitInitializationMode()
        rows = []
        for k in range(20):
            u = [float(signals[n][k]) for n in itf.input_names]
            if tries and k in (3, 11):
                for t, h, bad in ((k * H, H, float("nan")), (k * H, 0.0, None),
                                  (k * H + 0.5 * H, H, None), (k * H, 30 * H, None)):
                    fmu.setReal(ins, [bad if bad is not None else x for x in u])
                    with pytest.raises(FMICallException) as exc:
                        fmu.doStep(t, h)
                    assert exc.value.status == 2  # fmi2Discard
                    refused += 1
            fmu.setReal(ins, u)
            fmu.doStep(k * H, H)
            rows.append(fmu.getReal(outs))
        fmu.terminate()
        fmu.freeInstance()
        assert refused == (8 if tries else 0)
        assert sum(status == 2 for status, _ in logged) == refused
        assert all(len(m.splitlines()) == 1 for _, m in logged)
        return rows

    assert run(True) == run(False)


# ---------------------------------------------------------------------------- FMU state


@pytest.mark.parametrize("model,params", [
    ("Environment", {**CURRENT, **WAVES}),
    ("Sensor", {**NOISE, "delay_acceleration": 7, "dropout_velocity": 0.2}),
    ("AdaptiveController", {"Gamma_M11": 1e4}),
])
def test_the_fmu_state_round_trips_also_into_a_fresh_instance(c_fmus, model, params, tmp_path):
    """Serialize after 30 steps, run 30 more, restore (in the same instance and in a new one
    that was never initialised with these parameters): the 30 steps repeat bit for bit."""

    path = str(c_fmus[model])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(path, unzipdir=str(tmp_path / "x"))
    itf = INTERFACES[model]
    outs = [vr[n] for n in itf.output_names]
    ins = [vr[n] for n in itf.input_names]
    signals = _signals(model)

    def make(with_params: bool) -> FMU2Slave:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=model)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        if with_params:
            _set_parameters(fmu, itf, vr, params)
        fmu.exitInitializationMode()
        return fmu

    def steps(fmu, k0: int, n: int) -> list[list[float]]:
        out = []
        for k in range(k0, k0 + n):
            fmu.setReal(ins, [float(signals[name][k]) for name in itf.input_names])
            fmu.doStep(k * H, H)
            out.append(fmu.getReal(outs))
        return out

    a = make(True)
    steps(a, 0, 30)
    blob = a.serializeFMUstate(a.getFMUstate())
    first = steps(a, 30, 30)
    a.setFMUstate(a.deSerializeFMUstate(blob))
    assert steps(a, 30, 30) == first
    b = make(False)
    b.setFMUstate(b.deSerializeFMUstate(blob))
    assert steps(b, 30, 30) == first
    for fmu in (a, b):
        fmu.terminate()
        fmu.freeInstance()


@pytest.mark.parametrize("model,params", [
    ("Environment", {**CURRENT, **WAVES}),
    ("Sensor", {**NOISE, "delay_position": 4}),
])
def test_instances_in_one_process_keep_their_own_state(c_fmus, model, params, tmp_path):
    """Two instances (seeds 1 and 2) stepped in turn in one process give what each gives
    alone (no global state: the random streams and the rings are per instance)."""

    path = str(c_fmus[model])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    itf = INTERFACES[model]
    unzipped = extract(path, unzipdir=str(tmp_path / "x"))
    signals = _signals(model)
    fmus = []
    for seed in (1, 2):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"s{seed}")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for k, v in {**params, "seed": seed}.items():
            if itf[k].type == "Integer":
                fmu.setInteger([vr[k]], [int(v)])
            else:
                fmu.setReal([vr[k]], [float(v)])
        fmu.exitInitializationMode()
        fmus.append(fmu)
    ins, outs = [vr[n] for n in itf.input_names], [vr[n] for n in itf.output_names]
    together: list[list[list[float]]] = [[], []]
    for k in range(50):
        for i, fmu in enumerate(fmus):
            fmu.setReal(ins, [float(signals[n][k]) for n in itf.input_names])
            fmu.doStep(k * H, (k + 1) * H - k * H)  # fmpy's communication points
            together[i].append(fmu.getReal(outs))
    for i, fmu in enumerate(fmus):
        fmu.terminate()
        fmu.freeInstance()
        alone = simulate_fmu(path, stop_time=50 * H, step_size=H, output_interval=H,
                             start_values={**params, "seed": i + 1}, input=signals,
                             output=list(itf.output_names))
        got = np.array(together[i])
        for j, name in enumerate(itf.output_names):
            np.testing.assert_array_equal(got[:, j], alone[name][1:], err_msg=name)
    assert np.any(np.array(together[0]) != np.array(together[1]))


# ---------------------------------------------------------------------------- closed loops


@pytest.fixture(scope="module")
def archives(c_fmus, built_fmus, tmp_path_factory):
    """The archive packed once from all-C FMUs and once from all-pythonfmu FMUs."""
    from auvcosim.ssp.pack import pack

    assert set(c_fmus) == set(built_fmus) == set(ALL_MODELS)
    out = tmp_path_factory.mktemp("ssp")
    return {"c": pack(out / "c.ssp", fmu_dir=c_fmus["AuvPlant"].parent, system=REPO / "ssp"),
            "py": pack(out / "py.ssp", fmu_dir=built_fmus["AuvPlant"].parent,
                       system=REPO / "ssp")}


def _is_c_fmu(archive, model: str) -> bool:

    with zipfile.ZipFile(archive) as z:
        inner = zipfile.ZipFile(io.BytesIO(z.read(f"resources/{model}.fmu")))
        return any(n.startswith("sources/") and n.endswith(".c") for n in inner.namelist())


@pytest.mark.slow
@pytest.mark.parametrize("variant,scenario,exact", [
    ("waves", "environment.TEx", False),
    ("noise", "sensor.x_ddot", True),
    ("waves_baseline", "environment.TEx", False),
    ("noise_baseline", "sensor.x_ddot", True),
    ("current_baseline", "environment.vc_x", True),
])
def test_all_c_loop_equals_the_pythonfmu_loop(archives, variant, scenario, exact):
    """2 s of the closed loop at 1 ms: every plant output of the all-C loop within 1e-9 of the
    all-pythonfmu loop (relative to the signal's size; bit for bit where no wave sum is in the
    loop), and the scenario FMU really acts."""
    from auvcosim.simulation import RunOptions, simulate

    c = simulate(archives["c"], RunOptions(engine="fmi", stop_time=2.0, variant=variant))
    py = simulate(archives["py"], RunOptions(engine="fmi", stop_time=2.0, variant=variant))
    models = set(c.extra["models"].values())
    assert all(_is_c_fmu(archives["c"], m) and not _is_c_fmu(archives["py"], m) for m in models)
    assert c.names == py.names and len(c.data) == len(py.data) == 2001
    for name in PLANT.output_names:
        col = f"plant.{name}"
        if exact:
            np.testing.assert_array_equal(c[col], py[col], err_msg=col)
        scale = 1e-9 * max(1.0, float(np.max(np.abs(py[col]))))
        np.testing.assert_allclose(c[col], py[col], rtol=0, atol=scale, err_msg=col)
    for col in ("supervisor.selected", "supervisor.n_switches"):  # the same selection
        if col in c.names:
            np.testing.assert_array_equal(c[col], py[col], err_msg=col)
    assert scenario in c.names and np.ptp(c[scenario]) > 0


# ---------------------------------------------------------------------------- memory safety


@pytest.fixture(scope="module")
def sanitized(tmp_path_factory, c_build):
    """tests/c_host/host.c (a C host with no Python, plan format in its header) and the C FMUs
    of the baseline loops, compiled with the builder's sanitizers (SANITIZE_FLAGS)."""
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    where = tmp_path_factory.mktemp("asan")
    exe = where / "host"
    subprocess.run(["gcc", "-O1", *SANITIZE_FLAGS, f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    "-o", str(exe), str(REPO / "tests" / "c_host" / "host.c")], check=True)
    models = [m for m in ALL_MODELS if m != "UnfalsifiedSupervisor"]
    built = c_build(sanitize=True)
    return exe, {m: built[m] for m in models}


def _host_plan(variant: str, fmus, where, stop: float, replay: int | None = None,
               overrides: dict | None = None):
    """The host's plan for ``variant`` of the committed ``ssp/`` (units in dependency order,
    the SSD's parameters then ``overrides``, its connections, every plant output recorded)."""

    from auvcosim.cosim.algorithm import dependency_order
    from auvcosim.ssp.read import load_system

    spec = load_system(REPO / "ssp", variant)
    mds = {n: read_model_description(str(fmus[c.model])) for n, c in spec.components.items()}

    class _Unit:  # co-simulation feedthrough as declared (the plant's is Model Exchange's only)
        def __init__(self, model):
            self.feedthrough = INTERFACES[model].feedthrough

    order = dependency_order({n: _Unit(c.model) for n, c in spec.components.items()},
                             spec.connections)
    index = {n: i for i, n in enumerate(order)}
    vrs = {n: {v.name: v for v in md.modelVariables} for n, md in mds.items()}
    lines = [f"step {1e-3!r}", f"stop {stop!r}"] + ([f"replay {replay}"] if replay else [])
    for n in order:
        folder = where / n
        with zipfile.ZipFile(fmus[spec.components[n].model]) as z:
            z.extractall(folder)
        md = mds[n]
        library = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        lines.append(f"fmu {n} {library} {md.guid} {(folder / 'resources').as_uri()}")
    for n in order:
        values = {**spec.components[n].parameters, **(overrides or {}).get(n, {})}
        for name, value in values.items():
            v = vrs[n][name]
            kind = {"Real": "real", "Integer": "integer", "String": "string"}[v.type]
            text = repr(float(value)) if kind == "real" else str(int(value)) \
                if kind == "integer" else str(value)
            lines.append(f"{kind} {index[n]} {v.valueReference} {text}")
    for c in spec.connections:
        lines.append(f"connect {index[c.src]} {vrs[c.src][c.src_var].valueReference} "
                     f"{index[c.dst]} {vrs[c.dst][c.dst_var].valueReference}")
    for name in PLANT.output_names:
        lines.append(f"record {index['plant']} {vrs['plant'][name].valueReference} {name}")
    plan = where / "plan.txt"
    plan.write_text("\n".join(lines) + "\n")
    return plan


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["waves_baseline", "noise_baseline"])
def test_sanitized_scenario_loops_and_state_replay_report_nothing(sanitized, variant, tmp_path):
    """The closed loop with the Environment or the Sensor (and the baseline controller) for
    0.5 s in the C host, every FMU state serialized at 0.25 s and the second half replayed
    bit for bit (the host checks it), with no sanitizer report and no leak."""
    exe, fmus = sanitized
    plan = _host_plan(variant, fmus, tmp_path, stop=0.5, replay=250)
    proc = _run_sanitized(exe, plan, tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len((tmp_path / "out.csv").read_text().splitlines()) == 502


@pytest.mark.slow
@pytest.mark.parametrize(("variant", "component", "name", "value"), [
    ("waves_baseline", "environment", "n_waves", 0),
    ("waves_baseline", "environment", "gamma", float("nan")),
    ("noise_baseline", "sensor", "delay_position", -3),
    ("noise_baseline", "sensor", "dropout_velocity", 1.5),
    ("nominal_baseline", "controller", "M22_hat0", 1e3),
])
def test_sanitized_bad_parameters_are_refused_cleanly(sanitized, tmp_path, variant, component,
                                                      name, value):
    exe, fmus = sanitized
    plan = _host_plan(variant, fmus, tmp_path, stop=0.01, overrides={component: {name: value}})
    proc = _run_sanitized(exe, plan, tmp_path / "out.csv")
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert name in proc.stderr, proc.stderr[-3000:]
