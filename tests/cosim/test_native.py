"""The native engine, the SSP files it reads, the summary metrics and the CLI's bad input."""

import json
from pathlib import Path

import numpy as np
import pytest

from auvcosim.cli import main
from auvcosim.results.summary import read_csv, settle_time, summary
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp import load_system, write_system_folder

REPO = Path(__file__).resolve().parents[2]


def test_committed_ssp_folder_is_what_the_generator_writes(tmp_path):
    write_system_folder(tmp_path)

    def files(root: Path) -> set[str]:
        return {str(p.relative_to(root)) for p in root.rglob("*") if p.suffix in (".ssd", ".ssv")}

    assert files(REPO / "ssp") == files(tmp_path)
    for f in files(tmp_path):
        assert (REPO / "ssp" / f).read_bytes() == (tmp_path / f).read_bytes(), f


def test_system_loads_with_its_bindings():
    spec = load_system(REPO / "ssp")
    assert set(spec.components) == {"plant", "supervisor", "trajectory"}
    assert spec.components["plant"].parameters["M11"] == 100.0
    assert spec.components["supervisor"].parameters["Lambda2"] == 625.0
    assert len(spec.connections) == 16 + 12 + 4  # measured + applied force, reference, force


def test_time_is_drift_free_and_rows_cover_the_run():
    res = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=0.5))
    k = np.arange(len(res.data))
    np.testing.assert_array_equal(res["time"], k * 1e-3)
    assert res["time"][-1] == 0.5


def test_plant_step_of_10ms_with_1ms_internal_step_changes_nothing():
    """Inputs are held over the supervisor's 10 ms step, so stepping the plant 10 x 1 ms or
    1 x 10 ms (with 1 ms internal RK4 steps) is the same arithmetic up to rounding."""
    common = dict(engine="native", stop_time=2.0)
    a = simulate(REPO / "ssp", RunOptions(steps={"supervisor": 0.01, "plant": 0.001}, **common))
    b = simulate(REPO / "ssp", RunOptions(steps={"supervisor": 0.01, "plant": 0.01}, **common))
    np.testing.assert_array_equal(a["time"], b["time"])
    for d in ("x", "y", "z", "psi", "x_dot", "psi_dot", "x_ddot"):
        # compare at the plant's 10 ms communication points (held in between in b)
        np.testing.assert_allclose(a[f"plant.{d}"][::10], b[f"plant.{d}"][::10],
                                   rtol=1e-12, atol=1e-9)


def test_disturbance_start_value_reaches_the_plant():
    free = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=0.2))
    pushed = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=0.2,
                                               settings=["plant.TEx=5000"]))
    assert pushed["plant.x"][-1] > free["plant.x"][-1]


def test_settle_time_definition():
    t = np.arange(10.0)
    err = np.array([5, 3, 0.5, 0.05, 0.2, 0.05, 0.01, 0.0, 0.0, 0.0])
    assert settle_time(t, err, 0.1) == 5.0
    assert settle_time(t, err, 1e-9) == 7.0
    assert settle_time(t, np.ones(10), 0.5) is None


def test_summary_matches_the_result_columns():
    res = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=2.0))
    s = summary(res.data, res.wall_time_s, window=1.0)
    sel = res["supervisor.selected"]
    assert s["selected"] == int(sel[-1])
    assert s["n_switches"] == int(np.count_nonzero(np.diff(sel)))
    tail = res["time"] >= 1.0
    err_x = res["trajectory.x_des"][tail] - res["plant.x"][tail]
    assert s["steady_error_rms"]["x"] == pytest.approx(np.sqrt(np.mean(err_x**2)))
    assert s["peak_force"]["y"] == pytest.approx(np.max(np.abs(res["supervisor.Ty"])))


def test_cli_native_run_writes_csv_and_summary(tmp_path, capsys):
    out, summ = tmp_path / "r.csv", tmp_path / "s.json"
    rc = main(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time", "0.3",
               "--output-file", str(out), "--summary", str(summ), "--quiet"])
    assert rc == 0
    data = read_csv(out)
    assert data.dtype.names[0] == "time" and "supervisor.Tx" in data.dtype.names
    s = json.loads(summ.read_text())
    for key in ("selected", "estimates", "n_switches", "switch_times", "settle_time_0_1m",
                "settle_time_1cm", "steady_error_rms", "peak_force", "wall_time_s"):
        assert key in s


def test_cli_missing_system(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "none.ssd"), "--engine", "native"]) == 2
    assert "none.ssd" in capsys.readouterr().err


def _edited_system(tmp_path, old, new):
    """A copy of ssp/ with one text replacement in its SSD."""
    import shutil

    dst = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", dst)
    ssd = dst / "SystemStructure.ssd"
    text = ssd.read_text()
    assert old in text
    ssd.write_text(text.replace(old, new, 1))
    return dst


def test_second_connection_into_one_input_is_refused(tmp_path, capsys):
    sys_ = _edited_system(
        tmp_path, '<ssd:Connection startElement="plant" startConnector="y" endElement="supervisor" '
                  'endConnector="y" />',
        '<ssd:Connection startElement="plant" startConnector="y" endElement="supervisor" '
        'endConnector="x" />')
    assert main(["simulate", str(sys_), "--engine", "native", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "supervisor.x is already driven by plant.x" in err and len(err.splitlines()) == 1


def test_algebraic_loop_is_bad_input(tmp_path, capsys):
    sys_ = _edited_system(
        tmp_path, '<ssd:Connection startElement="plant" startConnector="x" endElement="supervisor" '
                  'endConnector="x" />',
        '<ssd:Connection startElement="supervisor" startConnector="Tx" endElement="supervisor" '
        'endConnector="x" />')
    assert main(["simulate", str(sys_), "--engine", "native", "--quiet"]) == 2
    assert "algebraic loop" in capsys.readouterr().err


def test_parameter_set_errors_name_the_file(tmp_path, capsys):
    sys_ = _edited_system(tmp_path, "x", "x")
    ssv = sys_ / "resources" / "plant_nominal.ssv"
    ssv.write_text(ssv.read_text().replace('name="M11"', 'name="M99"'))
    assert main(["simulate", str(sys_), "--engine", "native", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "plant_nominal.ssv" in err and "M99" in err


def test_parameter_sets_do_not_change_the_loaded_system(tmp_path):
    from auvcosim.simulation import apply_parameter_sets

    spec = load_system(REPO / "ssp")
    paper = REPO / "ssp" / "resources" / "supervisor_paper_cost.ssv"
    alt = apply_parameter_sets(spec, {"supervisor": paper})
    assert alt.components["supervisor"].parameters["alpha"] == 1e-8
    assert spec.components["supervisor"].parameters["alpha"] == 1e-14


def test_stop_time_must_be_a_whole_number_of_every_step(capsys):
    rc = main(["simulate", str(REPO / "ssp"), "--engine", "native", "--quiet",
               "--stop-time", "0.015", "--step", "plant=0.01"])
    assert rc == 2 and "past the stop time" in capsys.readouterr().err


def test_relative_bank_file_is_found_beside_the_ssd(tmp_path):
    from auvcosim.model.parameters import BOUNDS
    from auvcosim.model.supervisor import draw_bank, write_bank

    sys_ = _edited_system(tmp_path, "x", "x")
    bank = draw_bank(BOUNDS, 3, seed=5)
    write_bank(sys_ / "resources" / "bank.csv", bank)
    res = simulate(sys_, RunOptions(engine="native", stop_time=0.05,
                                    settings=["supervisor.bank_file=resources/bank.csv"]))
    assert res["supervisor.M11_hat"][0] in bank[:, 0]


@pytest.mark.parametrize("args", [
    ["simulate", "ssp", "--engine", "native", "--output-file", "/proc/auvcosim.csv"],
    ["simulate", "ssp", "--engine", "native", "--summary", "/proc/auvcosim.json"],
    ["verify", "ssp", "--output-dir", "/proc/auvcosim-verify"],
    ["reproduce", "--output-dir", "/proc/auvcosim-reproduce"],
])
def test_unwritable_outputs_are_bad_input_before_the_run(args, capsys):
    args = [str(REPO / a) if a == "ssp" else a for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "/proc/auvcosim" in err


@pytest.mark.parametrize(("algorithm", "lag"), [("gauss-seidel", 0), ("jacobi", 1)])
def test_force_is_the_computed_torque_of_this_or_the_previous_point(algorithm, lag):
    """Gauss-Seidel: T(t_k) is eq. 13 on eta(t_k); Jacobi (libcosim's algorithm): the force the
    plant receives at t_k was computed from the values exchanged at t_{k-1}."""
    from auvcosim.model.controller import computed_torque

    res = simulate(REPO / "ssp", RunOptions(engine="native", algorithm=algorithm, stop_time=0.5))
    d = res.data
    k = np.arange(1 + lag, len(d))

    def cols(fmt, at):
        return np.column_stack([d[fmt.format(x)][at] for x in ("x", "y", "z", "psi")])

    Mh = np.column_stack([d[f"supervisor.M{i}{i}_hat"][k] for i in range(1, 5)])
    Dh = np.column_stack([d[f"supervisor.D{i}{i}_hat"][k] for i in range(1, 5)])
    j = k - lag
    T = computed_torque(Mh, Dh, 25.0, 625.0, cols("plant.{}", j), cols("plant.{}_dot", j),
                        cols("trajectory.{}_des", j), cols("trajectory.{}_des_dot", j),
                        cols("trajectory.{}_des_ddot", j))
    np.testing.assert_allclose(cols("supervisor.T{}", k), T, rtol=1e-12, atol=1e-9)
    # and the plant reports the force it was given
    np.testing.assert_array_equal(cols("plant.T{}_applied", k[1:]),
                                  cols("supervisor.T{}", k[1:] - 1))
