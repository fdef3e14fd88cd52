"""Every script in ``examples/`` runs, as a user runs it (a separate process, from an empty
folder), and says what an independent run of the same thing gives."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auvcosim.model.parameters import PAPER_COST
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
pytestmark = pytest.mark.slow


def _run(script: str, *args: str) -> str:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")])
    env["MPLBACKEND"] = "Agg"
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True,
                          text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not proc.stderr.strip(), proc.stderr[-3000:]
    return proc.stdout


def _native(stop: float, **kw) -> np.ndarray:
    return simulate(REPO / "ssp", RunOptions(engine="native", stop_time=stop, **kw)).data


def test_every_example_has_a_test():
    tested = {"simulate_and_plot.py", "parameter_set.py", "campaign.py",
              "supervisor_in_fmpy.py", "verify.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_simulate_and_plot_writes_a_png_of_the_run(tmp_path):
    from matplotlib.image import imread

    out = tmp_path / "tracking.png"
    text = _run("simulate_and_plot.py", str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert imread(out).shape[:2] == (500, 700)  # 7 x 5 inches at 100 dpi
    d = _native(5.0)
    err = np.hypot(d["trajectory.x_des"][-1] - d["plant.x"][-1],
                   d["trajectory.y_des"][-1] - d["plant.y"][-1])
    assert f"final planar error {err:.4g} m" in text
    assert f"candidate {int(d['supervisor.selected'][-1])}" in text


def test_parameter_set_applies_the_papers_cost(tmp_path):
    lines = _run("parameter_set.py", "2").splitlines()[1:]
    selected = {line[:30].strip(): int(line[30:].split()[0]) for line in lines}
    paper = [f"supervisor.{k}={v}" for k, v in PAPER_COST.items()]
    assert selected["working default"] == int(_native(2.0)["supervisor.selected"][-1])
    assert selected["paper's cost"] == int(_native(2.0, settings=paper)
                                           ["supervisor.selected"][-1])
    assert selected["paper's cost, 100 candidates"] == int(_native(
        2.0, settings=paper + ["supervisor.n_candidates=100"])["supervisor.selected"][-1])


def test_the_campaign_runs_each_seed(tmp_path):
    text = _run("campaign.py", str(tmp_path / "seeds"))
    found = dict(re.findall(r"seed (\d+): ok, selected (\d+)", text))
    assert sorted(found) == ["1", "2", "3"]
    for seed, sel in found.items():
        ref = _native(2.0, settings=[f"supervisor.seed={seed}"])
        assert int(sel) == int(ref["supervisor.selected"][-1]), seed
    rows = (tmp_path / "seeds" / "campaign" / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 3


def test_the_supervisor_fmu_in_an_own_fmpy_loop_matches_the_master(tmp_path, monkeypatch):
    """The example's loop (its own numpy plant, the circle in closed form) against the
    packaged system on the native engine: the same candidate and the same state."""
    monkeypatch.chdir(tmp_path)
    text = _run("supervisor_in_fmpy.py")
    assert (tmp_path / "build" / "fmus" / "UnfalsifiedSupervisor.fmu").is_file()
    eta = [float(x) for x in text.split("eta = ")[1].split()]
    ref = _native(2.0)
    np.testing.assert_allclose(eta, [ref[f"plant.{d}"][-1] for d in ("x", "y", "z", "psi")],
                               rtol=0, atol=1e-9)
    assert f"selected candidate {int(ref['supervisor.selected'][-1])}," in text


def test_verify_writes_the_report_and_its_lyapunov_equation_holds(tmp_path):
    text = _run("verify.py", str(tmp_path / "v"))
    assert "verdict: verified" in text
    report = json.loads((tmp_path / "v" / "verification.json").read_text())
    assert report["exit_code"] == 0 and (tmp_path / "v" / "index.html").is_file()
    a = np.array(report["error_dynamics"]["A_C"], dtype=float)
    p, q = (np.array(report["lyapunov"][k], dtype=float) for k in ("P", "Q"))
    assert np.linalg.eigvals(a).real.max() < 0
    assert np.abs(p @ a + a.T @ p + q).max() < 1e-9 * np.abs(q).max()
    assert np.linalg.eigvalsh((p + p.T) / 2).min() > 0
