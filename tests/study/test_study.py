"""``auvcosim study``: a complete report, each cell's metrics against a direct simulation, the
ideal controller against the closed form, the worst candidate against its definition.

The references are independent of the study's code: ``simulate`` on the committed ``ssp/``
variants with the controllers' settings written out here (not the study's parameter sets),
metrics recomputed here from the result array by other formulas (a suffix maximum for the
settle times, the controller's commanded force clipped by the limits for the energy), the
closed form of ``e_dd + L1 e_d + L2 e = 0`` (scipy ``expm``), and the definition of the worst
candidate evaluated on the supervisor core's own bank.
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from scipy.linalg import expm

from auvcosim.analysis.run_metrics import control_energy, error_envelope, true_parameters
from auvcosim.cli import main
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER
from auvcosim.model.supervisor import Supervisor, load_bank, write_bank
from auvcosim.model.variables import DOF
from auvcosim.scenarios.catalogue import PAYLOAD, SATURATION, SCENARIOS
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp.read import read_ssv
from auvcosim.study import CONTROLLERS
from auvcosim.study.design import BEST_MODE

STOP = 0.3
SEEDS = 2
SEEDED = {"current": "environment.seed", "waves": "environment.seed", "noise": "sensor.seed"}


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("study")
    rc = main(["study", "--quick", "--stop-time", str(STOP), "--seeds", str(SEEDS),
               "--workers", "1", "--output-dir", str(out), "--quiet"])
    assert rc == 0
    return out


def _study(folder: Path) -> dict:
    return json.loads((folder / "study.json").read_text())


@pytest.mark.slow
def test_study_writes_a_complete_report(quick_study):
    study = _study(quick_study)
    assert set(study) == {"setup", "metrics", "runs", "cells", "traces", "verdict",
                          "comparison"}
    keys = [c.key for c in CONTROLLERS]
    assert [c["key"] for c in study["setup"]["controllers"]] == keys
    assert {"paper", "best", "baseline", "ideal", "worst"} <= set(keys)
    cells = {(c["controller"], c["scenario"]): c for c in study["cells"]}
    assert set(cells) == {(k, s) for k in keys for s in SCENARIOS}
    for (ctrl, scen), cell in cells.items():
        n = SEEDS if scen in SEEDED else 1
        assert cell["runs"] == cell["ok"] == n, (ctrl, scen)
        assert sorted(cell["seeds"], key=str) == (list(range(1, n + 1)) if scen in SEEDED
                                                  else [None])
        for m in study["metrics"]:
            assert set(cell[m]) == {"median", "min", "max", "never"}
        assert f"{ctrl}/{scen}" in study["traces"]
    assert len(study["runs"]) == study["setup"]["runs"] == sum(c["runs"] for c in cells.values())
    assert all(r["status"] == "ok" for r in study["runs"])
    v = study["verdict"]
    assert {"criterion", "measured", "supervisor_within_7s", "supervisor_first", "holds"} <= set(v)
    assert v["holds"] is None  # 0.3 s: the run ends before 7 s, the claim is not evaluated
    page = (quick_study / "index.html").read_text()
    images = page.count('src="data:image/png;base64,')
    assert images == 3 and "http://" not in page and "https://" not in page
    for png in ("tracking_error", "metrics", "seeds"):
        data = (quick_study / "figures" / f"{png}.png").read_bytes()
        assert base64.b64encode(data).decode() in page
    for name in [*keys, *SCENARIOS, "7 s against 10 s"]:
        assert name in page
    # the report reads study.json alone (never-reached settle times are null there)
    from auvcosim.study.report import write_report

    again = write_report(study, quick_study / "again").read_text()
    assert again.count('src="data:image/png;base64,') == 3 and ">never<" in again


def _direct(controller: str, scenario: str, seed: int | None, tmp_path: Path):
    """The cell run by ``simulate`` on the committed ssp/ with the settings written out."""
    settings = [f"{SEEDED[scenario]}={seed}"] if seed is not None else []
    comp = "controller" if controller.startswith("baseline") else "supervisor"
    if controller == "best":
        settings += [f"supervisor.{k}={v}" for k, v in BEST_MODE.items()]
    elif controller in ("ideal", "worst"):
        bank = tmp_path / f"{controller}.csv"
        bank_row = ([NOMINAL[p] for p in PARAMETER_ORDER] if controller == "ideal"
                    else _farthest_row(Supervisor({}).bank))
        write_bank(bank, np.array([bank_row]))
        settings.append(f"supervisor.bank_file={bank}")
    elif controller == "baseline_true":
        settings += [f"controller.Gamma_{p}=0" for p in PARAMETER_ORDER]
        settings += [f"controller.{p}_hat0={NOMINAL[p]}" for p in PARAMETER_ORDER]
    variant = f"{scenario}_baseline" if comp == "controller" else scenario
    return simulate(REPO / "ssp", RunOptions(engine="native", variant=variant, stop_time=STOP,
                                             settings=settings)), comp


def _farthest_row(bank: np.ndarray) -> np.ndarray:
    widths = np.array([BOUNDS[p][1] - BOUNDS[p][0] for p in PARAMETER_ORDER])
    nominal = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
    return bank[np.argmax(np.linalg.norm((bank - nominal) / widths, axis=1))]


def _settle(t: np.ndarray, norm: np.ndarray, thr: float) -> float | None:
    """First time from which ``norm`` stays below ``thr``: the suffix maximum drops below."""
    suffix = np.maximum.accumulate(norm[::-1])[::-1]
    ok = np.nonzero(suffix < thr)[0]
    return float(t[ok[0]]) if len(ok) else None


CELLS = [("paper", "nominal", None), ("best", "waves", 2), ("baseline", "noise", 1),
         ("ideal", "saturation", None), ("worst", "payload", None),
         ("baseline_true", "current", 2), ("best", "saturation", None)]


@pytest.mark.slow
@pytest.mark.parametrize(("controller", "scenario", "seed"), CELLS)
def test_cell_metrics_equal_a_direct_simulation(quick_study, controller, scenario, seed,
                                                tmp_path):
    run = next(r for r in _study(quick_study)["runs"] if r["controller"] == controller
               and r["scenario"] == scenario and r["seed"] == seed)
    m = run["metrics"]
    res, comp = _direct(controller, scenario, seed, tmp_path)
    d = res.data
    t = np.asarray(d["time"])
    e = np.column_stack([d[f"trajectory.{q}_des"] - d[f"plant.{q}"] for q in DOF])
    norm = np.sqrt(np.sum(e ** 2, axis=1))
    for key, thr in (("0_1m", 0.1), ("1cm", 0.01), ("1mm", 1e-3)):
        assert m[f"settle_time_{key}"] == _settle(t, norm, thr), key
    tail = t >= t[-1] - 5.0
    assert m["steady_rms"] == pytest.approx(math.sqrt(np.mean(norm[tail] ** 2)), rel=1e-12)
    # the force over (t_k, t_k+1] is the controller's output at t_k, clipped by the limits
    limits = SATURATION if scenario == "saturation" else {}
    force = np.column_stack([np.clip(d[f"{comp}.T{q}"], -limits.get(f"T_max_{q}", np.inf),
                                     limits.get(f"T_max_{q}", np.inf)) for q in DOF])
    energy = float(np.sum(force[:-1] ** 2 * np.diff(t)[:, None]))
    assert m["control_energy"] == pytest.approx(energy, rel=1e-12)
    assert m["peak_force"] == max(float(np.max(np.abs(d[f"{comp}.T{q}"]))) for q in "xyz")
    hats = {p: float(d[f"{comp}.{p}_hat"][-1]) for p in PARAMETER_ORDER}
    assert run["estimates"] == pytest.approx(hats, rel=1e-12)
    widths = {p: BOUNDS[p][1] - BOUNDS[p][0] for p in PARAMETER_ORDER}
    dist = [(hats[p] - NOMINAL[p]) / widths[p] for p in PARAMETER_ORDER]  # no change by 0.3 s
    assert m["estimate_distance"] == pytest.approx(float(np.linalg.norm(dist)), abs=1e-12)
    cols = [c for c in d.dtype.names if c.startswith(f"{comp}.")
            and (c.endswith("_hat") or ".selected" in c)]
    changes = int(np.sum(np.any(np.diff(np.column_stack([d[c] for c in cols]), axis=0) != 0,
                                axis=1))) if comp == "supervisor" else 0
    assert m["n_switches"] == changes


def _second_order(t: np.ndarray, e0: np.ndarray, ed0: np.ndarray, l1: float, l2: float
                  ) -> np.ndarray:
    """``e(t)`` of ``e_dd + l1 e_d + l2 e = 0`` (underdamped: ``l1^2 < 4 l2``), columns per
    DOF: ``exp(-s t) (e0 cos(w t) + (ed0 + s e0) / w sin(w t))``, ``s = l1/2``,
    ``w = sqrt(l2 - s^2)``."""
    s, w = l1 / 2, math.sqrt(l2 - (l1 / 2) ** 2)
    tt = t[:, None]
    return np.exp(-s * tt) * (e0 * np.cos(w * tt) + (ed0 + s * e0) / w * np.sin(w * tt))


def test_second_order_closed_form_against_expm():
    a = np.array([[0.0, 1.0], [-625.0, -25.0]])
    t = np.linspace(0.0, 1.0, 7)
    ref = np.array([(expm(a * tk) @ [-1.0, 10.0])[0] for tk in t])
    assert _second_order(t, np.array([-1.0]), np.array([10.0]), 25.0, 625.0)[:, 0] == \
        pytest.approx(ref, abs=1e-12)


def _closed_form_residual(bank: Path, h: float, stop: float = 1.0) -> np.ndarray:
    """Per DOF, the largest gap between the Richardson extrapolation ``2 e_{h/2} - e_h`` of the
    sampled loop's tracking error and the closed form of ``e_dd + L1 e_d + L2 e = 0``, divided
    by the closed form's largest value."""
    errors = []
    for step in (h, h / 2):
        res = simulate(REPO / "ssp", RunOptions(
            engine="native", stop_time=stop, base_step=step,
            steps={c: step for c in ("plant", "supervisor", "trajectory")},
            settings=[f"supervisor.bank_file={bank}", f"plant.h_int={step}"]))
        d = res.data
        errors.append((np.asarray(d["time"]), np.column_stack(
            [d[f"trajectory.{q}_des"] - d[f"plant.{q}"] for q in DOF]), np.column_stack(
            [d[f"trajectory.{q}_des_dot"] - d[f"plant.{q}_dot"] for q in DOF])))
    (t, e1, ed1), (_, e2, _) = errors
    cf = _second_order(t, e1[0], ed1[0], 25.0, 625.0)
    rich = 2 * e2[::2] - e1
    return np.max(np.abs(rich - cf), axis=0) / np.max(np.abs(cf), axis=0)


@pytest.mark.slow
def test_ideal_controller_error_follows_the_closed_form(quick_study, tmp_path):
    """The sampled loop with the force held over each step deviates from the closed form by
    O(h) (in y by up to 5 % of the initial 9 m error at 1 ms: D22 = 400 against a transient
    near 100 m/s); extrapolating from h and h/2 removes the O(h) term, leaving O(h^2). The
    study's ideal controller is its own bank file (the nominal plant); a 1 % error in any mass
    leaves a gap of its own that does not shrink with h."""
    staged = quick_study / "system" / "resources"
    ssv = read_ssv(staged / "study_ideal.ssv")
    bank = quick_study / "system" / str(ssv["bank_file"])
    assert load_bank(bank).tolist() == [[NOMINAL[p] for p in PARAMETER_ORDER]]
    residual = _closed_form_residual(bank, 2.5e-4)
    assert np.all(residual < 1e-3), residual
    for p in ("M11", "M22", "M33", "M44"):
        wrong = dict(NOMINAL, **{p: NOMINAL[p] * 1.01})
        write_bank(tmp_path / "wrong.csv", np.array([[wrong[q] for q in PARAMETER_ORDER]]))
        assert np.max(_closed_form_residual(tmp_path / "wrong.csv", 2.5e-4)) > 1e-3, p


def test_worst_candidate_is_the_bank_row_farthest_from_nominal(tmp_path):
    from auvcosim.study.design import stage

    stage(tmp_path)
    worst = load_bank(tmp_path / str(read_ssv(tmp_path / "resources" / "study_worst.ssv")
                                     ["bank_file"]))
    bank = Supervisor({}).bank  # the paper's supervisor with its defaults
    widths = np.array([BOUNDS[p][1] - BOUNDS[p][0] for p in PARAMETER_ORDER])
    nominal = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
    dist = np.linalg.norm((bank - nominal) / widths, axis=1)
    row = [i for i, r in enumerate(bank) if np.array_equal(r, worst[0])]
    assert worst.shape == (1, 8) and len(row) == 1
    assert all(dist[row[0]] > dist[i] for i in range(len(bank)) if i != row[0])


def test_run_metrics_against_independent_sums():
    res = simulate(REPO / "ssp", RunOptions(
        engine="native", variant="payload", stop_time=0.3,
        settings=["plant.change_time=0.1505", "plant.T_max_y=20000"]))
    d = res.data
    t = np.asarray(d["time"])
    energy = control_energy(d)
    # the applied force is the supervisor's output one point earlier, clipped
    ty = np.clip(d["supervisor.Ty"][:-1], -2e4, 2e4)
    assert energy["y"] == pytest.approx(float(np.sum(ty ** 2) * 1e-3), rel=1e-12)
    norm = np.abs(np.sin(7 * t)) + t
    env = error_envelope(t, norm, 0.01)
    for start, peak in zip(env["t"], env["max"], strict=True):
        inside = (t >= start - 1e-12) & (t < start + 0.01 - 1e-12)
        assert peak == np.max(norm[inside])
    assert len(env["t"]) == 31  # 30 windows of 10 ms and the last point alone
    plant = {"change_time": 0.1505, **{f"{p}_after": PAYLOAD[f"{p}_after"]
                                         for p in PARAMETER_ORDER}}
    assert true_parameters(plant, 0.3) == {p: PAYLOAD[f"{p}_after"] for p in PARAMETER_ORDER}
    assert true_parameters(plant, 0.15) == NOMINAL
    assert true_parameters({}, 100.0) == NOMINAL


@pytest.mark.slow
def test_two_local_workers_give_the_in_process_study(tmp_path):
    """All campaigns at once on one 2-worker LocalCluster (a thread each) give the runs of
    the in-process study, number for number (in subprocesses, as users run it: a cluster's
    start-up warnings, such as a dashboard port in use, are not errors there)."""
    import subprocess
    import sys

    def runs(name: str, workers: str) -> list[dict]:
        proc = subprocess.run(
            [sys.executable, "-c", "from auvcosim.cli import console_main; console_main()",
             "study", "--stop-time", "0.1", "--seeds", "2", "--workers", workers,
             "--output-dir", str(tmp_path / name), "--quiet"],
            cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
        assert proc.returncode == 0, proc.stderr[-2000:]
        study = _study(tmp_path / name)
        return sorted(({k: r[k] for k in ("controller", "scenario", "seed", "run_id",
                                          "status", "metrics", "estimates")}
                       for r in study["runs"]), key=lambda r: r["run_id"])

    assert runs("two", "2") == runs("one", "1")


def _cell(one_mm: float | None) -> dict:
    never = one_mm is None
    stat = {"median": math.inf if never else one_mm, "min": None, "max": None,
            "never": int(never)}
    return {"ok": 1, "settle_time_0_1m": {**stat, "median": 0.3},
            "settle_time_1cm": {**stat, "median": 0.5}, "settle_time_1mm": stat}


@pytest.mark.parametrize(("paper", "baseline", "stop", "within", "first", "holds"), [
    (5.0, 8.0, 20.0, True, True, True),     # the paper's claim, as stated
    (0.8, 0.4, 20.0, True, False, False),   # converges by 7 s, but after the baseline
    (8.0, 9.0, 20.0, False, True, False),   # first, but later than 7 s
    (None, 0.4, 20.0, False, False, False),  # never within 20 s
    (None, 0.4, 5.0, None, False, None),    # the runs end before 7 s
    (None, None, 20.0, False, None, None),  # neither converges: no order
])
def test_verdict_follows_its_criterion(paper, baseline, stop, within, first, holds):
    from auvcosim.study.aggregate import verdict

    cells = {(c, s): _cell(t) for c, t in (("paper", paper), ("baseline", baseline),
                                           ("best", None)) for s in SCENARIOS}
    v = verdict(cells, stop)
    assert (v["supervisor_within_7s"], v["supervisor_first"], v["holds"]) == (within, first,
                                                                              holds)
    failed = {**cells, ("paper", "nominal"): {**_cell(paper), "ok": 0}}
    assert verdict(failed, stop)["holds"] is None
