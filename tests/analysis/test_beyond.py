"""``auvcosim reproduce``, section "Beyond the paper": its tables agree with the runs and the
facts they stand on."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from auvcosim.analysis.beyond import MODES, beyond, recovery_time
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER
from auvcosim.model.supervisor import draw_bank

REPO = Path(__file__).resolve().parents[2]


def test_recovery_time_is_the_last_crossing_after_the_change():
    t = np.linspace(0.0, 10.0, 1001)
    err = np.where(t < 5.0, 1e-4, np.where(t < 6.5, 5e-3, 2e-4))
    assert recovery_time(t, err, 5.0) == pytest.approx(1.5)
    assert recovery_time(t, np.full_like(t, 1e-4), 5.0) == 0.0
    assert recovery_time(t, np.where(t < 5.0, 1e-4, 2e-3), 5.0) is None
    bump = err.copy()
    bump[(t > 8.0) & (t < 8.2)] = 1.5e-3  # above again later: the error must stay below
    assert recovery_time(t, bump, 5.0) == pytest.approx(3.2)


@pytest.mark.slow
def test_beyond_section_on_a_short_run(tmp_path):
    title, html = beyond(REPO / "ssp", tmp_path, stop_time=1.5, forgetting_rates=(0.0, 3.0),
                         t_change=0.75)
    assert title == "Beyond the paper" and html.count("data:image/png;base64,") == 3
    report = json.loads((tmp_path / "beyond.json").read_text())
    with (tmp_path / "beyond_modes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(report["modes"]) == 1 + 2 * len(MODES)
    by = {(r["mode"], r["alpha"]): r for r in report["modes"]}
    true = {p: NOMINAL[p] for p in PARAMETER_ORDER}
    # the ideal runs the true plant's computed torque
    ideal = by[("ideal", 1e-14)]
    assert ideal["distance_to_true"] == 0.0
    assert all(ideal[f"{p}_hat"] == true[p] for p in PARAMETER_ORDER)
    # the paper's supervisor ends on one of the 20 rows of its bank (seed 1)
    bank = draw_bank(BOUNDS, 20, 1)
    paper = np.array([by[("paper", 1e-14)][f"{p}_hat"] for p in PARAMETER_ORDER])
    assert np.any(np.all(bank == paper, axis=1))
    # continuous minimisation at alpha = 0 identifies the plant already on 1.5 s
    cont = by[("per_dof_continuous", 0.0)]
    for p in PARAMETER_ORDER:
        assert cont[f"{p}_hat"] == pytest.approx(true[p], rel=1e-6)
    assert cont["in_loop"] == "continuous"
    assert all(r["step_cost_us"] > 0 for r in report["modes"])
    change = report["change"]
    assert [(r["mode"], r["alpha"], r["forgetting"]) for r in change] == [
        ("paper", 1e-14, 0.0), ("per_dof_continuous", 0.0, 0.0),
        ("per_dof_continuous", 0.0, 3.0), ("per_dof_continuous", 1e-14, 0.0),
        ("per_dof_continuous", 1e-14, 3.0)]
    # the estimates follow the new plant (+30 % in M11) only with fading memory
    assert abs(change[2]["M11_hat"] / 130.0 - 1) < abs(change[1]["M11_hat"] / 130.0 - 1)
