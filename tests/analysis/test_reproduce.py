"""``auvcosim reproduce``: its tables and claims agree with the result it wrote."""

import json
from pathlib import Path

import numpy as np
import pytest

from auvcosim.cli import main
from auvcosim.model.parameters import NOMINAL
from auvcosim.results.summary import read_csv

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_reproduce_report_is_consistent_with_its_own_run(tmp_path):
    from auvcosim.analysis.reproduce import reproduce

    assert reproduce(tmp_path, system=REPO / "ssp", study=False, beyond=False) == 0
    data = read_csv(tmp_path / "paper_scenario.csv")
    claims = json.loads((tmp_path / "claims.json").read_text())
    summ = claims["summary"]
    sel = data["supervisor.selected"]
    assert summ["n_switches"] == np.count_nonzero(np.diff(sel))
    assert summ["selected"] == sel[-1]
    # the estimates are the selected bank row, and Table 1/2 errors are |estimate - nominal|
    for line in (tmp_path / "tables_1_2.csv").read_text().splitlines()[1:]:
        cols = line.split(",")
        p, est, err = cols[0], float(cols[5]), float(cols[6])
        assert est == data[f"supervisor.{p}_hat"][-1]
        assert abs(err - abs(est - NOMINAL[p])) < 1e-12
    html = (tmp_path / "index.html").read_text()
    assert html.count("data:image/png;base64,") >= 6
    assert "absolute convergence of the tracking error in 7 s" in html


@pytest.mark.slow
def test_reproduce_paper_cost_claim_is_measured(tmp_path, capsys):
    assert main(["reproduce", "--output-dir", str(tmp_path), "--system", str(REPO / "ssp"),
                 "--paper-cost", "--no-study", "--no-beyond"]) == 0
    claims = json.loads((tmp_path / "claims.json").read_text())
    last = claims["claims"][-1]
    assert "alpha = 1e-8" in last["claim"]
    # a second path to the same run: the Python API with the paper's alpha and rho, whose
    # final selection and estimates the report's paper-cost summary must give
    from auvcosim.model.parameters import PAPER_COST, PARAMETER_ORDER
    from auvcosim.simulation import RunOptions, simulate

    paper_cost = [f"supervisor.{k}={v}" for k, v in PAPER_COST.items()]
    direct = simulate(REPO / "ssp", RunOptions(engine="native", settings=paper_cost))
    paper = claims["paper_cost_summary"]
    assert paper["selected"] == direct["supervisor.selected"][-1]
    for p in PARAMETER_ORDER:
        assert paper["estimates"][p] == direct[f"supervisor.{p}_hat"][-1], p
