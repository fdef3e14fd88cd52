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
import os
import sys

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

from auvcosim.model.errors import ParameterError
from auvcosim.model.parameters import PARAMETER_ORDER
from auvcosim.model.supervisor import (
    MAX_BANK_BYTES,
    MAX_CANDIDATES,
    Supervisor,
    draw_bank,
    load_bank,
    write_bank,
)
from auvcosim.model.variables import PLANT, SUPERVISOR
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp.pack import pack
from auvcosim.ssp.read import load_system

MODEL = "UnfalsifiedSupervisor"
LOOP = ("AuvPlant", "ReferenceTrajectory", MODEL)
H = 0.001
#: the paper scenario's system (the variants need more FMUs)
PAPER_SSD = REPO / "ssp" / "SystemStructure.ssd"
INTEGERS = ("selected", "n_switches", "selected_x", "selected_y", "selected_z", "selected_psi")
REALS = tuple(n for n in SUPERVISOR.output_names if n not in INTEGERS)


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
    res = simulate(ssp, RunOptions(stop_time=3.0))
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
    # the modes that draw check seed and bounds before n_candidates, the paper's after
    {"cost_form": 1, "refine_period": 1.0, "n_candidates": 0, "seed": -3},
    {"cost_form": 1, "continuous": 1, "n_candidates": 0, "D33_min": -1.0},
    {"n_candidates": 0, "seed": -3},
    {"bank_file": "/nonexistent.csv", "seed": -3},
    {"bank_file": "/nonexistent.csv", "seed": -3, "cost_form": 1, "refine_period": 1.0},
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
    if case == "missing" and sys.platform != "linux":  # the reason: glibc's words in both
        assert messages[0].split(" (")[0] == want.split(" (")[0], (messages, want)
    else:
        assert messages[0] == want


def test_a_bank_file_of_more_than_max_candidates_rows_is_refused(c_fmus, tmp_path):
    """MAX_CANDIDATES + 1 rows (load_bank's cap, message as load_bank words it; the numpy
    reader is not run on 10^6 rows here)."""
    path = tmp_path / "huge.csv"
    path.write_text(",".join(PARAMETER_ORDER) + "\n" + "1,1,1,1,1,1,1,1\n" * (MAX_CANDIDATES + 1))
    messages = _c_messages(c_fmus, {"bank_file": str(path)}, str(tmp_path / "x"))
    assert messages == [f"bank_file {path}: more than {MAX_CANDIDATES} candidate rows (the "
                        "limit of n_candidates)"]


def test_a_bank_file_named_with_percent_signs_is_named_as_it_is(c_fmus, tmp_path):
    """FMI 2.0 loggers are printf-like and the layer hands them the message as the format: a
    '%' of the file name must not be read as a conversion (it crashed the host). Run in a child
    process, so that a regression fails this test only."""
    import subprocess
    import sys

    folder = tmp_path / "100%s_%n"
    folder.mkdir()
    path = folder / "b%d.csv"
    path.write_text("M11\n")
    paths = [str(REPO / "tests" / "c"), str(REPO / "tests")]  # the module and its conftest
    code = (f"import sys; sys.path[:0] = {paths!r}; "
            "import test_c_supervisor as t; from pathlib import Path; m = []\n"
            f"try: t.Slave(Path({str(c_fmus[MODEL])!r}), {str(tmp_path / 'x')!r}, "
            f"{{'bank_file': {str(path)!r}}}, m)\n"
            "except Exception: pass\n"
            "print(repr(m))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == repr([(3, f"bank_file {path}: header must be "
                                            "M11,D11,M22,D22,M33,D33,M44,D44, got M11")])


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


@pytest.mark.parametrize("params", [
    {"n_candidates": 50, "seed": 2, "forgetting": 0.5},
    {"selection": 1, "n_candidates": 40},
    {"cost_form": 1, "selection": 1, "refine_period": 0.1, "continuous": 1, "seed": 7},
], ids=["paper-forgetting", "per-dof", "gram-refine-continuous"])
def test_fmu_state_round_trips_also_into_a_fresh_instance(c_fmus, recorded, tmp_path, params):
    """Serialize after 300 steps, run 300 more (refinements included), restore in the same
    instance and in a fresh one configured otherwise: the 300 steps repeat bit for bit."""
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
    c = simulate(archives[kind], RunOptions(stop_time=stop, algorithm=algorithm,
                                            settings=list(settings)))
    py = simulate(archives["py"], RunOptions(stop_time=stop, algorithm=algorithm,
                                             settings=list(settings)))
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


# ------------------------------------------------------------------------------ memory safety

DRIVER = r"""
/* Drives one supervisor FMU: parameters from argv, the inputs of a binary file of doubles
 * (rows of 31), the FMU state saved at the middle row, set again at the end and the second
 * half run once more; exit 1 if exit-initialization fails (after freeing the instance). */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String msg, ...) {
    (void)e; (void)n; (void)c;
    fprintf(stderr, "[%d] %s\n", (int)s, msg);
}

#define F(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)

int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    F(Instantiate); F(SetupExperiment); F(EnterInitializationMode); F(ExitInitializationMode);
    F(SetReal); F(SetInteger); F(SetString); F(GetReal); F(GetInteger); F(DoStep);
    F(GetFMUstate); F(SetFMUstate); F(SerializedFMUstateSize); F(SerializeFMUstate);
    F(DeSerializeFMUstate); F(FreeFMUstate); F(Terminate); F(FreeInstance);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("sup", fmi2CoSimulation, argv[2], argv[3], &cb, 0, 0);
    FILE *fp = fopen(argv[4], "rb");
    size_t rows = (size_t)atol(argv[5]);
    double *u = malloc(rows * 31 * sizeof(double)), y[17];
    fmi2ValueReference in[31], out[17], iout[6];
    int yi[6];
    if (fread(u, sizeof(double), rows * 31, fp) != rows * 31) return 2;
    fclose(fp);
    for (int i = 0; i < 31; i++) in[i] = (fmi2ValueReference)i;
    for (int i = 0; i < 17; i++) out[i] = (fmi2ValueReference)(31 + i);
    for (int i = 0; i < 6; i++) iout[i] = (fmi2ValueReference)(46 + i);
    SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    EnterInitializationMode(c);
    double h = 0.001;
    for (int k = 6; k < argc; k++) {   /* r:VR=value, i:VR=value, s:VR=text, h:=step */
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[k] + 2);
        const char *v = strchr(argv[k], '=') + 1;
        if (argv[k][0] == 'h') h = atof(v);
        else if (argv[k][0] == 'r') { fmi2Real x = atof(v); SetReal(c, &vr, 1, &x); }
        else if (argv[k][0] == 'i') { fmi2Integer x = atoi(v); SetInteger(c, &vr, 1, &x); }
        else { fmi2String x = v; SetString(c, &vr, 1, &x); }
    }
    if (ExitInitializationMode(c) != fmi2OK) {
        FreeInstance(c);
        free(u);
        dlclose(lib);
        return 1;
    }
    fmi2FMUstate state = NULL;
    fmi2Byte *blob = NULL;
    size_t size = 0, half = rows / 2;
    for (int pass = 0; pass < 2; pass++) {
        for (size_t r = pass ? half : 0; r < rows; r++) {
            if (!pass && r == half) {
                GetFMUstate(c, &state);
                SerializedFMUstateSize(c, state, &size);
                blob = malloc(size);
                SerializeFMUstate(c, state, blob, size);
                FreeFMUstate(c, &state);
            }
            SetReal(c, in, 31, u + r * 31);
            GetReal(c, out, 17, y);
            GetInteger(c, iout, 6, yi);
            if (DoStep(c, r * h, h, fmi2True) > fmi2Warning) {
                Terminate(c);
                FreeInstance(c);
                free(blob);
                free(u);
                return 3;
            }
        }
        if (!pass) {
            DeSerializeFMUstate(c, blob, size, &state);
            SetFMUstate(c, state);
            FreeFMUstate(c, &state);
        }
    }
    printf("%.17g %d\n", y[13], yi[0]);
    free(blob);
    free(u);
    Terminate(c);
    FreeInstance(c);
    dlclose(lib);
    return 0;
}
"""

_SANITIZER_REPORT = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:")


@pytest.fixture(scope="module")
def sanitized(recorded, tmp_path_factory, c_build):
    """The driver and the supervisor compiled with the builder's sanitizers (SANITIZE_FLAGS:
    -fsanitize=address,undefined,float-cast-overflow), the first 800 recorded rows as the
    driver's input."""
    import shutil
    import subprocess
    import zipfile

    from auvcosim.export.c import SANITIZE_FLAGS, fmi2_header_dir

    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    where = tmp_path_factory.mktemp("asan_sup")
    (where / "driver.c").write_text(DRIVER)
    exe = where / "driver"
    subprocess.run(["gcc", "-O1", *SANITIZE_FLAGS,
                    f"-I{fmi2_header_dir()}", "-o", str(exe), str(where / "driver.c"), "-ldl"],
                   check=True)
    fmu = c_build(sanitize=True)[MODEL]
    with zipfile.ZipFile(fmu) as z:
        z.extractall(where / "x")
    md = read_model_description(str(fmu))
    rows = recorded[:800]
    (where / "u.bin").write_bytes(np.ascontiguousarray(rows, dtype="<f8").tobytes())
    lib = where / "x" / "binaries" / "linux64" / f"{MODEL}.so"
    return [str(exe), str(lib), md.guid, (where / "x" / "resources").as_uri(),
            str(where / "u.bin"), str(len(rows))]


def _sanitized_run(sanitized, params: dict, h: float | None = None):
    import subprocess

    args = [] if h is None else [f"h:={h!r}"]
    for k, v in params.items():
        kind = {"Integer": "i", "String": "s", "Real": "r"}[SUPERVISOR[k].type]
        args.append(f"{kind}:{SUPERVISOR.variables.index(SUPERVISOR[k])}={v}")
    proc = subprocess.run(["env", "-i", "ASAN_OPTIONS=detect_leaks=1:halt_on_error=1",
                           "UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1", *sanitized,
                           *args], capture_output=True, text=True, timeout=300)
    for report in _SANITIZER_REPORT:
        assert report not in proc.stderr, proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_sanitized_runs_of_every_mode_and_bank_file_report_nothing(sanitized, tmp_path):
    """Every mode (refinements and continuous candidates included), banks from a file, good
    and bad, and the FMU state round trip under AddressSanitizer and UBSan: no report, no
    leak; a bad bank is refused (exit 1) naming bank_file."""
    good = tmp_path / "bank.csv"
    good.write_text("\ufeffD11,M11,M22,D22,M33,D33,M44,D44\r\n\"5.0\",100,109,400,125,10,28.8,1.8"
                    "\r\n\r\n7,90,110,395,120,8,30,2\n")
    for params in ({}, {"selection": 1, "forgetting": 0.3},
                   {"cost_form": 1, "selection": 1, "refine_period": 0.1, "continuous": 1},
                   {"cost_form": 1, "refine_period": 0.15, "n_candidates": 300},
                   {"bank_file": str(good)}):
        proc = _sanitized_run(sanitized, params)
        assert proc.returncode == 0, (params, proc.stderr[-3000:])
        j_min, selected = proc.stdout.split()
        assert 0.0 <= float(j_min) < math.inf and int(selected) >= -1
    for case in BANK_CASES:
        if case == "too-big":
            continue  # covered above without the sanitizer (a sparse file of 256 MiB)
        (tmp_path / case).mkdir()
        path = _bad_bank(tmp_path / case, case)
        proc = _sanitized_run(sanitized, {"bank_file": str(path)})
        assert proc.returncode == 1 and "bank_file" in proc.stderr, (case, proc.stderr[-2000:])
    os.mkfifo(tmp_path / "fifo")  # no writer: opened non-blocking, refused by its type
    for path in ("/dev/zero", str(tmp_path / "fifo")):
        proc = _sanitized_run(sanitized, {"bank_file": path})
        assert proc.returncode == 1 and "not a regular file" in proc.stderr, proc.stderr[-2000:]


def test_an_overflowing_filter_is_refused_like_the_core_without_undefined_behaviour(sanitized,
                                                                                  c_fmus,
                                                                                  tmp_path):
    """Lambda2 = 1.7e308 passes the parameter checks; over a step h = 2, Lambda2 h overflows
    to inf and expm's scaling exponent ceil(log2(inf)) would be cast to int (undefined: gcc's
    UBSan reports it with float-cast-overflow only, which the sanitizer build enables). Both
    kinds refuse the step with the same message; the sanitized C reports nothing."""
    from auvcosim.model.errors import StepError

    params = {"Lambda2": 1.7e308}
    core = Supervisor(params)
    with pytest.raises(StepError) as ref:
        core.do_step(0.0, 2.0)
    want = ("UnfalsifiedSupervisor: the error filter over a step h = 2.0 is not finite "
            "(Lambda1 = 25.0, Lambda2 = 1.7e+308)")
    assert str(ref.value) == want
    proc = _sanitized_run(sanitized, params, h=2.0)
    assert proc.returncode == 3 and f"[2] {want}" in proc.stderr, proc.stderr[-2000:]
    messages: list[tuple[int, str]] = []
    slave = Slave(c_fmus[MODEL], str(tmp_path), params, messages)
    with pytest.raises(FMICallException):
        slave.fmu.doStep(0.0, 2.0)
    assert messages == [(2, want)]  # fmi2Discard: the state kept
    slave.close()


@pytest.mark.parametrize("swap", [("y", "z"), ("Tz_applied", "vc_x"), ("M22_hat", "D22_hat")])
def test_a_reordered_block_of_value_references_does_not_compile(c_fmus, tmp_path, swap):
    """variables.h asserts at compile time that every block the C code indexes by offset is
    consecutive (C_BLOCKS): a table with two of its variables swapped (the others compile
    as before) stops the build with the block named."""
    import dataclasses
    import shutil
    import subprocess
    import zipfile

    from auvcosim.export.c import C_BLOCKS, variables_h

    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    assert any(swap[0] in block for block in C_BLOCKS[MODEL])
    with zipfile.ZipFile(c_fmus[MODEL]) as z:
        z.extractall(tmp_path)
    src = tmp_path / "sources"
    names = [v.name for v in SUPERVISOR.variables]
    i, j = names.index(swap[0]), names.index(swap[1])
    variables = list(SUPERVISOR.variables)
    variables[i], variables[j] = variables[j], variables[i]

    def compiles(itf) -> subprocess.CompletedProcess[str]:
        (src / "variables.h").write_text(variables_h(itf, "{guid}"))
        return subprocess.run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Werror", "-fsyntax-only",
                               f"-I{src}", str(src / "supervisor.c")], capture_output=True,
                              text=True)

    assert compiles(SUPERVISOR).returncode == 0
    proc = compiles(dataclasses.replace(SUPERVISOR, variables=tuple(variables)))
    quoted = [ln for ln in proc.stderr.splitlines() if "a block the C code indexes" in ln]
    assert proc.returncode != 0 and quoted, proc.stderr
    assert all(f"VR_{swap[0]}" in ln or f"{swap[0]} " in ln for ln in quoted), quoted


def test_the_sources_compile_without_a_warning(c_fmus, tmp_path):
    """The supervisor's C files (supervisor.c, costs.c, refine.c, boxmin.c, bank.c) and random.c
    as the FMU carries them: -std=c99 -Wall -Wextra -pedantic -Werror with gcc (the builder
    compiles them for every platform)."""
    import shutil
    import subprocess
    import zipfile

    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    with zipfile.ZipFile(c_fmus[MODEL]) as z:
        z.extractall(tmp_path)
    src = tmp_path / "sources"
    from auvcosim.export.c import C_SOURCES

    names = [n for n in C_SOURCES[MODEL] if n.endswith(".c")]
    assert {"supervisor.c", "costs.c", "refine.c", "boxmin.c", "bank.c", "random.c"} <= set(names)
    for name in names:
        proc = subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra",
                               "-pedantic", "-Werror", "-c", f"-I{src}", str(src / name), "-o",
                               str(tmp_path / f"{name}.o")], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
