"""CLI conventions: --version, descriptions and examples, help on every option, the files
simulate names, Integer outputs as integers, --output-interval and --output-variables, .mat
column vectors, and plot."""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

import numpy as np
import pytest

from auvcosim import __version__
from auvcosim.cli import build_parser, main
from auvcosim.model.variables import INTERFACES
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
SSP = REPO / "ssp"
STOP = 0.2


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"auvcosim {__version__}"


def test_every_command_has_a_description_examples_and_help_on_every_option():
    parser = build_parser()
    assert not re.search(r"``|:mod:|:func:|:class:", parser.format_help())
    for name, sub in _subparsers(parser).items():
        text = sub.format_help()
        assert sub.description and len(sub.description) > 40, name
        assert "examples:\n  auvcosim " + name in text, name
        assert not re.search(r"``|:mod:|:func:|:class:", text), name
        for action in sub._actions:
            assert action.help, f"{name} {action.option_strings or action.dest}: no help"


@pytest.fixture(scope="module")
def reference():
    """The same run in memory (the library), every row and column."""
    return simulate(SSP, RunOptions(engine="native", stop_time=STOP))


def _run(tmp_path, capsys, *extra):
    out, summ = tmp_path / "r.csv", tmp_path / "s.json"
    rc = main(["simulate", str(SSP), "--engine", "native", "--stop-time", str(STOP),
               "--output-file", str(out), "--summary", str(summ), *extra])
    return rc, out, summ, capsys.readouterr()


def test_simulate_names_the_files_it_wrote_and_writes_integers(tmp_path, capsys, reference):
    rc, out, summ, cap = _run(tmp_path, capsys)
    assert rc == 0 and cap.out.splitlines()[-1] == f"wrote {out} and {summ}"
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    integers = [f"{c}.{v.name}" for c, m in (("plant", "AuvPlant"),
                                             ("supervisor", "UnfalsifiedSupervisor"))
                for v in INTERFACES[m].variables if v.causality == "output" and v.type != "Real"]
    assert "supervisor.selected" in integers
    for name in header:
        j = header.index(name)
        cells = [r[j] for r in rows[1:]]
        if name in integers:  # written as an integer, the value of the run
            assert all(re.fullmatch(r"-?\d+", c) for c in cells), name
            assert [int(c) for c in cells] == [int(v) for v in reference[name]], name
        else:  # a Real: repr of the float, the run's value bit for bit
            assert [float(c) for c in cells] == list(reference[name]), name
    rc, out, summ, cap = _run(tmp_path, capsys, "--quiet")
    assert rc == 0 and cap.out == ""


def test_output_interval_and_variables_select_rows_and_columns(tmp_path, capsys, reference):
    rc, out, summ, cap = _run(tmp_path, capsys, "--output-interval", "0.05",
                              "--output-variables", "plant.?", "supervisor.selected")
    assert rc == 0, cap.err
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "plant.x", "plant.y", "plant.z", "supervisor.selected"]
    k = np.arange(0, len(reference["time"]), 50)  # base step 1 ms: every 50th point from the first
    assert [float(r[0]) for r in rows[1:]] == list(reference["time"][k])
    assert [float(r[1]) for r in rows[1:]] == list(reference["plant.x"][k])
    # the summary still sees every row: the same as without a selection
    full = tmp_path / "full"
    full.mkdir()
    rc2, _, summ2, _ = _run(full, capsys)
    import json

    a, b = json.loads(summ.read_text()), json.loads(summ2.read_text())
    assert a["selected"] == b["selected"] and a["switch_times"] == b["switch_times"]


@pytest.mark.parametrize(("args", "match"), [
    (["--output-interval", "0.0015"], "--output-interval 0.0015: must be a whole multiple"),
    (["--output-interval", "-1"], "--output-interval -1: must be a whole multiple"),
    (["--output-variables", "plant.nope*"], "--output-variables plant.nope*: matches no "
                                            "output"),
])
def test_bad_output_selection_is_one_line_and_exit_2(tmp_path, capsys, args, match):
    rc, out, summ, cap = _run(tmp_path, capsys, *args)
    assert rc == 2 and not out.exists() and not summ.exists()
    assert len(cap.err.splitlines()) == 1 and match in cap.err, cap.err


def test_mat_holds_column_vectors_and_integer_types(tmp_path, capsys, reference):
    from scipy.io import loadmat

    out = tmp_path / "r.mat"
    assert main(["simulate", str(SSP), "--engine", "native", "--stop-time", str(STOP),
                 "--output-file", str(out), "--quiet"]) == 0
    m = loadmat(out)
    n = len(reference["time"])
    assert m["time"].shape == (n, 1) and m["plant_x"].dtype == np.float64
    np.testing.assert_array_equal(m["plant_x"][:, 0], reference["plant.x"])
    assert m["supervisor_selected"].dtype == np.int32
    np.testing.assert_array_equal(m["supervisor_selected"][:, 0],
                                  reference["supervisor.selected"].astype(int))


def test_plot_writes_a_png_and_refuses_unknown_variables(tmp_path, capsys):
    out = tmp_path / "r.csv"
    assert main(["simulate", str(SSP), "--engine", "native", "--stop-time", str(STOP),
                 "--output-file", str(out), "--quiet"]) == 0
    capsys.readouterr()
    png = tmp_path / "fig" / "x.png"
    assert main(["plot", str(out), "plant.x", "supervisor.T*", "--out", str(png)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {png}"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(out)]) == 0 and out.with_suffix(".png").is_file()
    capsys.readouterr()
    rc = main(["plot", str(out), "plant.nope", "--out", str(tmp_path / "n.png")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "plant.nope: no such variable" in err
    assert not (tmp_path / "n.png").exists()
    rc = main(["plot", str(tmp_path / "missing.csv")])
    assert rc == 2 and "no such result file" in capsys.readouterr().err


def test_progress_is_one_line_per_stage_off_a_terminal_and_quiet_silences_it(capsys):
    from auvcosim import progress

    with progress.Stages("demo", 2, unit="run") as stages:
        stages.done("run a ok")
        stages.done("run b ok")
    err = capsys.readouterr().err.splitlines()
    assert [e.split(" (")[0] for e in err] == ["auvcosim: demo: 1/2 run a ok",
                                               "auvcosim: demo: 2/2 run b ok"]
    progress.set_quiet(True)
    try:
        with progress.Stages("demo", 1) as stages:
            stages.done("x")
    finally:
        progress.set_quiet(False)
    assert capsys.readouterr().err == ""
