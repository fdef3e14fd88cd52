"""``auvcosim verify``: the report's numbers recomputed from the result array and from
independent references; exit codes and bad input."""

import copy
import dataclasses
import itertools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from auvcosim.analysis import verify as verify_module
from auvcosim.analysis.verify import VerifyOptions, run_verification, verify, write_report
from auvcosim.analysis.verify_claims import (
    claims_section,
    costs_section,
    linearization_section,
    s_zeta_radius,
)
from auvcosim.analysis.verify_records import run_columns
from auvcosim.analysis.verify_sections import (
    bounds_section,
    chi_section,
    error_dynamics_section,
    error_signals,
    gain_section,
    lyapunov_section,
    tail_section,
)
from auvcosim.cli import main
from auvcosim.errors import InputError, WeightError
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER
from auvcosim.model.variables import DOF
from auvcosim.ssp.read import load_system

STOP = 3.0
SSP = Path(__file__).resolve().parents[2] / "ssp"  # tests run in an empty folder (conftest)


@pytest.fixture(scope="module")
def ver():
    return run_verification(SSP, VerifyOptions(stop_time=STOP))


@pytest.fixture(scope="module")
def ver_disturbed():
    return run_verification(SSP, VerifyOptions(settings=["plant.TEx=50", "plant.TEpsi=-5"],
                                               q_diag=[2.0, 0.5], stop_time=2.0))


def _cols(data, fmt):
    return np.column_stack([data[fmt.format(d)] for d in DOF])


def _zeta(data):
    e = _cols(data, "trajectory.{}_des") - _cols(data, "plant.{}")
    ed = _cols(data, "trajectory.{}_des_dot") - _cols(data, "plant.{}_dot")
    return e, ed


def _p2(l1, l2, qe=1.0, qed=1.0):  # closed form of the 2x2 Lyapunov equation (see test_stability)
    p12 = qe / (2 * l2)
    p22 = (p12 + qed / 2) / l1
    return np.array([[l1 * p12 + l2 * p22, p12], [p12, p22]])


def test_verified_set_up_exits_0_and_lyapunov_checks(ver):
    assert ver.exit_code == 0, ver.failures
    ly = ver.report["lyapunov"]
    A, P, Q = ver.report["error_dynamics"]["A_C"], ly["P"], ly["Q"]
    assert np.linalg.norm(P @ A + A.T @ P + Q) < 1e-9
    assert ly["residual"] < 1e-9 and ly["relative_residual"] < 1e-9
    assert ly["scipy_max_abs_diff"] < 1e-9
    for i in range(4):
        np.testing.assert_allclose(P[np.ix_([i, 4 + i], [i, 4 + i])], _p2(25.0, 625.0),
                                   rtol=1e-9)
    assert ver.report["error_dynamics"]["hurwitz"]


def test_every_bound_reported_as_holding_holds_on_the_result_array(ver):
    data = ver.result.data
    e, ed = _zeta(data)
    znorm = np.linalg.norm(np.hstack([e, ed]), axis=1)
    b = ver.report["bounds"]
    tail = data["time"] >= b["tail"]["t_tail"] - 1e-12
    assert tail.any() and b["tail"]["t_tail"] > b["tail"]["last_switch"]
    z_tail = znorm[tail].max()
    assert b["zeta_norm_max_tail"] == pytest.approx(z_tail, rel=1e-12)
    held = [x for x in b["entries"] if x["held"]]
    assert held and all(x["held"] is not None for x in b["entries"])
    for x in held:
        assert z_tail <= x["value"], x["name"]
    for x in b["entries"]:
        if x["valid"]:
            assert x["held"], x["name"]


def test_chi_levels_recomputed_from_the_equations(ver):
    """Gamma, the box worst case (brute force over all 256 corners) and the measured forcing
    e_dd + L1 e_d + L2 e from the result columns."""
    data, r = ver.result.data, ver.report
    t = data["time"]
    l1, l2 = 25.0, 625.0
    e, ed = _zeta(data)
    v = _cols(data, "plant.{}_dot")
    a = _cols(data, "plant.{}_ddot")
    T = _cols(data, "supervisor.T{}")
    M = np.array([NOMINAL[f"M{i}{i}"] for i in range(1, 5)])
    D = np.array([NOMINAL[f"D{i}{i}"] for i in range(1, 5)])
    a_plus = (T - D * np.abs(v) * v) / M
    a_minus = a.copy()
    a_minus[0] = a_plus[0]
    a_des = _cols(data, "trajectory.{}_des_ddot")
    w = np.maximum(np.linalg.norm(a_des - a_minus + l1 * ed + l2 * e, axis=1),
                   np.linalg.norm(a_des - a_plus + l1 * ed + l2 * e, axis=1))
    win = t >= r["bounds"]["tail"]["t_forcing"] - 1e-12
    lv = r["chi"]["levels"]
    assert lv["measured"]["sup_window"] == pytest.approx(w[win].max(), rel=1e-12)

    lo = np.array([BOUNDS[p][0] for p in PARAMETER_ORDER])
    hi = np.array([BOUNDS[p][1] for p in PARAMETER_ORDER])
    assert r["chi"]["Gamma"] == pytest.approx(1 / min(BOUNDS[f"M{i}{i}"][0] for i in range(1, 5)))
    phi = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True)))) - phi
    box = 0.0
    for acc in (a_minus, a_plus):
        rows = np.zeros((win.sum(), 4, 8))
        for i in range(4):
            rows[:, i, 2 * i] = acc[win, i]
            rows[:, i, 2 * i + 1] = np.abs(v[win, i]) * v[win, i]
        ye = np.linalg.norm(np.einsum("nij,kj->nki", rows, corners), axis=2).max(axis=1)
        box = max(box, float(np.max(ye)) * r["chi"]["Gamma"])
    assert lv["box"]["sup_window"] == pytest.approx(box, rel=1e-12)
    assert lv["box"]["sup_window"] >= lv["selected"]["sup_window"] >= lv["measured"]["sup_window"]


def test_bound_values_follow_their_formulas(ver):
    b, ly = ver.report["bounds"], ver.report["lyapunov"]
    ev = np.linalg.eigvalsh(_p2(25.0, 625.0))
    kappa = math.sqrt(ev[-1] / ev[0])
    pb = np.linalg.norm(_p2(25.0, 625.0)[:, 1])
    g1 = ver.report["peak_to_peak_gain"]["gain"]
    formulas = {
        "paper_eq30_literal": lambda c: 2 * ver.report["chi"]["Gamma"] * ev[-1],
        "paper_eq30_chi": lambda c: 2 * ev[-1] * c,
        "lyapunov_correct": lambda c: kappa * 2 * ev[-1] * c,
        "lyapunov_PB": lambda c: kappa * 2 * pb * c,
        "peak_to_peak": lambda c: g1 * c,
    }
    for x in b["entries"]:
        expected = formulas[x["key"]](x["chi_max"])
        assert x["value"] == pytest.approx(expected, rel=1e-9), x["name"]
    assert ly["norm"] == pytest.approx(ev[-1])


def test_switching_claim_and_cost_monotonicity_recounted(ver):
    data = ver.result.data
    sel = data["supervisor.selected"]
    claims = {c["key"]: c for c in ver.report["claims"]}
    n_sw = int(np.sum(np.diff(sel) != 0))
    n = len(ver.report["bank"])
    assert claims["finite_switching"]["n_switches"] == n_sw
    assert claims["finite_switching"]["holds"] == (n_sw <= n - 1)
    J = ver.arrays["J"]
    assert J.shape == (len(data), n)
    # the recorded cost of the candidate in the loop is the supervisor's own output
    np.testing.assert_allclose(J[np.arange(len(sel)), sel.astype(int)],
                               data["supervisor.J_selected"], rtol=1e-12, atol=0)
    dec = np.diff(J, axis=0) < -1e-12 * np.abs(J[:-1])
    assert claims["cost_detectability_monotone"]["n_violating"] == int(dec.any(axis=0).sum())
    assert claims["cost_detectability_monotone"]["holds"] == (not dec.any())


def test_linearized_true_loop_is_a_c_and_candidates_are_checked(ver):
    li = ver.report["linearization"]
    assert li["true_parameters_jacobian_vs_A_C_max_abs_diff"] < 1e-3
    assert li["plant_jacobian_max_abs_diff"] < 1e-3
    mr = li["candidates_max_real_part"]
    assert mr.shape == (len(ver.report["bank"]), len(li["t"]))
    assert li["worst"]["max_real_part"] == pytest.approx(mr.max())


def test_report_files_are_self_contained(ver, tmp_path):
    j, h = write_report(ver, tmp_path)
    rep = json.loads(j.read_text())
    assert rep["exit_code"] == 0 and rep["failures"] == []
    assert {"error_dynamics", "lyapunov", "chi", "bounds", "linearization",
            "claims"} <= set(rep)
    page = h.read_text()
    assert page.count("data:image/png;base64,") >= 4
    assert not re.search(r"""(src|href)=["']?(https?:|//)""", page)
    assert "Lyapunov" in page and "not Hurwitz" not in page


def test_disturbance_and_chosen_q_reach_the_analysis(ver_disturbed):
    r = ver_disturbed.report
    assert r["chi"]["T_E_max"] == pytest.approx(math.hypot(50.0, 5.0))
    Q = r["lyapunov"]["Q"]
    np.testing.assert_array_equal(np.diag(Q), [2, 2, 2, 2, 0.5, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(r["lyapunov"]["P"][np.ix_([0, 4], [0, 4])],
                               _p2(25.0, 625.0, 2.0, 0.5), rtol=1e-9)
    assert all(all(s.values()) for s in r["chi"]["pointwise"].values())
    assert r["chi"]["levels"]["box"]["sup_window"] >= r["chi"]["Gamma"] * math.hypot(50, 5)
    assert ver_disturbed.exit_code == 0, ver_disturbed.failures


def test_negative_gain_is_reported_not_hurwitz_exit_1(tmp_path, capsys):
    code = main(["verify", str(SSP), "--set", "supervisor.Lambda1=-5", "--output-dir",
                 str(tmp_path)])
    assert code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Lambda1 = -5" in err and "not Hurwitz" in err
    rep = json.loads((tmp_path / "verification.json").read_text())
    assert rep["error_dynamics"]["hurwitz"] is False and rep["exit_code"] == 1
    re_max = max(z["re"] for z in rep["error_dynamics"]["eigenvalues"])
    assert re_max == pytest.approx(np.roots([1, -5, 625]).real.max()) and re_max > 0
    assert rep["simulation"]["simulated"] is False
    assert "not Hurwitz" in (tmp_path / "index.html").read_text()


@pytest.mark.parametrize("args, match", [
    (["verify", "no/such/system"], "no such file"),
    (["verify", str(SSP), "--set", "supervisor.Lambda1=abc"], "Lambda1"),
    (["verify", str(SSP), "--set", "supervisor.nonsense=1"], "nonsense"),
])
def test_cli_bad_input_exits_2_with_one_line(args, match, tmp_path, capsys):
    assert main([*args, "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
    assert not (tmp_path / "verification.json").exists()


@pytest.mark.parametrize("kwargs, match", [
    ({"q_diag": [1, 1, 1, -1, 1, 1, 1, 1]}, "positive definite"),
    ({"q_diag": "1,0"}, "positive definite"),
    ({"q_scale": -1.0}, "q_scale"),
    ({"q_diag": [1, 2, 3]}, "expected 1, 2 or 8"),
    ({"stop_time": -1.0}, "stop time"),
])
def test_bad_q_and_times_raise_one_line_input_errors(kwargs, match, tmp_path):
    with pytest.raises(InputError, match=match) as exc:
        verify(SSP, VerifyOptions(**kwargs), output_dir=tmp_path)
    assert "\n" not in str(exc.value)
    if "q_diag" in kwargs or "q_scale" in kwargs:
        assert isinstance(exc.value, WeightError)


def test_ssp_archive_and_ssd_file_are_accepted(tmp_path):
    import zipfile

    ssp = SSP
    archive = tmp_path / "sys.ssp"
    with zipfile.ZipFile(archive, "w") as z:
        for f in ssp.rglob("*"):
            if f.is_file():
                z.write(f, f.relative_to(ssp))
    for system in (archive, ssp / "SystemStructure.ssd"):
        v = run_verification(system, VerifyOptions(stop_time=1.2, tail_start=1.0))
        assert v.report["system"] == str(system)
        assert v.report["error_dynamics"]["hurwitz"]


def test_a_run_too_short_for_a_tail_fails_verification_and_bad_tail_is_input_error(tmp_path,
                                                                                  capsys):
    assert verify(SSP, VerifyOptions(stop_time=0.5), output_dir=tmp_path) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no tail" in err
    rep = json.loads((tmp_path / "verification.json").read_text())
    assert all(b["held"] is None for b in rep["bounds"]["entries"])
    with pytest.raises(InputError, match="tail start"):
        verify(SSP, VerifyOptions(stop_time=0.5, tail_start=0.6), output_dir=tmp_path)


def test_supervisor_step_longer_than_the_base_step(tmp_path):
    from auvcosim.ssp import write_ssd, write_system_folder

    write_system_folder(tmp_path)
    write_ssd(tmp_path / "SystemStructure.ssd", steps={"supervisor": 0.005})
    v = run_verification(tmp_path, VerifyOptions(stop_time=1.5, tail_start=1.0))
    assert v.report["simulation"]["steps"]["supervisor"] == 0.005
    # the cost is held between the supervisor's points, and eq. 17 holds at its points
    J = v.arrays["J"]
    assert len(J) == len(v.result.data)
    np.testing.assert_array_equal(J[1:5], np.repeat(J[1:2], 4, axis=0))
    assert v.report["chi"]["eq17_identity_max_rel_error"] < 1e-10
    # a bound is only called proven when its chi level covers the measured forcing
    levels = v.report["chi"]["levels"]
    for b in v.report["bounds"]["entries"]:
        if b["valid"]:
            assert levels[b["chi_source"]]["covers_measured"]


def _assert_same(a, b, where="inputs"):
    """``a`` and ``b`` equal all the way down (records, mappings, sequences, arrays)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif hasattr(a, "A") and hasattr(a, "B"):  # control.StateSpace
        for m in ("A", "B", "C", "D"):
            np.testing.assert_array_equal(getattr(a, m), getattr(b, m), err_msg=where)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, where


def _pure(section, *args, **kwargs):
    """``section(*args, **kwargs)`` twice: its arguments are unchanged after each call (against a
    deep copy taken before) and both calls give the same record, which is returned."""
    snapshot = copy.deepcopy((args, kwargs))
    first = section(*args, **kwargs)
    _assert_same(snapshot, (args, kwargs), f"{section.__name__} arguments")
    second = section(*args, **kwargs)
    _assert_same(snapshot, (args, kwargs), f"{section.__name__} arguments")
    _assert_same(first, second, f"{section.__name__} result")
    return first


def test_sections_do_not_change_their_inputs_and_repeat_exactly():
    """Every section, chained as in the orchestrator, leaves the records it is given as they
    were and returns the same record when called again."""
    spec = load_system(SSP)
    setup = verify_module._setup(spec, VerifyOptions(settings=["plant.TEx=20"], q_diag=[2.0, 0.5],
                                                     q_scale=1.0, stop_time=1.5, tail_start=1.0))
    sim = verify_module._simulate(spec, setup)
    run = run_columns(sim.result.data, setup.components, sim.recorder)
    ac = _pure(error_dynamics_section, setup.lambda1, setup.lambda2)
    ly = _pure(lyapunov_section, ac.A, setup.Q, setup.lambda1, setup.lambda2)
    signals = _pure(error_signals, run, setup)
    tail = _pure(tail_section, run.t, run.switch_times(), ac.decay_rate, setup.tail_start)
    chi = _pure(chi_section, run, setup, signals, tail)
    gain = _pure(gain_section, ac)
    bounds = _pure(bounds_section, signals=signals, tail=tail, chi=chi, gain=gain, lyapunov=ly,
                   error_dynamics=ac)
    lin = _pure(linearization_section, run, setup, ac, chi)
    costs = _pure(costs_section, run, signals)
    _pure(claims_section, run, signals, tail, lin, costs, s_zeta_radius(ly, chi.gamma))
    assert bounds.entries and not bounds.failures and not tail.empty


def test_a_run_too_short_to_analyse_fails_verification_with_a_reason(tmp_path, capsys):
    assert verify(SSP, VerifyOptions(stop_time=0.001), output_dir=tmp_path) == 1
    err = capsys.readouterr().err
    assert "too short to analyse" in err and len(err.strip().splitlines()) == 1
    report = json.loads((tmp_path / "verification.json").read_text())
    assert report["exit_code"] == 1 and "too short" in report["failures"][-1]
