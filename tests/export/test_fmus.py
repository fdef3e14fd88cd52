"""The three FMUs: model descriptions, behaviour through fmpy, and a host with only fmpy + numpy.

The FMUs are built once per session (``built_fmus`` in conftest.py). References are independent
of the code under test: scipy's ``solve_ivp`` of the plant's equation, the trajectory's closed
form, the native engine's recorded run, and the variable table of ``variables.py``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.simulation import instantiate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from auvcosim.cli import main
from auvcosim.errors import BuildError
from auvcosim.export import embed
from auvcosim.export.model_description import base_unit
from auvcosim.model.slave import state_from_bytes, state_to_bytes
from auvcosim.model.variables import (
    ADAPTIVE_CONTROLLER,
    DOF,
    INTERFACES,
    PLANT,
    SENSOR,
    SUPERVISOR,
    TRAJECTORY,
)
from auvcosim.simulation import RunOptions, simulate, split_settings
from auvcosim.ssp import load_system

REPO = Path(__file__).resolve().parents[2]
MODELS = tuple(INTERFACES)
DISCARD, ERROR, FATAL = 2, 3, 4
#: the supervisor's measured inputs: eta, eta_d, eta_dd and the force applied at the plant
MEASURED = tuple(f"{d}{s}" for s in ("", "_dot", "_ddot") for d in DOF) + tuple(
    f"T{d}_applied" for d in DOF)



class Instance:
    """One fmpy ``FMU2Slave`` of a built FMU, logging on, with its log and variable lookup."""

    def __init__(self, fmu_path: Path, unzipdir: Path):
        if not (unzipdir / "modelDescription.xml").exists():
            extract(str(fmu_path), unzipdir=str(unzipdir))
        self.md = read_model_description(str(unzipdir))
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []
        self.fmu = instantiate_fmu(str(unzipdir), self.md, fmi_type="CoSimulation",
                                   debug_logging=True, logger=self._logger)
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]

    def _logger(self, env, instance, status, category, message):
        self.log.append((status, message.decode("utf-8", "replace")))

    def set(self, **values) -> None:
        for name, value in values.items():
            v = self.var[name]
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "String": self.fmu.setString}[v.type]
            setter([v.valueReference], [value])

    def get(self, *names) -> list:
        out = []
        for name in names:
            v = self.var[name]
            getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                      "String": self.fmu.getString}[v.type]
            out.append(getter([v.valueReference])[0])
        return out

    def read(self) -> np.ndarray:
        return np.array(self.get(*self.outputs), dtype=float)

    def initialize(self, start=0.0, stop=None, **values) -> None:
        self.fmu.setupExperiment(startTime=start, stopTime=stop)
        self.set(**values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def messages(self, status: int) -> list[str]:
        return [m for s, m in self.log if s == status]

    def free(self) -> None:
        self.fmu.freeInstance()


@pytest.fixture
def open_fmu(built_fmus, tmp_path):
    """``open_fmu(model)`` -> a new :class:`Instance` (freed at the end of the test)."""
    instances = []

    def _open(model: str) -> Instance:
        inst = Instance(built_fmus[model], tmp_path / model)
        instances.append(inst)
        return inst

    yield _open
    for inst in instances:
        if inst.fmu is not None:
            inst.free()


def _step(inst: Instance, k: int, h: float, inputs=None) -> np.ndarray:
    """Set ``inputs(t_k)`` (a dict), step from ``t_k = k h``, return the outputs at ``t_{k+1}``."""
    if inputs is not None:
        inst.set(**inputs(k * h))
    inst.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    return inst.read()


def _measured_inputs(t: float) -> dict:
    """Smooth, finite supervisor inputs (a slow spiral and the paper's circle)."""
    eta = [1.0 + 0.3 * math.sin(t), 1.0 - 0.2 * t, 0.5 + 0.1 * t * t, 0.1 * math.cos(t)]
    eta_d = [0.3 * math.cos(t), -0.2, 0.2 * t, -0.1 * math.sin(t)]
    eta_dd = [-0.3 * math.sin(t), 0.0, 0.2, -0.1 * math.cos(t)]
    ref = [10 * math.sin(t), 10 * math.cos(t), 10.0, math.pi / 3,
           10 * math.cos(t), -10 * math.sin(t), 0.0, 0.0,
           -10 * math.sin(t), -10 * math.cos(t), 0.0, 0.0]
    applied = [200.0 * math.cos(t), -150.0, 30.0, 4.0 * math.sin(2 * t)]
    current = [0.1 * math.sin(t), -0.05, 0.02]
    names = list(MEASURED) + list(TRAJECTORY.output_names) + ["vc_x", "vc_y", "vc_z"]
    values = dict(zip(names, eta + eta_d + eta_dd + applied + ref + current, strict=True))
    return {n: values[n] for n in SUPERVISOR.input_names}  # in the FMU's input order


def _plant_inputs(t: float) -> dict:
    return {"Tx": 200.0 * math.cos(t), "Ty": -150.0, "Tz": 30.0, "Tpsi": 4.0 * math.sin(2 * t),
            "TEx": 10.0, "TEy": 0.0, "TEz": -5.0, "TEpsi": 0.0,
            "vc_x": 0.2, "vc_y": -0.1 * math.cos(t), "vc_z": 0.0}


def _model_inputs(itf):
    """Inputs of ``itf`` taken by name from the supervisor's test inputs (the sensor's
    ``<name>_true`` from ``<name>``), in the FMU's input order."""
    def inputs(t: float) -> dict:
        u = _measured_inputs(t)
        return {n: u[n.removesuffix("_true")] for n in itf.input_names}
    return inputs


def _position_inputs(t: float) -> dict:
    return {"x": 10.0 * math.sin(t), "y": 10.0 * math.cos(t), "z": 5.0 + t}


INPUTS = {"AuvPlant": _plant_inputs, "UnfalsifiedSupervisor": _measured_inputs,
          "ReferenceTrajectory": None, "Environment": _position_inputs,
          "Sensor": _model_inputs(SENSOR), "AdaptiveController": _model_inputs(ADAPTIVE_CONTROLLER)}
#: Parameters that make each model's outputs move (noise, waves, a current, adaptation).
LIVELY = {
    "AuvPlant": {}, "UnfalsifiedSupervisor": {}, "ReferenceTrajectory": {},
    "Environment": {"Hs": 2.0, "n_waves": 20, "wave_direction": 0.5, "current_sigma": 0.1,
                    "vc_x_mean": 0.3},
    "Sensor": {"sigma_x": 0.01, "sigma_y_dot": 0.02, "quantum_z": 0.001, "delay_velocity": 3,
               "dropout_acceleration": 0.3, "sigma_psi_ddot": 0.1},
    "AdaptiveController": {},
}


# ------------------------------------------------------------------------------ descriptions


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validate_reports_no_problems(built_fmus, model):
    assert validate_fmu(str(built_fmus[model])) == []


@pytest.mark.parametrize("model", MODELS)
def test_model_description_is_the_variable_table(built_fmus, model):
    md = read_model_description(str(built_fmus[model]))
    itf = INTERFACES[model]
    assert md.modelName == model and md.coSimulation.modelIdentifier == model
    assert md.description == itf.description
    assert [v.name for v in md.modelVariables] == [v.name for v in itf.variables]
    assert len({v.valueReference for v in md.modelVariables}) == len(itf.variables)
    for mv, v in zip(md.modelVariables, itf.variables, strict=True):
        assert (mv.causality, mv.type, mv.variability) == (v.causality, v.type, v.variability)
        assert (mv.unit or "") == v.unit, v.name
        assert mv.description == (v.description or None), v.name
        if v.causality == "output":
            assert mv.initial == "calculated" and mv.start is None, v.name
        else:
            cast = {"Real": float, "Integer": int, "String": str}[v.type]
            assert cast(mv.start) == v.start, v.name  # exact: start values round-trip
    cs = md.coSimulation
    assert cs.canHandleVariableCommunicationStepSize
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.canBeInstantiatedOnlyOncePerProcess
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert set(units) == {v.unit for v in itf.variables if v.unit}
    if "N" in units:  # N = kg m / s2
        n = units["N"]
        assert (n.kg, n.m, n.s) == (1, 1, -2)


def _expected_dependencies(model: str) -> dict[str, set[str]]:
    """Each output's direct dependencies, written out here from the models' equations."""
    itf = INTERFACES[model]
    if model == SUPERVISOR.model:  # the pending update on every measurement; T on its reference
        common = set(MEASURED) | {"vc_x", "vc_y", "vc_z"}
        return {n: common | ({f"{n[1:]}_des", f"{n[1:]}_des_dot", f"{n[1:]}_des_ddot"}
                             if n in {f"T{d}" for d in DOF} else set())
                for n in itf.output_names}
    if model == "Environment":  # waves at the vehicle's position; the current is a state
        return {n: {"x", "y", "z"} if n in ("TEx", "TEy", "TEz") else {"x", "y"}
                if n == "zeta" else set() for n in itf.output_names}
    if model == "Sensor":  # each channel on its own true value
        return {n: {f"{n}_true"} for n in itf.output_names}
    if model == "AdaptiveController":  # per DOF; the estimates are a state
        out: dict[str, set[str]] = {n: set() for n in itf.output_names}
        for d in DOF:
            out[f"s_{d}"] = {d, f"{d}_dot", f"{d}_des", f"{d}_des_dot"}
            out[f"T{d}"] = out[f"s_{d}"] | {f"{d}_des_ddot"} | (
                {f"vc_{d}"} if d != "psi" else set())
        return out
    return {n: set() for n in itf.output_names}  # no feedthrough: the current state only


@pytest.mark.parametrize("model", MODELS)
def test_model_structure_declares_direct_feedthrough(built_fmus, model):
    md = read_model_description(str(built_fmus[model]))
    itf = INTERFACES[model]
    outputs = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    initial = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert list(outputs) == list(itf.output_names) == list(initial)
    parameters = {v.name for v in itf.parameters}
    expected = _expected_dependencies(model)
    for name, deps in outputs.items():
        assert deps == expected[name], name
        assert initial[name] == expected[name] | parameters, name


@pytest.mark.parametrize("model", [m for m in MODELS if INTERFACES[m].feedthrough])
def test_outputs_do_not_depend_on_undeclared_inputs(built_fmus, model):
    """Perturb each input of a running core: an output that declares no dependency on it must
    not move; every Real output with declared dependencies moves with one of them."""
    from auvcosim.cosim.native import CORES

    md = read_model_description(str(built_fmus[model]))
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    itf = INTERFACES[model]
    core = CORES[model]({**LIVELY[model], **({"delay_velocity": 0} if model == "Sensor" else {})})
    inputs = INPUTS[model]
    for k in range(30):
        core.set_inputs(slice(None), list(inputs(k * 1e-3).values()))
        core.do_step(k * 1e-3, 1e-3)
    u = list(inputs(0.03).values())
    core.set_inputs(slice(None), u)
    base = core.outputs().copy()
    moved: set[str] = set()
    for j, name in enumerate(itf.input_names):
        bumped = list(u)
        bumped[j] += 1e-3 * (1.0 + abs(u[j]))
        core.set_inputs(slice(None), bumped)
        y = core.outputs()
        for i, out in enumerate(itf.output_names):
            if name not in declared[out]:
                assert y[i] == base[i], f"{out} moved with {name}"
            elif y[i] != base[i]:
                moved.add(out)
        for d in DOF:
            if model == SUPERVISOR.model and name in (f"{d}_des", f"{d}_des_dot",
                                                      f"{d}_des_ddot"):
                i = itf.output_names.index(f"T{d}")
                assert y[i] != base[i], f"T{d} does not move with {name}"
    lively = {n for n in itf.output_names if declared[n] and itf[n].type == "Real"
              and not (model == SUPERVISOR.model and n not in {f"T{d}" for d in DOF})}
    assert lively <= moved, lively - moved


# ------------------------------------------------------------------------------ simulations


def test_plant_under_constant_force_matches_solve_ivp(built_fmus):
    """``M eta_dd + D |eta_d| eta_d = T + T_E`` with T, T_E held, against a tight DOP853 solve."""
    p = {"M11": 90.0, "M22": 115.0, "M33": 130.0, "M44": 25.0,
         "D11": 15.0, "D22": 400.0, "D33": 5.0, "D44": 2.5,
         "x0": 0.5, "y0": -1.0, "z0": 2.0, "psi0": 0.3,
         "x_dot0": 0.2, "y_dot0": -0.4, "z_dot0": 0.0, "psi_dot0": 0.05, "h_int": 1e-3}
    force = {"Tx": 120.0, "Ty": -300.0, "Tz": 40.0, "Tpsi": 5.0,
             "TEx": -20.0, "TEy": 50.0, "TEz": 0.0, "TEpsi": -1.0}
    res = simulate_fmu(str(built_fmus["AuvPlant"]), start_time=0.0, stop_time=2.0,
                       output_interval=0.01, start_values={**p, **force})
    M = np.array([p[f"M{i}{i}"] for i in range(1, 5)])
    D = np.array([p[f"D{i}{i}"] for i in range(1, 5)])
    F = np.array([force[f"T{d}"] + force[f"TE{d}"] for d in DOF])

    def rhs(t, s):
        v = s[4:]
        return np.concatenate([v, (F - D * np.abs(v) * v) / M])

    s0 = [p[f"{d}0"] for d in DOF] + [p[f"{d}_dot0"] for d in DOF]
    t = res["time"]
    sol = solve_ivp(rhs, (0.0, 2.0), s0, method="DOP853", t_eval=t, rtol=1e-12, atol=1e-12)
    assert sol.success and t[-1] == pytest.approx(2.0)
    for i, d in enumerate(DOF):
        v = sol.y[4 + i]
        np.testing.assert_allclose(res[d], sol.y[i], rtol=0, atol=1e-6, err_msg=d)
        np.testing.assert_allclose(res[f"{d}_dot"], v, rtol=0, atol=1e-6, err_msg=d)
        acc = (F[i] - D[i] * np.abs(v) * v) / M[i]
        acc[0] = -D[i] * abs(v[0]) * v[0] / M[i]  # at t0: no force applied yet (no feedthrough)
        np.testing.assert_allclose(res[f"{d}_ddot"], acc, rtol=0, atol=1e-6, err_msg=d)


def test_trajectory_matches_the_closed_form(built_fmus):
    p = {"radius": 3.0, "omega": 0.7, "x_center": 1.0, "y_center": -2.0, "depth": 4.0,
         "heading": 0.25}
    res = simulate_fmu(str(built_fmus["ReferenceTrajectory"]), start_time=0.0, stop_time=5.0,
                       output_interval=0.05, start_values=p)
    t = res["time"]
    R, w = p["radius"], p["omega"]
    s, c = np.sin(w * t), np.cos(w * t)
    zero = np.zeros_like(t)
    expected = {
        "x_des": p["x_center"] + R * s, "y_des": p["y_center"] + R * c,
        "z_des": p["depth"] + zero, "psi_des": p["heading"] + zero,
        "x_des_dot": R * w * c, "y_des_dot": -R * w * s, "z_des_dot": zero, "psi_des_dot": zero,
        "x_des_ddot": -R * w * w * s, "y_des_ddot": -R * w * w * c,
        "z_des_ddot": zero, "psi_des_ddot": zero,
    }
    assert t[-1] == pytest.approx(5.0) and len(t) == 101
    for name, value in expected.items():
        np.testing.assert_allclose(res[name], value, rtol=0, atol=1e-12, err_msg=name)


def test_supervisor_fed_the_native_history_outputs_the_native_forces_and_selection(built_fmus):
    """The native engine's run (Gauss-Seidel: the supervisor sees eta(t_k) and outputs T(t_k))
    replayed into the supervisor FMU through ``simulate_fmu``.

    ``simulate_fmu`` sets the inputs of t_k (table values at the sample times, so fmpy's linear
    interpolation returns them exactly), steps, and records the outputs at t_{k+1} *before* it
    sets the inputs of t_{k+1}: for a feedthrough unit that sample mixes the new state with old
    inputs. So the comparison reads the outputs where a Gauss-Seidel master does: after the
    inputs of the same instant are set, in ``step_finished`` (row 0 is fmpy's own sample after
    initialization, with the inputs of t0 set). Only the step sizes differ in rounding (fmpy's
    t_{k+1} - t_k against the native 1 ms), hence a 1e-12 relative tolerance on
    the Real outputs (the forces come out bit-identical).
    """
    spec = load_system(REPO / "ssp")
    h, stop = spec.base_step, 0.3
    assert spec.components["supervisor"].step in (None, h)
    native = simulate(spec, RunOptions(engine="native", stop_time=stop))
    params = split_settings(spec, {})["supervisor"]
    feeds = [c for c in spec.connections if c.dst == "supervisor"]
    unfed = set(SUPERVISOR.input_names) - {c.dst_var for c in feeds}
    assert unfed == {"vc_x", "vc_y", "vc_z"}  # no known current: the start values, 0
    table = np.zeros(len(native.data), dtype=[("time", float)] +
                     [(c.dst_var, float) for c in feeds])
    table["time"] = native["time"]
    for c in feeds:
        table[c.dst_var] = native[f"{c.src}.{c.src_var}"]

    md = read_model_description(str(built_fmus[SUPERVISOR.model]))
    var = {v.name: v for v in md.modelVariables}
    reals = [n for n in SUPERVISOR.output_names if var[n].type == "Real"]
    ints = [n for n in SUPERVISOR.output_names if var[n].type == "Integer"]
    in_vrs = [var[c.dst_var].valueReference for c in feeds]
    fresh = []

    def step_finished(time, recorder):
        k = int(round(time / h))
        assert table["time"][k] == time
        recorder.fmu.setReal(in_vrs, [float(table[c.dst_var][k]) for c in feeds])
        fresh.append(recorder.fmu.getReal([var[n].valueReference for n in reals]) +
                     recorder.fmu.getInteger([var[n].valueReference for n in ints]))
        return True

    res = simulate_fmu(str(built_fmus[SUPERVISOR.model]), start_time=0.0, stop_time=stop,
                       output_interval=h, start_values=params, input=table,
                       output=reals + ints, step_finished=step_finished)
    rows = np.array([[res[n][0] for n in reals + ints]] + fresh, dtype=float)
    assert len(rows) == len(native.data)
    got = dict(zip(reals + ints, rows.T, strict=True))
    assert native["supervisor.n_switches"][-1] >= 1  # the window contains switching
    for n in ("selected", "n_switches"):
        np.testing.assert_array_equal(got[n], native[f"supervisor.{n}"], err_msg=n)
    for n in reals:
        np.testing.assert_allclose(got[n], native[f"supervisor.{n}"], rtol=1e-12, atol=1e-12,
                                   err_msg=n)


# ------------------------------------------------------------------------------ FMI behaviour


@pytest.mark.parametrize("model", MODELS)
def test_state_round_trip_and_serialisation(open_fmu, model):
    inst = open_fmu(model)
    params = {"AuvPlant": {"M11": 95.0, "x0": 0.0, "T_max_y": 100.0},
              "UnfalsifiedSupervisor": {"seed": 7},
              "ReferenceTrajectory": {"radius": 4.0}, "Environment": {"seed": 3},
              "Sensor": {"seed": 5}, "AdaptiveController": {"Lambda": 10.0}}[model]
    params = {**LIVELY[model], **params}
    h, inputs = 1e-3, INPUTS[model]
    inst.initialize(**params)
    for k in range(20):
        _step(inst, k, h, inputs)
    state = inst.fmu.getFMUState()
    first = [_step(inst, k, h, inputs) for k in range(20, 40)]
    inst.fmu.setFMUState(state)
    again = [_step(inst, k, h, inputs) for k in range(20, 40)]
    np.testing.assert_array_equal(again, first)
    assert not np.array_equal(first[0], first[-1])  # the window is not trivially constant

    blob = inst.fmu.serializeFMUState(state)
    inst.fmu.freeFMUState(state)
    other = open_fmu(model)  # default parameters: the state brings its own
    other.initialize()
    restored = other.fmu.deserializeFMUState(blob)
    other.fmu.setFMUState(restored)
    other.fmu.freeFMUState(restored)
    np.testing.assert_array_equal([_step(other, k, h, inputs) for k in range(20, 40)], first)


@pytest.mark.parametrize("model", MODELS)
def test_two_instances_in_one_process_are_independent(open_fmu, model):
    params = {"AuvPlant": ({"M11": 80.0}, {"M11": 120.0, "x0": 3.0}),
              "UnfalsifiedSupervisor": ({"seed": 1}, {"seed": 2, "Lambda1": 10.0}),
              "ReferenceTrajectory": ({"omega": 0.5}, {"omega": 2.0}),
              "Environment": ({"seed": 1}, {"seed": 2, "Tp": 6.0}),
              "Sensor": ({"seed": 1}, {"seed": 2}),
              "AdaptiveController": ({"Kd_x": 100.0}, {"Gamma_M11": 0.0})}[model]
    params = tuple({**LIVELY[model], **p} for p in params)
    h, inputs = 1e-3, INPUTS[model]
    alone = []
    for p in params:
        inst = open_fmu(model)
        inst.initialize(**p)
        alone.append([_step(inst, k, h, inputs) for k in range(30)])
        inst.free()
        inst.fmu = None
    a, b = open_fmu(model), open_fmu(model)
    a.initialize(**params[0])
    b.initialize(**params[1])
    together = [], []
    for k in range(30):
        together[0].append(_step(a, k, h, inputs))
        together[1].append(_step(b, k, h, inputs))
    np.testing.assert_array_equal(together[0], alone[0])
    np.testing.assert_array_equal(together[1], alone[1])
    assert not np.array_equal(alone[0], alone[1])


@pytest.mark.parametrize(("model", "name", "value"), [
    ("AuvPlant", "h_int", -1.0),
    ("AuvPlant", "M22", 0.0),
    ("UnfalsifiedSupervisor", "Lambda1", -25.0),
    ("UnfalsifiedSupervisor", "n_candidates", 0),
    ("UnfalsifiedSupervisor", "bank_file", "no_such_bank.csv"),
    ("ReferenceTrajectory", "radius", -1.0),
])
def test_bad_parameter_fails_at_exit_of_initialization_naming_it(open_fmu, model, name, value):
    """Checked at exitInitializationMode (not before: the master may still fix it in
    initialization mode). pythonfmu 0.7 maps any Python exception to fmi2Fatal."""
    inst = open_fmu(model)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(**{name: value})
    inst.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as exc:
        inst.fmu.exitInitializationMode()
    assert exc.value.status in (ERROR, FATAL)
    assert any(name in m for m in inst.messages(ERROR)), inst.log


def test_bad_parameter_fixed_in_initialization_mode_is_accepted(open_fmu):
    inst = open_fmu("AuvPlant")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(h_int=-1.0, x0=2.0)
    inst.fmu.enterInitializationMode()
    inst.set(h_int=1e-3)
    inst.fmu.exitInitializationMode()
    assert inst.get("x") == [2.0]


def test_fixed_parameter_cannot_change_after_initialization(open_fmu):
    inst = open_fmu("AuvPlant")
    inst.initialize()
    with pytest.raises(FMICallException):
        inst.set(M11=50.0)
    assert any("M11" in m for m in inst.messages(ERROR))


def test_outputs_are_available_in_initialization_mode(open_fmu):
    plant = open_fmu("AuvPlant")
    plant.fmu.setupExperiment(startTime=0.0)
    plant.set(x0=2.5, psi_dot0=0.5, D44=2.0, M44=20.0)
    plant.fmu.enterInitializationMode()
    assert plant.get("x", "psi_ddot") == [2.5, -2.0 * 0.5 * 0.5 / 20.0]
    plant.set(x0=3.0)  # a parameter changed in initialization mode: the core is rebuilt
    assert plant.get("x") == [3.0]
    plant.fmu.exitInitializationMode()
    assert plant.get("x") == [3.0]

    sup = open_fmu(SUPERVISOR.model)
    sup.fmu.setupExperiment(startTime=0.0)
    sup.fmu.enterInitializationMode()
    u = _measured_inputs(0.4)
    sup.set(**u)
    lam1, lam2 = SUPERVISOR["Lambda1"].start, SUPERVISOR["Lambda2"].start
    for i, d in enumerate(DOF):  # computed torque, eq. 13, with the selected candidate
        m, dd = sup.get(f"M{i + 1}{i + 1}_hat", f"D{i + 1}{i + 1}_hat")
        e, e_d = u[f"{d}_des"] - u[d], u[f"{d}_des_dot"] - u[f"{d}_dot"]
        rel = u[f"{d}_dot"] - u.get(f"vc_{d}", 0.0)  # relative to the known current
        expected = m * (u[f"{d}_des_ddot"] + lam1 * e_d + lam2 * e) + dd * abs(rel) * rel
        assert sup.get(f"T{d}")[0] == pytest.approx(expected, rel=1e-12)
    sup.fmu.exitInitializationMode()


def test_do_step_rejects_bad_steps_and_keeps_the_state(open_fmu):
    inst = open_fmu("AuvPlant")
    inst.initialize(Tx=100.0)
    start = inst.read()
    for h in (0.0, -0.01, math.nan):
        with pytest.raises(FMICallException) as exc:
            inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
        assert exc.value.status == DISCARD
    assert sum("step size" in m for m in inst.messages(DISCARD)) == 3
    inst.set(Ty=math.nan)
    with pytest.raises(FMICallException) as exc:
        inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert exc.value.status == DISCARD and "Ty" in inst.messages(DISCARD)[-1]
    inst.set(Ty=1e308, Tx=1e308)  # finite, but the state overflows within the step
    with pytest.raises(FMICallException):
        inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert "non-finite" in inst.messages(DISCARD)[-1]
    np.testing.assert_array_equal(inst.read(), start)  # nothing committed
    inst.set(Ty=0.0, Tx=100.0)
    inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert inst.get("x_dot")[0] > 0.0
    with pytest.raises(FMICallException) as exc:  # not the FMU's current time (0.01)
        inst.fmu.doStep(currentCommunicationPoint=0.5, communicationStepSize=0.01)
    assert exc.value.status == DISCARD and "t = 0.01" in inst.messages(DISCARD)[-1]

    sup = open_fmu(SUPERVISOR.model)
    sup.initialize(**_measured_inputs(0.0))
    sup.set(x_dot=1e200)  # |eta_d| eta_d overflows: the pending update is not finite
    with pytest.raises(FMICallException) as exc:
        sup.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert exc.value.status == DISCARD and "Tx" in sup.messages(DISCARD)[-1]


@pytest.mark.parametrize("model", MODELS)
def test_a_step_past_the_stop_time_is_rejected(open_fmu, model):
    inst = open_fmu(model)
    inst.initialize(stop=0.02)
    inst.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    inst.fmu.doStep(currentCommunicationPoint=0.01, communicationStepSize=0.01)  # ends at stop
    with pytest.raises(FMICallException) as exc:
        inst.fmu.doStep(currentCommunicationPoint=0.02, communicationStepSize=0.01)
    assert exc.value.status == DISCARD and "stop time" in inst.messages(DISCARD)[-1]
    free = open_fmu(model)
    free.initialize()  # no stop time given: no limit
    for k in range(3):
        free.fmu.doStep(currentCommunicationPoint=0.01 * k, communicationStepSize=0.01)


def test_reset_restores_the_start_values(open_fmu):
    fresh = open_fmu("AuvPlant")
    fresh.initialize()
    expected = [_step(fresh, k, 0.01, _plant_inputs) for k in range(5)]
    inst = open_fmu("AuvPlant")
    inst.initialize(M11=200.0, x0=5.0, Tx=1000.0)
    for k in range(5):
        _step(inst, k, 0.01)
    inst.fmu.reset()
    assert inst.get("M11", "x0", "Tx") == [PLANT["M11"].start, PLANT["x0"].start, 0.0]
    inst.initialize()
    assert inst.get("x") == [PLANT["x0"].start]
    np.testing.assert_array_equal([_step(inst, k, 0.01, _plant_inputs) for k in range(5)],
                                  expected)


def test_bank_file_is_a_path_relative_to_the_working_directory(open_fmu, tmp_path, monkeypatch):
    rows = [[101.0, 11.0, 110.0, 401.0, 126.0, 9.0, 30.0, 2.0],
            [95.0, 5.0, 105.0, 395.0, 120.0, 15.0, 25.0, 1.5]]
    (tmp_path / "bank.csv").write_text("M11,D11,M22,D22,M33,D33,M44,D44\n" +
                                       "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    monkeypatch.chdir(tmp_path)
    inst = open_fmu(SUPERVISOR.model)
    inst.initialize(bank_file="bank.csv", n_candidates=5)
    names = [f"{p}_hat" for p in ("M11", "D11", "M22", "D22", "M33", "D33", "M44", "D44")]
    assert inst.get("selected") == [0]
    assert inst.get(*names) == rows[0]


# ------------------------------------------------------------------------------ isolated host


def _fmpy_only_site(dest: Path) -> Path:
    """A folder of symlinks to fmpy and the packages it requires (nothing else)."""
    dest.mkdir()
    todo, seen = ["fmpy"], set()
    while todo:
        name = re.split(r"[\s;<>=!~\[(]", todo.pop(), maxsplit=1)[0].lower().replace("_", "-")
        if name in seen:
            continue
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
        seen.add(name)
        todo += [r for r in dist.requires or [] if "extra ==" not in r]
        for f in dist.files or []:
            top = f.parts[0]
            if top.endswith(".dist-info") or top in ("..", "__pycache__", "bin"):
                continue
            link = dest / top
            if not link.exists():
                link.symlink_to(Path(dist.locate_file(top)).resolve())
    assert "pythonfmu" not in seen and "auvcosim" not in seen
    return dest


_HOST_SCRIPT = r'''
import importlib.util, json, sys
sys.path.insert(0, sys.argv[1])
for name in ("auvcosim", "pythonfmu", "scipy", "control"):
    assert importlib.util.find_spec(name) is None, name + " is importable"
import numpy as np
from fmpy import read_model_description
from fmpy.simulation import instantiate_fmu, simulate_fmu
dirs = json.loads(sys.argv[2])
out = {}
r = simulate_fmu(dirs["AuvPlant"], stop_time=0.5, output_interval=0.01,
                 start_values={"Tx": 100.0, "x0": 0.0, "D11": 1e-12})
out["plant_x"] = float(r["x"][-1])
r = simulate_fmu(dirs["ReferenceTrajectory"], stop_time=1.0, output_interval=0.1)
out["trajectory_x_des"] = float(r["x_des"][-1])
r = simulate_fmu(dirs["UnfalsifiedSupervisor"], stop_time=0.01, output_interval=0.001,
                 start_values={"x_des": 1.0})
out["supervisor_Tx0"] = float(r["Tx"][0])
out["supervisor_M11_hat"] = float(r["M11_hat"][0])
# two instances of each FMU, and fatal errors followed by fmi2FreeInstance (pythonfmu 0.7
# corrupts the host here unless fmu_adapter compensates)
for model, d in dirs.items():
    md = read_model_description(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    bad = {"AuvPlant": "h_int", "UnfalsifiedSupervisor": "rho",
           "ReferenceTrajectory": "radius", "Environment": "Tp",
           "Sensor": "dropout_position", "AdaptiveController": "Lambda"}[model]
    for k in range(6):
        f = instantiate_fmu(d, md, fmi_type="CoSimulation")
        g = instantiate_fmu(d, md, fmi_type="CoSimulation")
        for fmu in (f, g):
            fmu.setupExperiment(startTime=0.0)
        f.setReal([vr[bad]], [-1.0])
        f.enterInitializationMode()
        g.enterInitializationMode()
        try:
            f.exitInitializationMode()
            raise SystemExit(model + ": a bad parameter was accepted")
        except Exception as exc:
            assert getattr(exc, "status", None) == 4, exc
        g.exitInitializationMode()
        g.doStep(0.0, 0.01)
        f.freeInstance()
        g.freeInstance()
assert "auvcosim" not in sys.modules
private = [m for m in sys.modules if m.startswith("auvcosim_model_") and "." not in m]
assert len(private) == 1, private
mods = {m: sys.modules[m].__file__ for m in (private[0], private[0] + ".supervisor",
                                            "pythonfmu")}
out["modules"] = mods
print(json.dumps(out))
'''


def test_fmus_run_in_a_host_with_only_fmpy_and_numpy(built_fmus, tmp_path):
    """A subprocess whose ``sys.path`` is the standard library plus fmpy and its requirements
    (``-I -S``: no site-packages, so neither this package nor pythonfmu): the FMUs bring their
    cores and pythonfmu's Python files in ``resources/``."""
    site = _fmpy_only_site(tmp_path / "site")
    dirs = {}
    for model, path in built_fmus.items():
        dirs[model] = str(tmp_path / model)
        extract(str(path), unzipdir=dirs[model])
    proc = subprocess.run([sys.executable, "-I", "-S", "-c", _HOST_SCRIPT, str(site),
                           json.dumps(dirs)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for name, file in out["modules"].items():
        assert Path(file).is_relative_to(tmp_path) and "resources" in Path(file).parts, name
    # 100 N on 100 kg, (almost) no damping, from rest: x = t^2 / 2 at t = 0.5
    assert out["plant_x"] == pytest.approx(0.125, rel=1e-9)
    assert out["trajectory_x_des"] == pytest.approx(10.0 * math.sin(1.0), rel=1e-12)
    m11 = out["supervisor_M11_hat"]  # x_des = 1, eta(0) = 0: T_x = M11_hat * Lambda2 * 1
    assert out["supervisor_Tx0"] == pytest.approx(m11 * SUPERVISOR["Lambda2"].start, rel=1e-12)


# ------------------------------------------------------------------------------ the build


def test_build_script_builds_valid_fmus_and_can_be_rerun(tmp_path):
    out = tmp_path / "fmus"
    for _ in range(2):
        proc = subprocess.run([sys.executable, str(REPO / "build_fmus.py"), "--kind", "python",
                               "--out", str(out)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{m}.fmu" for m in MODELS)
    assert not (tmp_path / "fmus-c").exists()  # --kind python builds no C FMUs
    for m in MODELS:
        assert validate_fmu(str(out / f"{m}.fmu")) == []


def test_builds_are_reproducible_and_the_guid_follows_the_content(built_fmus, tmp_path):
    """The same sources give byte-identical FMUs and archives; a changed source changes the
    guid (derived from the content, not drawn at random)."""
    from auvcosim.export import build_fmus
    from auvcosim.ssp.pack import pack

    again = build_fmus(tmp_path / "again", REPO / "fmu_src")
    for model, path in built_fmus.items():
        assert again[model].read_bytes() == path.read_bytes(), model
    a = pack(tmp_path / "a.ssp", fmu_dir=tmp_path / "again", system=REPO / "ssp")
    b = pack(tmp_path / "b.ssp", fmu_dir=built_fmus["AuvPlant"].parent, system=REPO / "ssp")
    assert a.read_bytes() == b.read_bytes()
    assert a.stat().st_mode & 0o777 == 0o644 & ~_umask()
    src = tmp_path / "src"
    shutil.copytree(REPO / "fmu_src", src, ignore=shutil.ignore_patterns("__pycache__"))
    (src / "AuvPlant.py").write_text((src / "AuvPlant.py").read_text() + "# changed\n")
    changed = build_fmus(tmp_path / "changed", src, models=["AuvPlant"])["AuvPlant"]
    guids = {read_model_description(str(p)).guid for p in (changed, built_fmus["AuvPlant"])}
    assert len(guids) == 2


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_model_description_names_the_auvcosim_version_and_model_package(built_fmus):
    from auvcosim import __version__

    for path in built_fmus.values():
        tool = read_model_description(str(path)).generationTool
        assert f"auvcosim {__version__}" in tool and embed.private_name() in tool, tool


def test_an_fmu_runs_the_code_it_carries_not_the_installed_copy(built_fmus, monkeypatch):
    """In this process auvcosim.model is imported (the installed copy). Changing its plant
    changes the native core but not the FMU, which runs its own embedded, privately named
    copy."""
    import auvcosim.model.plant as installed
    from auvcosim.model.plant import Plant

    def fmu_x():
        r = simulate_fmu(str(built_fmus["AuvPlant"]), stop_time=0.2, output_interval=0.01,
                         start_values={"Tx": 100.0})
        return np.asarray(r["x"])

    def core_x():
        core = Plant({})
        core.set_inputs(0, 100.0)
        for k in range(200):
            core.do_step(k * 1e-3, 1e-3)
        return float(core.outputs()[0])

    before_fmu, before_core = fmu_x(), core_x()
    original = installed._rk4_dof
    monkeypatch.setattr(installed, "_rk4_dof",  # the installed code now doubles the force
                        lambda p, v, fm, dm, h, n, c: original(p, v, 2.0 * fm, dm, h, n, c))
    assert core_x() != before_core  # the change is real for code that uses the installed copy
    np.testing.assert_array_equal(fmu_x(), before_fmu)


@pytest.mark.parametrize(("broken", "match"), [
    ("def broken(:\n", r"AuvPlant\.py:1: SyntaxError"),
    ("import no_such_module_for_auvcosim\n", "no_such_module_for_auvcosim"),
    ("from auvcosim.model.slave import CoreSlave\nfrom auvcosim.model.plant import Plant\n\n\n"
     "class Plant2(CoreSlave):\n    core_class = Plant\n", "named like its model"),
    (None, "no such file"),
])
def test_broken_source_gives_one_line_error_and_exit_2(built_fmus, tmp_path, capsys, broken,
                                                       match):
    src = tmp_path / "fmu_src"
    shutil.copytree(REPO / "fmu_src", src, ignore=shutil.ignore_patterns("__pycache__"))
    if broken is None:
        (src / "AuvPlant.py").unlink()
    else:
        (src / "AuvPlant.py").write_text(broken)
    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(built_fmus["AuvPlant"], out / "AuvPlant.fmu")
    before = (out / "AuvPlant.fmu").read_bytes()
    assert main(["build-fmus", "--kind", "python", "--out", str(out), "--source-dir",
                 str(src)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(src / "AuvPlant.py") in err and re.search(match, err), err
    assert (out / "AuvPlant.fmu").read_bytes() == before  # the previous FMU is intact
    assert not list(out.glob(".*partial"))


def test_the_staged_package_is_the_model_package_whole(tmp_path):
    """Every module of auvcosim.model, byte for byte, and nothing else, under the private name."""
    name, pkg = embed.stage(tmp_path)
    assert name == embed.private_name() and name.startswith("auvcosim_model_")
    model = REPO / "src" / "auvcosim" / "model"
    assert sorted(p.name for p in pkg.iterdir()) == sorted(p.name for p in model.glob("*.py"))
    for path in model.glob("*.py"):
        if path.name != "__init__.py":
            assert (pkg / path.name).read_bytes() == path.read_bytes(), path.name


def test_base_units_of_the_unit_strings():
    assert base_unit("N.s2/m2") == {"kg": 1, "m": -1}
    assert base_unit("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert base_unit("1/s2") == {"s": -2}
    assert base_unit("rad/s") == {"s": -1, "rad": 1}
    with pytest.raises(BuildError, match="furlong"):
        base_unit("furlong/s")


def test_state_codec_round_trips_exactly():
    rng = np.random.default_rng(3)
    state = {"u": rng.normal(size=24) * 1e5, "Z": rng.normal(size=(2, 80)),
             "time": 0.1 + 0.2, "tiny": 5e-324, "neg0": -0.0, "big": np.inf, "nan": math.nan,
             "selected": 17, "n": np.int64(3), "started": True, "switch_times": (0.05, 0.087),
             "empty": np.zeros((0, 4)), "bank_file": "", "nested": {"core": None}}
    back = state_from_bytes(state_to_bytes(state))
    assert set(back) == set(state)
    for key in ("u", "Z", "empty"):
        assert back[key].dtype == state[key].dtype and back[key].shape == state[key].shape
        np.testing.assert_array_equal(back[key], state[key])
    assert back["time"] == 0.1 + 0.2 and back["tiny"] == 5e-324 and back["big"] == math.inf
    assert math.copysign(1.0, back["neg0"]) == -1.0 and math.isnan(back["nan"])
    assert back["selected"] == 17 and type(back["selected"]) is int and back["n"] == 3
    assert back["started"] is True and back["switch_times"] == (0.05, 0.087)
    assert back["nested"] == {"core": None} and back["bank_file"] == ""
    assert "invalid" in state_from_bytes(b"\xff not json")


@pytest.mark.parametrize("model", MODELS)
def test_slave_class_without_a_build(model):
    """The ``fmu_src`` class driven directly (as pythonfmu's C layer would), no FMU involved."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_unit_{model}", REPO / "fmu_src" /
                                                  f"{model}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    slave = getattr(module, model)(instance_name="unit")
    itf = INTERFACES[model]
    assert [(vr, v.name) for vr, v in slave.vars.items()] == list(
        enumerate(v.name for v in itf.variables))
    reals = [vr for vr, v in slave.vars.items()
             if itf[v.name].type == "Real" and itf[v.name].causality == "parameter"]
    assert slave.get_real(reals) == [itf[slave.vars[vr].name].start for vr in reals]
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    outputs = [vr for vr, v in slave.vars.items() if itf[v.name].causality == "output"
               and itf[v.name].type == "Real"]
    assert len(slave.get_real(outputs)) == len(outputs)
    assert slave.do_step(0.0, 1e-3) is True
    assert slave.do_step(1e-3, 0.0) is False
    assert slave.log_queue[-1].status == DISCARD and "step size" in slave.log_queue[-1].msg
