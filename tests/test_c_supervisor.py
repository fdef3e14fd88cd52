"""The C UnfalsifiedSupervisor (``fmu_src/c/supervisor.c``) against the pythonfmu one, its second
implementation: alone on recorded closed-loop inputs (outputs within 1e-9, ``selected`` and
``n_switches`` identical at every step; the paper's supervisor and every mode of issue 13:
per-DOF selection, forgetting, Gram matrices, refinement, continuous), in the all-C closed
loop against the all-pythonfmu loop (paper scenario, the banks of seeds 2-4, 1000 candidates;
Gauss-Seidel and Jacobi: the same selection and switch times, plant outputs within 1e-9), the
C supervisor alone in the pythonfmu loop, with ``bank_file``, and on bad parameters and bank
files (fmi2Error naming the variable, the numpy core's own message).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from conftest import REPO
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from auvcosim.build.c import build_c_fmus
from auvcosim.model.errors import ParameterError
from auvcosim.model.parameters import PARAMETER_ORDER
from auvcosim.model.supervisor import MAX_BANK_BYTES, Supervisor, draw_bank, load_bank, write_bank
from auvcosim.model.variables import PLANT, SUPERVISOR
from auvcosim.simulation import simulate
from auvcosim.ssp.pack import pack
from auvcosim.ssp.read import load_system

MODEL = "UnfalsifiedSupervisor"
LOOP = ("AuvPlant", "ReferenceTrajectory", MODEL)
H = 0.001
#: the paper scenario's system (the variants need more FMUs)
PAPER_SSD = REPO / "ssp" / "SystemStructure.ssd"
INTEGERS = ("selected", "n_switches", "selected_x", "selected_y", "selected_z", "selected_psi")
REALS = tuple(n for n in SUPERVISOR.output_names if n not in INTEGERS)


@pytest.fixture(scope="module")
def c_fmus(tmp_path_factory):
    return build_c_fmus(tmp_path_factory.mktemp("fmus_c"), models=LOOP, platforms=("linux64",))


# ------------------------------------------------------------------------------ one FMU


class Slave:
    """One supervisor FMU under fmpy, its log messages kept (status, text)."""

    def __init__(self, path, folder, params: dict, messages: list | None = None):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = [] if messages is None else messages

        def log(env, instance, status, category, message):
            self.messages.append((status, message.decode()))

        # the callbacks live as long as the FMU
        self.callbacks = callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=folder),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="sup")
        self.fmu.instantiate(callbacks=callbacks, loggingOn=False)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, v in params.items():
            typ = SUPERVISOR[k].type
            if typ == "Integer":
                self.fmu.setInteger([self.vr[k]], [int(v)])
            elif typ == "String":
                self.fmu.setString([self.vr[k]], [str(v)])
            else:
                self.fmu.setReal([self.vr[k]], [float(v)])
        self.fmu.exitInitializationMode()
        self.ins = [self.vr[n] for n in SUPERVISOR.input_names]
        self.reals = [self.vr[n] for n in REALS]
        self.ints = [self.vr[n] for n in INTEGERS]

    def run(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per row of ``inputs``: set them, read the outputs, step by H."""
        reals, ints = [], []
        for k, row in enumerate(inputs.tolist()):
            self.fmu.setReal(self.ins, row)
            reals.append(self.fmu.getReal(self.reals))
            ints.append(self.fmu.getInteger(self.ints))
            self.fmu.doStep(k * H, H)
        return np.array(reals), np.array(ints)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture(scope="module")
def recorded(built_fmus, tmp_path_factory) -> np.ndarray:
    """The supervisor's inputs of the first 3 s of the all-pythonfmu paper loop (one row a
    communication point), plus a known current on vc_x, vc_y (0 in the loop) so that its path
    is exercised too."""
    folder = tmp_path_factory.mktemp("rec")
    ssp = pack(folder / "py.ssp", fmu_dir=built_fmus[MODEL].parent, system=PAPER_SSD)
    res = simulate(ssp, stop_time=3.0)
    spec = load_system(REPO / "ssp")
    source = {c.dst_var: f"{c.src}.{c.src_var}" for c in spec.connections if c.dst == "supervisor"}
    t = res["time"]
    cols = []
    for name in SUPERVISOR.input_names:
        if name in source:
            cols.append(res[source[name]])
        elif name == "vc_x":
            cols.append(0.2 * np.sin(0.9 * t))
        elif name == "vc_y":
            cols.append(-0.1 * np.ones_like(t))
        else:
            cols.append(np.zeros_like(t))
    assert PLANT.output_names  # the recording is of the plant's outputs
    return np.stack(cols, axis=1)[:-1]


def _compare(c_out, py_out, tol=1e-9):
    (cr, ci), (pr, pi) = c_out, py_out
    np.testing.assert_array_equal(ci, pi)  # selected, n_switches (and per DOF) every step
    scale = np.maximum(1.0, np.abs(pr))
    err = np.abs(cr - pr) / scale
    assert err.max() <= tol, (REALS[int(err.max(axis=0).argmax())], err.max())
    return err.max()


ALONE = [
    {},                                                    # the paper's defaults
    {"n_candidates": 200, "seed": 3, "hysteresis": 0.0},   # every better candidate is taken
    {"measured_force": 0, "seed": 4},                      # the force is our own last output
    {"forgetting": 2.0, "alpha": 1e-10, "seed": 2},        # fading memory
    {"selection": 1, "n_candidates": 100, "seed": 3},      # per DOF (issue 13)
    {"selection": 1, "forgetting": 1.0, "seed": 4},        # per DOF, fading memory
    {"cost_form": 1, "n_candidates": 100, "seed": 2},      # Gram matrices, joint
    {"cost_form": 1, "selection": 1, "forgetting": 0.5, "alpha": 0.0, "hysteresis": 0.0},
    {"cost_form": 1, "refine_period": 0.25, "refine_fraction": 0.5, "seed": 3},
    {"cost_form": 1, "selection": 1, "refine_period": 0.2, "n_candidates": 30},
    {"cost_form": 1, "continuous": 1, "seed": 2},
    {"cost_form": 1, "continuous": 1, "selection": 1, "alpha": 0.0, "hysteresis": 0.01},
    {"cost_form": 1, "continuous": 1, "refine_period": 0.3, "forgetting": 0.2},
]


@pytest.mark.parametrize("params", ALONE, ids=["paper", "n200", "own-force", "forgetting",
                                               "per-dof", "per-dof-forgetting", "gram",
                                               "gram-per-dof-forgetting", "refine",
                                               "refine-per-dof", "continuous",
                                               "continuous-per-dof", "continuous-refine"])
def test_alone_on_recorded_inputs_equals_the_pythonfmu_supervisor(c_fmus, built_fmus, recorded,
                                                                   params, tmp_path):
    py = Slave(built_fmus[MODEL], str(tmp_path / "py"), params)
    c = Slave(c_fmus[MODEL], str(tmp_path / "c"), params)
    py_out, c_out = py.run(recorded), c.run(recorded)
    _compare(c_out, py_out)
    assert py_out[1][-1, 1] >= 1  # switches happen: the comparison is of a changing selection
    if params.get("refine_period"):  # refinements happen: estimates off the initial bank
        p = {**SUPERVISOR.defaults(), **params}
        initial = draw_bank({q: (p[f"{q}_min"], p[f"{q}_max"]) for q in PARAMETER_ORDER},
                            p["n_candidates"], p["seed"])
        hats = c_out[0][:, 4:12]
        assert not np.isin(hats, initial).all(axis=1).all()
    for s in (py, c):
        s.close()


def test_bank_file_equals_the_drawn_bank_and_load_bank(c_fmus, built_fmus, recorded, tmp_path):
    """A bank written by write_bank of draw_bank(bounds, 20, 5), with a byte-order mark, its
    columns permuted, blank lines and CRLF, gives the same run as n_candidates = 20, seed = 5,
    and the same as the pythonfmu supervisor on that file."""
    defaults = SUPERVISOR.defaults()
    bounds = {p: (defaults[f"{p}_min"], defaults[f"{p}_max"]) for p in PARAMETER_ORDER}
    bank = draw_bank(bounds, 20, 5)
    order = [7, 0, 3, 1, 6, 2, 5, 4]
    lines = [",".join(PARAMETER_ORDER[j] for j in order)]
    lines += [",".join(repr(float(row[j])) for j in order) for row in bank]
    path = tmp_path / "bank.csv"
    path.write_bytes(b"\xef\xbb\xbf" + "\r\n\r\n".join(lines).encode() + b"\r\n \r\n")
    np.testing.assert_array_equal(load_bank(path), bank)  # the reference reads it so
    rows = recorded[:1500]
    drawn = Slave(c_fmus[MODEL], str(tmp_path / "a"), {"n_candidates": 20, "seed": 5}).run(rows)
    from_file = Slave(c_fmus[MODEL], str(tmp_path / "b"), {"bank_file": str(path)}).run(rows)
    py = Slave(built_fmus[MODEL], str(tmp_path / "c"), {"bank_file": str(path)}).run(rows)
    for got, want in zip(from_file, drawn, strict=True):
        np.testing.assert_array_equal(got, want)
    _compare(from_file, py)
    # the estimates are the bank's rows (in PARAMETER_ORDER), whatever the file's column order
    sel = from_file[1][-1, 0]
    np.testing.assert_array_equal(from_file[0][-1, 4:12], bank[sel])


# ------------------------------------------------------------------------------ bad input


BAD = [
    {"Lambda1": -1.0}, {"Lambda2": 0.0}, {"alpha": math.nan}, {"alpha": -1e-9},
    {"rho": math.inf}, {"hysteresis": -0.5}, {"measured_force": 2}, {"n_candidates": 0},
    {"n_candidates": 1_000_001}, {"seed": -1}, {"M22_min": 130.0}, {"D44_max": 0.0},
    {"selection": 2}, {"cost_form": -1}, {"continuous": 3}, {"forgetting": -1.0},
    {"refine_period": -0.5}, {"refine_fraction": 1.0}, {"refine_period": 1.0},
    {"continuous": 1},
]


def _c_messages(c_fmus, params, folder):
    """The fmi2Error messages of the C FMU at exit-initialization with ``params``."""
    messages: list[tuple[int, str]] = []
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode") as exc:
        Slave(c_fmus[MODEL], folder, params, messages)
    assert exc.value.status == 3  # fmi2Error, not fmi2Fatal
    return [m for s, m in messages if s == 3]


@pytest.mark.parametrize("params", BAD, ids=[",".join(p) + f"-{i}" for i, p in enumerate(BAD)])
def test_a_bad_parameter_is_fmi2Error_with_the_cores_message(c_fmus, params, tmp_path):
    with pytest.raises(ParameterError) as ref:
        Supervisor(params)
    messages = _c_messages(c_fmus, params, str(tmp_path))
    assert messages == [str(ref.value)]


def _bad_bank(tmp_path, case: str):
    path = tmp_path / f"{case}.csv"
    header = ",".join(PARAMETER_ORDER)
    good = ",".join(["10.0"] * 8)
    if case == "folder":
        path.mkdir()
    elif case == "missing":
        pass
    elif case == "header":
        path.write_text("M11,D11,M22,D22,M33,D33,M44,M44\n" + good + "\n")
    elif case == "short-row":
        path.write_text(header + "\n" + good + "\n\n" + "1,2,3\n")
    elif case == "not-a-number":
        path.write_text(header + "\n" + good + "\n" + good + "\n" + good.replace("10.0", "x", 1))
    elif case == "negative":
        path.write_text(header + "\n" + good + "\n" + good.replace("10.0", "-2.5", 1) + "\n")
    elif case == "not-utf8":
        path.write_bytes(header.encode() + b"\n\xff\xfe1,2\n")
    elif case == "empty":
        path.write_text("\n \n")
    elif case == "no-rows":
        path.write_text(header + "\n")
    elif case == "too-big":
        with path.open("wb") as f:
            f.truncate(MAX_BANK_BYTES + 1)  # sparse: no disk used
    return path


BANK_CASES = ["folder", "missing", "header", "short-row", "not-a-number", "negative",
              "not-utf8", "empty", "no-rows", "too-big"]


@pytest.mark.parametrize("case", BANK_CASES)
def test_a_bad_bank_file_is_fmi2Error_naming_it(c_fmus, case, tmp_path):
    path = _bad_bank(tmp_path, case)
    with pytest.raises(ParameterError) as ref:
        load_bank(path)
    messages = _c_messages(c_fmus, {"bank_file": str(path)}, str(tmp_path / "x"))
    assert len(messages) == 1 and messages[0].startswith(f"bank_file {path}"), messages
    want = str(ref.value)
    if case in ("missing", "not-utf8"):  # the reason's wording is the platform's / codec's
        assert messages[0].split(":")[1] == want.split(":")[1], (messages, want)
    else:
        assert messages[0] == want


def test_write_bank_round_trips_through_the_c_reader(c_fmus, recorded, tmp_path):
    """Banks as the project writes them (write_bank) with awkward numbers: the C reader gives
    the estimates bit for bit."""
    bank = np.array([[1e-300, 5e-324 * 3, 1.0000000000000002, 123456789.125, 0.1, 0.2, 0.3,
                      7.0]] * 2)
    bank[1] = bank[1][::-1]
    path = tmp_path / "b.csv"
    write_bank(path, bank)
    s = Slave(c_fmus[MODEL], str(tmp_path / "x"), {"bank_file": str(path)})
    s.fmu.setReal(s.ins, recorded[0].tolist())
    hats = s.fmu.getReal([s.vr[f"{p}_hat"] for p in PARAMETER_ORDER])
    assert hats == bank[0].tolist()


# ------------------------------------------------------------------------------ FMU state


def test_fmu_state_round_trips_also_into_a_fresh_instance(c_fmus, recorded, tmp_path):
    params = {"n_candidates": 50, "seed": 2, "forgetting": 0.5}
    a = Slave(c_fmus[MODEL], str(tmp_path / "a"), params)
    a.run(recorded[:300])
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())

    def more(s):
        out = []
        for k, row in enumerate(recorded[300:600].tolist(), start=300):
            s.fmu.setReal(s.ins, row)
            out.append(s.fmu.getReal(s.reals) + s.fmu.getInteger(s.ints))
            s.fmu.doStep(k * H, H)
        return out

    first = more(a)
    a.fmu.setFMUstate(a.fmu.deSerializeFMUstate(blob))
    assert more(a) == first
    b = Slave(c_fmus[MODEL], str(tmp_path / "b"), {})  # 20 candidates of seed 1
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    assert more(b) == first


# ------------------------------------------------------------------------------ closed loop


@pytest.fixture(scope="module")
def archives(c_fmus, built_fmus, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ssp")
    py_dir = built_fmus[MODEL].parent
    return {"c": pack(folder / "c.ssp", fmu_dir=c_fmus[MODEL].parent, system=PAPER_SSD),
            "py": pack(folder / "py.ssp", fmu_dir=py_dir, system=PAPER_SSD),
            # the C supervisor in the pythonfmu loop (what this file's C code alone decides)
            "mixed": pack(folder / "mixed.ssp", fmu_dir=py_dir, system=PAPER_SSD,
                          fmus={"supervisor": c_fmus[MODEL]})}


def _switch_times(res) -> np.ndarray:
    n = np.asarray(res["supervisor.n_switches"])
    return np.asarray(res["time"])[1:][np.diff(n) != 0]


def _loop_agrees(archives, stop, algorithm, settings=(), kind="c"):
    c = simulate(archives[kind], stop_time=stop, algorithm=algorithm, settings=list(settings))
    py = simulate(archives["py"], stop_time=stop, algorithm=algorithm, settings=list(settings))
    assert c.extra["models"] == py.extra["models"]
    np.testing.assert_array_equal(c["supervisor.selected"], py["supervisor.selected"])
    np.testing.assert_array_equal(c["supervisor.n_switches"], py["supervisor.n_switches"])
    np.testing.assert_array_equal(_switch_times(c), _switch_times(py))
    for name in PLANT.output_names:
        a, b = np.asarray(c[f"plant.{name}"]), np.asarray(py[f"plant.{name}"])
        assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))) <= 1e-9, name
    return py


def _is_c(archive) -> bool:
    import zipfile

    with zipfile.ZipFile(archive) as z:
        names = [n for n in z.namelist() if n.endswith(".fmu")]
        inner = [zipfile.ZipFile(z.open(n)).namelist() for n in names]
    return all(any(m.startswith("sources/") for m in fmu) for fmu in inner) and len(names) == 3


@pytest.mark.slow
def test_paper_scenario_all_c_loop_equals_the_pythonfmu_loop(archives):
    assert _is_c(archives["c"]) and not _is_c(archives["py"])
    py = _loop_agrees(archives, 20.0, "gauss-seidel")
    assert int(py["supervisor.n_switches"][-1]) >= 1


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3, 4])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_banks_of_seeds_2_to_4_agree(archives, seed, algorithm):
    py = _loop_agrees(archives, 3.0, algorithm, [f"supervisor.seed={seed}"])
    assert int(py["supervisor.n_switches"][-1]) >= 1


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_1000_candidates_agree(archives, algorithm):
    py = _loop_agrees(archives, 3.0, algorithm,
                      ["supervisor.n_candidates=1000", "supervisor.seed=2"])
    assert int(py["supervisor.n_switches"][-1]) >= 1


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_c_supervisor_in_the_pythonfmu_loop_agrees(archives, algorithm):
    """The C supervisor alone swapped into the pythonfmu loop (seed 3, 1000 candidates)."""
    py = _loop_agrees(archives, 2.0, algorithm,
                      ["supervisor.n_candidates=1000", "supervisor.seed=3"], kind="mixed")
    assert int(py["supervisor.n_switches"][-1]) >= 1
