"""The FMI engine (fmpy) against the native engine as a second engine; multi-rate stepping; how
FMUs are found; mid-run failures; bad input through the CLI."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from auvcosim.cli import main
from auvcosim.cosim.fmi import FmuUnit
from auvcosim.errors import FmuError
from auvcosim.model.variables import PLANT, SUPERVISOR
from auvcosim.results.summary import read_csv
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp import load_system
from auvcosim.ssp.pack import pack
from auvcosim.ssp.read import locate_fmu

REPO = Path(__file__).resolve().parents[2]
PLANT_OUTPUTS = [f"plant.{n}" for n in PLANT.output_names]


@pytest.fixture(scope="module")
def system(system_with_fmus) -> Path:
    """The committed ``ssp/`` folder with the freshly built FMUs in its ``resources/``."""
    return system_with_fmus


def _copy_system(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


# ------------------------------------------------------------------------ agreement


@pytest.mark.slow
def test_gauss_seidel_fmi_agrees_with_native_over_the_paper_scenario(system):
    """Same algorithm, same cores, values carried by FMI: every plant output agrees to 1e-9
    over the whole 20 s scenario (default steps), and the supervisor picks the same
    candidates at the same times."""
    native = simulate(system, RunOptions(engine="native"))
    fmi = simulate(system, RunOptions(engine="fmi"))
    assert fmi.complete and fmi.extra["engine"] == "fmi"
    assert fmi.names == native.names
    np.testing.assert_array_equal(fmi["time"], native["time"])
    assert fmi["time"][-1] == 20.0
    for col in PLANT_OUTPUTS:
        np.testing.assert_allclose(fmi[col], native[col], rtol=0, atol=1e-9, err_msg=col)
    np.testing.assert_array_equal(fmi["supervisor.selected"], native["supervisor.selected"])
    np.testing.assert_array_equal(fmi["supervisor.n_switches"], native["supervisor.n_switches"])


def test_jacobi_fmi_agrees_with_native(system):
    native = simulate(system, RunOptions(engine="native", algorithm="jacobi", stop_time=1.0))
    fmi = simulate(system, RunOptions(engine="fmi", algorithm="jacobi", stop_time=1.0))
    for col in PLANT_OUTPUTS + ["supervisor.Tx", "supervisor.Tpsi"]:
        np.testing.assert_allclose(fmi[col], native[col], rtol=1e-12, atol=1e-9, err_msg=col)


def test_jacobi_lags_the_feedthrough_by_one_step(system):
    """Jacobi: the force recorded at t_k was computed from eta(t_{k-1}); Gauss-Seidel: from
    eta(t_k). Checked on the FMI engine by the computed-torque law itself, per DOF: the
    supervisor's T at row k equals Mh (eta_des_dd + L1 e_d + L2 e) + Dh |eta_d| eta_d with the
    estimates of row k and the plant's and trajectory's outputs of row k (Gauss-Seidel) or of
    row k - 1 (Jacobi), and not the other way round."""
    runs = {a: simulate(system, RunOptions(engine="fmi", algorithm=a, stop_time=0.05))
            for a in ("gauss-seidel", "jacobi")}
    k = np.arange(1, len(runs["jacobi"]["time"]))
    params = {"x": ("M11", "D11"), "y": ("M22", "D22"), "z": ("M33", "D33"),
              "psi": ("M44", "D44")}

    def law(res, dof: str, inputs: np.ndarray) -> np.ndarray:
        m, d = params[dof]
        eta, eta_d = res[f"plant.{dof}"][inputs], res[f"plant.{dof}_dot"][inputs]
        e = res[f"trajectory.{dof}_des"][inputs] - eta
        e_d = res[f"trajectory.{dof}_des_dot"][inputs] - eta_d
        return res[f"supervisor.{m}_hat"][k] * (res[f"trajectory.{dof}_des_ddot"][inputs]
                                                + 25.0 * e_d + 625.0 * e) \
            + res[f"supervisor.{d}_hat"][k] * np.abs(eta_d) * eta_d

    for algorithm, own, other in (("gauss-seidel", k, k - 1), ("jacobi", k - 1, k)):
        res = runs[algorithm]
        for dof in params:
            force = res[f"supervisor.T{dof}"][k]
            np.testing.assert_allclose(force, law(res, dof, own), rtol=1e-13, atol=1e-9,
                                       err_msg=f"{algorithm} {dof}")
            assert np.max(np.abs(force - law(res, dof, other))) > 1e-3, (algorithm, dof)
    # initialization propagates both: row 0 is the same law on row 0's values
    assert runs["gauss-seidel"]["supervisor.Tx"][0] == runs["jacobi"]["supervisor.Tx"][0]


def test_plant_communication_step_of_10ms_with_1ms_internal_step_changes_nothing(system):
    """Supervisor at 10 ms holds the force over 10 ms; the plant integrates with h_int = 1 ms
    either in ten 1 ms communication steps or in one 10 ms step: the same arithmetic, so the
    same result to rounding (compared at the 10 ms points, where both are defined)."""
    common = dict(engine="fmi", stop_time=2.0, settings=["plant.h_int=0.001"])
    fine = simulate(system, RunOptions(steps={"supervisor": 0.01, "plant": 0.001}, **common))
    coarse = simulate(system, RunOptions(steps={"supervisor": 0.01, "plant": 0.01}, **common))
    assert coarse.steps["plant"] == 0.01 and fine.steps["plant"] == 0.001
    for col in PLANT_OUTPUTS + ["supervisor.Tx", "supervisor.Ty", "supervisor.selected"]:
        np.testing.assert_allclose(coarse[col][::10], fine[col][::10], rtol=1e-12, atol=1e-9,
                                   err_msg=col)
    # in between, the coarse plant's outputs are held (zero-order hold of the master)
    np.testing.assert_array_equal(coarse["plant.x"][1:10], coarse["plant.x"][0])
    # and the multi-rate FMI run is the native engine's multi-rate run
    native = simulate(system, RunOptions(steps={"supervisor": 0.01, "plant": 0.01},
                                         **{**common, "engine": "native"}))
    np.testing.assert_allclose(coarse["plant.x"], native["plant.x"], rtol=0, atol=1e-9)


def test_time_is_drift_free(system):
    res = simulate(system, RunOptions(engine="fmi", stop_time=0.3, steps={"supervisor": 0.003}))
    np.testing.assert_array_equal(res["time"], np.arange(301) * 1e-3)


def test_integer_outputs_are_read_as_integers(system):
    res = simulate(system, RunOptions(engine="fmi", stop_time=0.5))
    native = simulate(system, RunOptions(engine="native", stop_time=0.5))
    sel = res["supervisor.selected"]
    assert np.all(sel == np.round(sel)) and 0 <= sel.min() and sel.max() < 20
    np.testing.assert_array_equal(sel, native["supervisor.selected"])


def test_archive_and_folder_run_the_same(system, tmp_path):
    ssp = pack(tmp_path / "AUV.ssp", fmu_dir=tmp_path / "none", system=system)
    a = simulate(ssp, RunOptions(engine="fmi", stop_time=0.2))
    b = simulate(system, RunOptions(engine="fmi", stop_time=0.2))
    for col in a.names:
        np.testing.assert_array_equal(a[col], b[col], err_msg=col)


def test_parameter_overrides_reach_the_fmus(system):
    """``--set`` on a parameter and on an unconnected input's start value: the FMI run equals
    the native run with the same settings (and differs from the nominal run)."""
    settings = ["plant.M11=150", "plant.x0=2.5", "plant.TEy=40", "supervisor.seed=7"]
    fmi = simulate(system, RunOptions(engine="fmi", stop_time=0.3, settings=settings))
    native = simulate(system, RunOptions(engine="native", stop_time=0.3, settings=settings))
    assert fmi["plant.x"][0] == 2.5
    for col in PLANT_OUTPUTS:
        np.testing.assert_allclose(fmi[col], native[col], rtol=0, atol=1e-9, err_msg=col)
    nominal = simulate(system, RunOptions(engine="fmi", stop_time=0.3))
    assert np.max(np.abs(nominal["plant.y"] - fmi["plant.y"])) > 1e-6


def test_progress_is_reported_to_the_end(system):
    calls = []
    simulate(system, RunOptions(engine="fmi", stop_time=0.1),
             progress=lambda k, n: calls.append((k, n)))
    assert calls[0] == (1, 100) and calls[-1] == (100, 100) and len(calls) == 100


def test_cli_writes_results_and_summary(system, tmp_path, capsys):
    out, summ = tmp_path / "r.csv", tmp_path / "s.json"
    rc = main(["simulate", str(system), "--stop-time", "0.2", "--output-file", str(out),
               "--summary", str(summ)])
    assert rc == 0
    assert "fmi/gauss-seidel" in capsys.readouterr().out
    data = read_csv(out)
    assert data["time"][-1] == pytest.approx(0.2) and "plant.x_ddot" in data.dtype.names


# ------------------------------------------------------------------------ finding FMUs


def test_fmus_not_next_to_the_ssd_are_found_in_build_fmus(built_fmus, tmp_path, monkeypatch):
    repo = tmp_path / "repo"
    _copy_system(REPO / "ssp", repo / "ssp")
    (repo / "build" / "fmus").mkdir(parents=True)
    for fmu in built_fmus.values():
        shutil.copy(fmu, repo / "build" / "fmus" / fmu.name)
    # from anywhere: build/fmus next to the SSD's folder
    monkeypatch.chdir(tmp_path)
    spec = load_system(repo / "ssp")
    assert locate_fmu(spec, "plant").resolve() == (repo / "build/fmus/AuvPlant.fmu").resolve()
    # from the working directory's build/fmus first
    other = tmp_path / "other"
    (other / "build" / "fmus").mkdir(parents=True)
    shutil.copy(built_fmus["AuvPlant"], other / "build" / "fmus" / "AuvPlant.fmu")
    monkeypatch.chdir(other)
    assert locate_fmu(spec, "plant").resolve() == (other / "build/fmus/AuvPlant.fmu").resolve()
    res = simulate(repo / "ssp", RunOptions(engine="fmi", stop_time=0.01))
    assert res.complete


def test_cli_missing_fmu_is_bad_input(tmp_path, monkeypatch, capsys):
    _copy_system(REPO / "ssp", tmp_path / "ssp")
    monkeypatch.chdir(tmp_path)
    rc = main(["simulate", str(tmp_path / "ssp"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "FMU not found: resources/AuvPlant.fmu" in err and "auvcosim build-fmus" in err


def test_fmu_that_is_not_the_one_the_ssd_describes(system, built_fmus, tmp_path, capsys):
    """resources/AuvPlant.fmu holding another model: its variables do not match the SSD's
    connectors."""
    sysdir = _copy_system(system, tmp_path / "s")
    shutil.copy(built_fmus["ReferenceTrajectory"], sysdir / "resources" / "AuvPlant.fmu")
    rc = main(["simulate", str(sysdir), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "plant" in err and "AuvPlant.fmu" in err and "connector" in err


def test_file_that_is_not_an_fmu(system, tmp_path, capsys):
    sysdir = _copy_system(system, tmp_path / "s")
    (sysdir / "resources" / "AuvPlant.fmu").write_text("not a zip")
    rc = main(["simulate", str(sysdir), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "not an FMU" in err and "AuvPlant.fmu" in err


def test_unit_of_an_fmu_that_is_not_ours_checks_its_model_description(built_fmus):
    """Without our table the unit takes inputs, outputs and feedthrough from the model
    description and checks every setting against it."""
    path = built_fmus["UnfalsifiedSupervisor"]
    with pytest.raises(FmuError, match="no variable 'gain'"):
        FmuUnit("sup", path, settings={"gain": 1.0})
    with pytest.raises(FmuError, match="output"):
        FmuUnit("sup", path, settings={"Tx": 1.0})
    with pytest.raises(FmuError, match="is not an Integer"):
        FmuUnit("sup", path, settings={"seed": 2.5})
    unit = FmuUnit("sup", path, settings={"seed": 3, "bank_file": "", "alpha": 1e-15})
    try:
        assert set(unit.input_names) == set(SUPERVISOR.input_names)
        assert set(unit.output_names) == set(SUPERVISOR.output_names)
        assert unit.feedthrough  # T depends on the measured inputs
    finally:
        unit.terminate()
    unit.terminate()  # idempotent


# ------------------------------------------------------------------------ failures


def test_fmu_failing_mid_run_exits_1_with_partial_marked_results(system, tmp_path, capsys):
    """A disturbance so large that the plant's explicit RK4 goes unstable a few steps in."""
    out = tmp_path / "r.csv"
    rc = main(["simulate", str(system), "--set", "plant.TEx=5e9", "--stop-time", "1",
               "--output-file", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1
    first = err.splitlines()[0]
    assert "plant failed at t = " in first and "AuvPlant.fmu" in first and "log:" in first
    assert "log: [" in first  # the FMU's own last log message(s)
    lines = out.read_text().splitlines()
    assert lines[-1].startswith("# INCOMPLETE: plant failed at t = ")
    data = read_csv(out)
    t_fail = float(first.split("t = ")[1].split(" s")[0])
    assert 0 < t_fail < 1
    np.testing.assert_array_equal(data["time"], np.arange(len(data)) * 1e-3)
    assert data["time"][-1] == pytest.approx(t_fail)
    assert np.all(np.isfinite(data["plant.x"]))


def test_run_failure_keeps_the_partial_result(system):
    from auvcosim.errors import RunFailure

    with pytest.raises(RunFailure) as info:
        simulate(system, RunOptions(engine="fmi", settings=["plant.TEx=5e9"], stop_time=1.0))
    failure = info.value
    assert failure.unit == "plant" and 0 < failure.time < 1
    assert not failure.result.complete and failure.result["time"][-1] == failure.time


# ------------------------------------------------------------------------ bad input


def _ssd(folder: Path) -> Path:
    return folder / "SystemStructure.ssd"


def _break_ssd_xml(d):
    _ssd(d).write_text(_ssd(d).read_text()[:500])


def _drop_connector_kind(d):
    _edit(_ssd(d), '<ssd:Connector name="Tx" kind="input">', '<ssd:Connector name="Tx">')


def _unknown_connector(d):
    _edit(_ssd(d), 'startConnector="x" endElement="supervisor" endConnector="x"',
          'startConnector="x" endElement="supervisor" endConnector="x_hat"')


def _wrong_causality(d):
    _edit(_ssd(d), 'startElement="supervisor" startConnector="Tx" endElement="plant"',
          'startElement="plant" startConnector="Tx" endElement="plant"')


def _break_ssv(d):
    (d / "resources" / "plant_nominal.ssv").write_text("<ssv:ParameterSet")


def _unknown_ssv_parameter(d):
    _edit(d / "resources" / "plant_nominal.ssv", 'name="M11"', 'name="M99"')


def _ssv_schema(d):
    _edit(d / "resources" / "plant_nominal.ssv", '<ssv:Real value="100.0" />',
          '<ssv:Float value="100.0" />')


def _missing_ssv(d):
    (d / "resources" / "trajectory_circle.ssv").unlink()


@pytest.mark.parametrize(("edit", "match"), [
    (_break_ssd_xml, "malformed XML"),
    (_drop_connector_kind, "schema"),
    (_unknown_connector, "no connector 'x_hat'"),
    (_wrong_causality, "plant.Tx is an input"),
    (_break_ssv, "plant_nominal.ssv"),
    (_unknown_ssv_parameter, "M99"),
    (_ssv_schema, "plant_nominal.ssv"),
    (_missing_ssv, "trajectory_circle.ssv"),
])
def test_cli_bad_system_description_exits_2(edit, match, system, tmp_path, capsys):
    sysdir = _copy_system(system, tmp_path / "s")
    edit(sysdir)
    rc = main(["simulate", str(sysdir), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and match in err, err


def test_cli_missing_system_description(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "none.ssd")]) == 2
    assert "none.ssd" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["simulate", str(tmp_path / "empty")]) == 2
    assert "SystemStructure.ssd" in capsys.readouterr().err


# ------------------------------------------------------------------------ algorithm details


class _Counter:
    """A unit whose output is finalised in exitInitializationMode and counts its steps."""

    def __init__(self, name, feedthrough=False):
        self.name, self.feedthrough = name, feedthrough
        self.input_names, self.output_names = ("u",), ("y",)
        self.y, self.u, self.seen = 0.0, 0.0, []

    def enter_initialization(self, t0, stop=None):
        self.y = -1.0  # provisional value during initialization

    def exit_initialization(self):
        self.y = 0.0

    def set_inputs(self, index, values):
        self.u = float(values[0])

    def get_outputs(self):
        return np.array([self.y])

    def do_step(self, t, h):
        self.seen.append((round(t, 12), self.u))
        self.y += 1.0

    def terminate(self):
        pass


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_outputs_after_initialization_are_what_the_first_step_sees(algorithm):
    from auvcosim.cosim.algorithm import run
    from auvcosim.ssp import Connection

    a, b = _Counter("a"), _Counter("b")
    res = run({"a": a, "b": b}, [Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u")],
              start=0.0, stop=0.003, base_step=0.001, steps={}, algorithm=algorithm)
    np.testing.assert_array_equal(res["a.y"], [0, 1, 2, 3])
    assert a.seen[0] == (0.0, 0.0) and b.seen[0] == (0.0, 0.0)  # not the provisional -1
    assert b.seen[1:] == [(0.001, 1.0), (0.002, 2.0)]  # each step sees the last point's output
