"""The supervisor beyond the paper: per-DOF selection, fading memory, Gram matrices, refinement,
continuous minimisation (see the docstring of ``auvcosim.model.supervisor``).

References: the previous main's results (bit for bit), each candidate's own integrals (a second
implementation of the same costs), a direct weighted quadrature, joint selection run on each
DOF alone, scipy's generalized eigensolver and a brute-force grid, the true plant."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from conftest import known_current_system

from auvcosim.analysis.beyond import supervisor_inputs
from auvcosim.model import boxmin
from auvcosim.model.costs import candidate_forms, ratio_matrices
from auvcosim.model.parameters import (
    BOUNDS,
    NOMINAL,
    PARAMETER_ORDER,
    ParameterError,
)
from auvcosim.model.refine import refine, reflect
from auvcosim.model.slave import state_from_bytes, state_to_bytes
from auvcosim.model.supervisor import Supervisor, draw_bank, write_bank
from auvcosim.model.variables import DOF
from auvcosim.scenarios.catalogue import SATURATION
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
TRUE = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
LO = np.array([BOUNDS[p][0] for p in PARAMETER_ORDER])
HI = np.array([BOUNDS[p][1] for p in PARAMETER_ORDER])
EPS = np.finfo(float).eps
GRAM = "supervisor.cost_form=1"
PER_DOF = "supervisor.selection=1"
CONTINUOUS = "supervisor.continuous=1"

NEW_COLUMNS = tuple(f"supervisor.selected_{d}" for d in DOF)
#: Each DOF's position, mass and damping names.
_DOF_PARAMS = {"x": ("M11", "D11"), "y": ("M22", "D22"), "z": ("M33", "D33"),
               "psi": ("M44", "D44")}


def _computed_torque(res, dof: str, rows: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """The paper's law T = Mh (eta_des_dd + L1 e_d + L2 e) + Dh |eta_d| eta_d with the estimates
    of ``rows`` and the measured and desired signals of ``inputs`` (L1 = 25, L2 = 625)."""
    m, d = _DOF_PARAMS[dof]
    mh, dh = res[f"supervisor.{m}_hat"][rows], res[f"supervisor.{d}_hat"][rows]
    eta, eta_d = res[f"plant.{dof}"][inputs], res[f"plant.{dof}_dot"][inputs]
    e = res[f"trajectory.{dof}_des"][inputs] - eta
    e_d = res[f"trajectory.{dof}_des_dot"][inputs] - eta_d
    return mh * (res[f"trajectory.{dof}_des_ddot"][inputs] + 25.0 * e_d + 625.0 * e) \
        + dh * np.abs(eta_d) * eta_d


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_defaults_are_the_papers_supervisor(algorithm):
    """Every new parameter at its default gives the paper's supervisor, checked by its equations
    over the 20 s scenario: the force is the computed torque of the selected candidate (from the
    same row's measurements under Gauss-Seidel, the previous row's under Jacobi); the estimates
    are the selected row of the bank drawn with the default seed, inside the bounds, changing
    only at a switch; hysteresis holds (J_selected <= (1 + h) J_min at every row, and a switch
    goes to the minimum); the per-DOF selections all equal ``selected``."""
    res = simulate(REPO / "ssp", RunOptions(engine="native", algorithm=algorithm))
    n = len(res["time"])
    rows = np.arange(1, n)
    inputs = rows if algorithm == "gauss-seidel" else rows - 1
    for dof in DOF:
        force = res[f"supervisor.T{dof}"][rows]
        np.testing.assert_allclose(force, _computed_torque(res, dof, rows, inputs),
                                   rtol=1e-13, atol=1e-9, err_msg=dof)
    sel = res["supervisor.selected"].astype(int)
    bank = draw_bank(BOUNDS, 20, 1)
    estimates = np.column_stack([res[f"supervisor.{p}_hat"] for p in PARAMETER_ORDER])
    np.testing.assert_array_equal(estimates, bank[sel])
    assert np.all((estimates >= LO) & (estimates <= HI))
    switches = np.flatnonzero(np.diff(sel)) + 1
    assert np.count_nonzero(np.any(np.diff(estimates, axis=0) != 0, axis=1)) <= len(switches)
    np.testing.assert_array_equal(res["supervisor.n_switches"][-1], len(switches))
    J, J_min = res["supervisor.J_selected"], res["supervisor.J_min"]
    assert np.all(J <= 1.05 * J_min * (1 + 4 * EPS)), np.max(J / np.maximum(J_min, 1e-300))
    np.testing.assert_array_equal(J[switches], J_min[switches])
    for col in NEW_COLUMNS:
        np.testing.assert_array_equal(res[col], res["supervisor.selected"])


# ------------------------------------------------------------------ offline drive of cores


@pytest.fixture(scope="module")
def recorded():
    """(t, inputs) of the supervisor over 3 s of the paper's closed loop (the measured force
    included, so any supervisor driven by these inputs sees the same data)."""
    res = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=3.0))
    return np.asarray(res["time"]), supervisor_inputs(res.data)


def _drive(sup: Supervisor, t: np.ndarray, u: np.ndarray, every=None, steps=None):
    """Set, evaluate and step ``sup`` at each point; ``every(k, sup)`` sees the pending update
    (before the step). ``steps``: the step sizes (default: the recorded ones)."""
    hs = np.diff(t) if steps is None else steps
    time = 0.0
    out = []
    for k in range(len(hs)):
        sup.set_inputs(slice(None), u[k])
        out.append(sup.outputs().copy())
        if every is not None:
            every(k, sup)
        sup.do_step(time, float(hs[k]))
        time += float(hs[k])
    return np.array(out)


def _bank_file(tmp_path: Path, bank: np.ndarray) -> str:
    path = tmp_path / "bank.csv"
    write_bank(path, bank)
    return str(path)


def _truth_bank(tmp_path: Path, row: int = 7) -> str:
    bank = draw_bank(BOUNDS, 20, 3)
    bank[row] = TRUE
    return _bank_file(tmp_path, bank)


def _term_scale(sup: Supervisor, G: np.ndarray) -> np.ndarray:
    """``sum |terms|`` of every candidate's Gram form of ``int e^2`` (4, n)."""
    a, b = sup.coefficients[0].T, sup.coefficients[1].T
    G = G[:, :, :, None]
    g = [G[:, 0, 0], 2 * G[:, 0, 1], G[:, 1, 1], 2 * G[:, 0, 2], 2 * G[:, 1, 2], G[:, 2, 2]]
    mono = [a * a, a * b, b * b, a, b, np.ones_like(a)]
    return sum(np.abs(m * gk) for m, gk in zip(mono, g, strict=True))


@pytest.mark.parametrize("forgetting", [0.0, 2.0])
def test_gram_costs_equal_each_candidates_own_integrals(recorded, forgetting):
    """For every bank candidate the costs from the Gram matrices equal those from the
    candidate's own trapezoid integrals to 1e-9 (joint and per DOF); per DOF, int |e|^2 and
    int |r|^2 agree to 1e-9 or, where int |e|^2 is a tiny difference of its terms (early
    points), to the Gram form's rounding, eps sqrt(k + 1) sum|terms|."""
    t, u = recorded
    common = {"n_candidates": 50, "seed": 4, "forgetting": forgetting}
    direct = Supervisor({**common, "selection": 1})
    gram = Supervisor({**common, "selection": 1, "cost_form": 1})
    paper = Supervisor({**common})
    worst = {"Ie": 0.0, "Ir": 0.0, "J": 0.0, "J_dof": 0.0, "joint": 0.0}
    for k in range(len(t) - 1):
        for sup in (direct, gram, paper):
            sup.set_inputs(slice(None), u[k])
            sup.outputs()
        a, b, c = direct.pending, gram.pending, paper.pending
        if k:
            bound = 1e-9 * np.abs(a.modes.Ie) + EPS * math.sqrt(k + 1) * _term_scale(
                gram, b.modes.G)
            worst["Ie"] = max(worst["Ie"], float(np.max(np.abs(b.modes.Ie - a.modes.Ie)
                                                        / bound)))
            for key, x, y in (("Ir", a.modes.Ir, b.modes.Ir), ("J_dof", a.modes.J_dof,
                              b.modes.J_dof), ("J", c.J, b.J), ("joint", c.J, a.J)):
                worst[key] = max(worst[key], float(np.max(np.abs(y - x) / np.abs(x))) / 1e-9)
        for sup in (direct, gram, paper):
            sup.do_step(t[k], t[k + 1] - t[k])
    assert all(v < 1.0 for v in worst.values()), worst
    assert worst["J"] > 0  # compared something, not bit-equal


def test_gram_rounding_on_the_true_candidate_is_bounded(recorded, tmp_path):
    """The true candidate's int |e|^2 is zero; from the Gram matrices it is a difference of
    large terms. Measured: it stays below eps * sqrt(k + 1) * sum|terms| (about 0.35 of it at
    worst, with and without forgetting), far below what the supervisor's floor tolerates."""
    t, u = recorded
    ratios = []
    for forgetting in (0.0, 3.0):
        sup = Supervisor({"bank_file": _truth_bank(tmp_path), "cost_form": 1, "selection": 1,
                          "forgetting": forgetting})
        a = sup.coefficients[0, 7].tolist()
        b = sup.coefficients[1, 7].tolist()

        def check(k, s, a=a, b=b):
            G = s.pending.modes.G.tolist()
            for d in range(4):
                ge = G[d]
                terms = (a[d] ** 2 * ge[0][0], 2 * a[d] * b[d] * ge[0][1], b[d] ** 2 * ge[1][1],
                         2 * a[d] * ge[0][2], 2 * b[d] * ge[1][2], ge[2][2])
                s_abs = sum(map(abs, terms))
                if s_abs > 0:
                    ratios.append(abs(sum(terms)) / (EPS * math.sqrt(k + 1) * s_abs))
                # the clipped form the supervisor uses is never negative
                assert candidate_forms(ge, a[d], b[d])[0] >= 0.0

        _drive(sup, t, u, check)
    assert len(ratios) > 1000 and max(ratios) < 1.0, max(ratios)


# ------------------------------------------------------------------ the method's premise


MODES = {
    "paper": [],
    "per DOF": [PER_DOF],
    "per DOF, Gram": [PER_DOF, GRAM],
    "joint, Gram": [GRAM],
    "forgetting 2/s": ["supervisor.forgetting=2"],
    "per DOF, Gram, forgetting 2/s": [PER_DOF, GRAM, "supervisor.forgetting=2"],
    "refinement": [GRAM, "supervisor.refine_period=0.2", "supervisor.refine_fraction=0.5"],
    "per DOF, refinement": [PER_DOF, GRAM, "supervisor.refine_period=0.2",
                            "supervisor.refine_fraction=0.5"],
}


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(MODES))
def test_a_true_candidate_is_selected_in_every_mode(mode, tmp_path):
    """A bank row equal to the plant has zero fictitious error, so it ends in the loop (in
    every DOF) under every mode; refinement never replaces it (it is the best).

    With alpha = 0: at the working alpha = 1e-14, alpha int T_y^2 is ~99 % of the y cost
    (forces of 4e4 N against D22 |v| v), so per DOF a y candidate near the truth and the truth
    differ by less than the 5 % hysteresis and the early choice stays (README, "Beyond the
    paper"); the paper's joint selection at its defaults is tested in test_supervisor.py."""
    res = simulate(REPO / "ssp", RunOptions(
        engine="native", stop_time=3.0,
        settings=[f"supervisor.bank_file={_truth_bank(tmp_path)}", *MODES[mode],
                  "supervisor.alpha=0"]))
    for d in DOF:
        assert res[f"supervisor.selected_{d}"][-1] == 7, d
    for i, p in enumerate(PARAMETER_ORDER):
        assert res[f"supervisor.{p}_hat"][-1] == TRUE[i], p
    assert res["supervisor.e_fict_selected"][-1] < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("selection", [0, 1])
def test_continuous_lands_on_a_true_bank_candidate(selection, tmp_path):
    """With the truth in the box the continuous challenger is the truth (to rounding), joint
    or per DOF (alpha = 0: see the test above)."""
    res = simulate(REPO / "ssp", RunOptions(
        engine="native", stop_time=2.0,
        settings=[f"supervisor.bank_file={_truth_bank(tmp_path)}", GRAM, CONTINUOUS,
                  f"supervisor.selection={selection}", "supervisor.alpha=0"]))
    est = np.array([res[f"supervisor.{p}_hat"][-1] for p in PARAMETER_ORDER])
    np.testing.assert_allclose(est, TRUE, rtol=1e-6)


#: Every mode, the continuous ones included (the true candidate is in the box).
ALL_MODES = {**MODES, "continuous": [GRAM, CONTINUOUS],
             "per DOF, continuous": [PER_DOF, GRAM, CONTINUOUS]}


@pytest.mark.parametrize("mode", list(ALL_MODES))
def test_the_true_candidate_stays_exact_in_every_mode_under_a_known_current_and_limits(
        mode, tmp_path):
    """The premise in the scenarios, in every mode: a Gauss-Markov current that the
    supervisor is told (``vc_*`` wired from the environment) and thruster limits that the
    transient hits. The plant's pair ``{T*_applied, eta_dd}`` and the current held over the
    interval make the true candidate's filtered equation error zero, so at every point its
    fictitious error stays below 1e-6 m: the bank's own per-candidate errors where the mode
    keeps them, the shared filter's ``e = F[T]/M - (D/M) F[|nu| nu] - F[eta_dd]`` (which
    serves every mode) otherwise, and its integral ``int |e|^2`` as the mode computes it
    (own integrals or Gram forms). The truth ends in the loop (a bank row, or the continuous
    minimiser) with a fictitious error below 1e-6 m. The continuous candidate is the truth to
    1e-4 here (nominal loop: 1e-6): the weakly excited dampings D11, D33, D44 are pinned only
    to the Gram form's rounding floor, within which the hysteresis keeps the candidate."""
    errors, integrals = [], []
    m, d = TRUE[0::2], TRUE[1::2]

    def observe(k, t, units):
        p = units["supervisor"].core.pending
        if p is None or not units["supervisor"].core.started:
            return
        F = p.Zs[0].reshape(3, 4)
        errors.append(F[0] / m - (d / m) * F[1] - F[2])
        if p.E is not None:
            errors.append(p.E[7])
        if p.modes is not None:
            integrals.append(float(p.modes.Ie[:, 7].sum()))
        elif p.I is not None:
            integrals.append(float(p.I[0][7]))

    limits = [f"plant.{k}={v}" for k, v in SATURATION.items()]
    res = simulate(known_current_system(tmp_path), RunOptions(
        engine="native", variant="current", stop_time=3.0,
        settings=[f"supervisor.bank_file={_truth_bank(tmp_path)}", *ALL_MODES[mode],
                  "supervisor.alpha=0", *limits]), observer=observe)
    assert np.ptp(res["environment.vc_x"]) > 0.01  # the current varies
    # the limits are hit: the force commanded at t_k-1 is clipped in the one applied up to t_k
    assert np.mean(np.abs(res["supervisor.Tx"][:-1]) > np.abs(res["plant.Tx_applied"][1:])
                   + 1e-9) > 0.2
    assert len(errors) > 2999 and np.max(np.abs(errors)) < 1e-6
    assert len(integrals) > 2999 and max(integrals) < 3.0 * 1e-12  # int |e|^2 over 3 s
    est = np.array([res[f"supervisor.{p}_hat"][-1] for p in PARAMETER_ORDER])
    if "continuous" in mode:
        np.testing.assert_allclose(est, TRUE, rtol=1e-4)
    else:
        np.testing.assert_array_equal(est, TRUE)
        assert all(res[f"supervisor.selected_{q}"][-1] == 7 for q in DOF)
    assert res["supervisor.e_fict_selected"][-1] < 1e-6


# ------------------------------------------------------------------ per DOF = joint per DOF


@pytest.mark.parametrize("cost_form", [0, 1])
def test_per_dof_selection_is_joint_selection_on_each_dof_alone(recorded, cost_form):
    """Per-DOF selection on the whole data equals, DOF by DOF, the paper's joint selection run
    on that DOF's sub-problem (the other DOFs' measurements, reference and force set to 0, so
    their errors and integrals vanish): same rows at every point, same costs."""
    t, u = recorded
    params = {"n_candidates": 30, "seed": 2, "cost_form": cost_form, "hysteresis": 0.01}
    per_dof = Supervisor({**params, "selection": 1})
    alone = [Supervisor(params) for _ in DOF]
    # seven groups of four inputs by DOF, then the known current vc_x, vc_y, vc_z
    masks = [np.concatenate([np.tile(np.arange(4) == d, 7), np.arange(3) == d]) for d in range(4)]
    rows = {"per_dof": [], "alone": []}
    n_switches = 0
    for k in range(len(t) - 1):
        per_dof.set_inputs(slice(None), u[k])
        y = per_dof.outputs()
        rows["per_dof"].append(y[-4:].tolist())
        got = []
        for d, sup in enumerate(alone):
            sup.set_inputs(slice(None), np.where(masks[d], u[k], 0.0))
            got.append(sup.outputs()[4])
            if k:
                np.testing.assert_allclose(sup.pending.J, per_dof.pending.modes.J_dof[d],
                                           rtol=1e-13)
        rows["alone"].append(got)
        for sup in (per_dof, *alone):
            sup.do_step(t[k], t[k + 1] - t[k])
        n_switches = per_dof.n_switches
    assert rows["per_dof"] == rows["alone"]
    assert n_switches > 0 and len({tuple(r) for r in rows["per_dof"]}) > 2  # rows differ by DOF
    assert any(len(set(r)) > 1 for r in rows["per_dof"])


# ------------------------------------------------------------------ fading memory


def test_fading_memory_integrals_equal_a_direct_weighted_quadrature(recorded):
    """I(t_k) = sum_j w_j exp(-lambda (t_k - t_j)) q_j (trapezoid weights w_j), and the held
    force's int exp(-lambda (t_k - s)) T(s)^2 ds exactly, at every point, with unequal steps."""
    t, u = recorded
    lam = 3.0
    n = 600
    steps = np.where(np.arange(n) % 3 == 0, 2.5e-3, 1e-3)  # unequal steps
    sup = Supervisor({"n_candidates": 10, "seed": 5, "selection": 1, "forgetting": lam})
    q, I, IT, IT_dof = [], [], [], []

    def record(k, s):
        p = s.pending
        q.append(p.q.copy())
        I.append(p.I.copy())
        IT.append(p.IT)
        IT_dof.append(p.modes.IT_dof.copy())

    _drive(sup, t, u, record, steps=steps)
    tk = np.concatenate([[0.0], np.cumsum(steps)])[:n]
    q, I, IT, IT_dof = np.array(q), np.array(I), np.array(IT), np.array(IT_dof)
    force = u[1:n, 24:28]  # held over [t_j, t_j+1], measured at t_j+1
    for k in range(1, n, 37):
        w = np.zeros(k + 1)
        h = np.diff(tk[:k + 1])
        w[:-1] += 0.5 * h
        w[1:] += 0.5 * h
        decay = np.exp(-lam * (tk[k] - tk[:k + 1]))
        ref = np.einsum("j,j...->...", w * decay, q[:k + 1])
        np.testing.assert_allclose(I[k], ref, rtol=1e-12, atol=1e-300)
        held = (np.exp(-lam * (tk[k] - tk[1:k + 1])) - np.exp(-lam * (tk[k] - tk[:k]))) / lam
        ref_T = np.einsum("j,jd->d", held, force[:k] ** 2)
        np.testing.assert_allclose(IT_dof[k], ref_T, rtol=1e-12)
        np.testing.assert_allclose(IT[k], ref_T.sum(), rtol=1e-12)


# ------------------------------------------------------------------ continuous


def _random_problem(rng, true_ab, noise, degenerate=False):
    g = rng.normal(size=(80, 4)) * np.array([3.0, 100.0, 8.0, 10.0])
    if degenerate:  # the damping channel carries no independent data
        g[:, 1] = 0.5 * g[:, 0]
    g[:, 2] = -(true_ab[0] * g[:, 0] + true_ab[1] * g[:, 1]) + noise * rng.normal(size=80)
    return ratio_matrices((g.T @ g).tolist(), 1e6, 1e-14 * rng.uniform(0, 10), 1.0)


def _grid_min(A, B, box, n=401):
    m, d = np.meshgrid(np.linspace(box[0], box[1], n), np.linspace(box[2], box[3], n))
    X = np.stack([1 / m, -d / m, np.ones_like(m)], axis=-1)
    J = np.einsum("...i,ij,...j", X, np.array(A), X) / np.einsum("...i,ij,...j", X,
                                                                 np.array(B), X)
    return float(J.min())


def _J(A, B, M, D):
    x = np.array([1 / M, -D / M, 1.0])
    return float(x @ np.array(A) @ x / (x @ np.array(B) @ x))


@pytest.mark.parametrize(("true_md", "noise", "degenerate"), [
    ((100.0, 10.0), 1e-3, False),   # inside the box: the interior eigenvector
    ((120.0, 10.0), 1e-3, False),   # M outside: on an edge of constant M
    ((100.0, 30.0), 1e-2, False),   # D outside: on an edge of constant D
    ((150.0, 0.1), 1e-2, False),    # near a corner outside
    ((100.0, 10.0), 1e-3, True),    # B singular in (a, b): the minimum on the boundary
])
def test_box_minimum_against_scipy_and_a_grid(true_md, noise, degenerate):
    """The minimiser over the box is no worse than the best of a 401 x 401 grid, and in the
    interior it is scipy's bottom generalized eigenvector."""
    rng = np.random.default_rng(7)
    box = (90.0, 110.0, 1.0, 20.0)
    for _ in range(5):
        A, B = _random_problem(rng, (1 / true_md[0], -true_md[1] / true_md[0]), noise,
                               degenerate)
        M, D = boxmin.minimise(A, B, *box)
        assert box[0] <= M <= box[1] and box[2] <= D <= box[3]
        assert _J(A, B, M, D) <= _grid_min(A, B, box) * (1 + 1e-9)
        if true_md == (100.0, 10.0) and not degenerate:
            w, V = scipy.linalg.eigh(np.array(A), np.array(B))
            x = V[:, 0] / V[2, 0]
            np.testing.assert_allclose([1 / M, -D / M], x[:2], rtol=1e-9)


def test_box_minimum_interior_is_the_generalized_eigenvector():
    rng = np.random.default_rng(1)
    for _ in range(50):
        X = rng.normal(size=(10, 3))
        A, B = X.T @ X, np.eye(3) + 0.1 * (lambda Y: Y.T @ Y)(rng.normal(size=(5, 3)))
        w, V = scipy.linalg.eigh(A, B)
        got = boxmin.interior(A.tolist(), B.tolist())
        np.testing.assert_allclose(got, V[:2, 0] / V[2, 0], rtol=1e-7, atol=1e-12)


def test_edge_minimum_where_the_stationary_condition_is_linear():
    """Along an edge of constant D (here: b fixed, as B ignores a) the denominator is constant,
    the stationary condition is linear, and the minimum is the numerator's, mid-edge."""
    a_star = 0.0102
    A = [[1.0, 0.0, -a_star], [0.0, 1.0, 0.0], [-a_star, 0.0, a_star ** 2 + 1.0]]
    B = [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    vertices = [(0.01, 0.0), (0.011, 0.0), (0.011, -0.5), (0.01, -0.5)]
    J, a, b = boxmin.edges(A, B, vertices)
    assert (a, b) == pytest.approx((a_star, 0.0), abs=1e-15)
    assert J == pytest.approx(1.0 / 1.0)


#: A plant inside the bounds that no bank holds.
OTHER_PLANT = {"M11": 95.0, "D11": 15.0, "M22": 115.0, "D22": 395.0, "M33": 130.0, "D33": 5.0,
               "M44": 35.0, "D44": 2.5}


@pytest.mark.slow
def test_continuous_identifies_a_plant_in_no_bank():
    """On the paper's excitation (3 s), per-DOF continuous selection takes the estimates to a
    plant inside the box that none of the 20 candidates is, within 1 % (with alpha = 0: the
    alpha int |T|^2 term is the same for every candidate and, under the relative hysteresis,
    would let the loop keep an estimate whose cost excess is below 5 % of it)."""
    res = simulate(REPO / "ssp", RunOptions(
        engine="native", stop_time=3.0, settings=[f"plant.{p}={v}" for p, v in OTHER_PLANT.items()]
                  + [GRAM, CONTINUOUS, PER_DOF, "supervisor.alpha=0"]))
    bank = draw_bank(BOUNDS, 20, 1)
    true = np.array([OTHER_PLANT[p] for p in PARAMETER_ORDER])
    assert np.min(np.max(np.abs(bank - true) / true, axis=1)) > 0.05  # in no bank
    est = np.array([res[f"supervisor.{p}_hat"][-1] for p in PARAMETER_ORDER])
    np.testing.assert_allclose(est, true, rtol=0.01)
    assert all(res[f"supervisor.selected_{d}"][-1] == -1 for d in DOF)
    # identified early; later challengers differ from it by rounding only, and the Gram form's
    # rounding floor keeps them out (without it this loop switches every few steps)
    t, n_sw = res["time"], res["supervisor.n_switches"]
    assert n_sw[-1] == n_sw[t >= 0.5][0]


# ------------------------------------------------------------------ refinement


def test_refine_replaces_the_worst_around_the_best_within_the_bounds():
    rng = np.random.default_rng(0)
    n = 40
    params = rng.uniform(0, 1, size=(n, 2)) * [20, 19] + [90, 1]
    costs = rng.uniform(1, 2, size=n)
    costs[5] = 0.5  # the best
    keep = (11,)  # in the loop, and among the worst
    costs[11] = 3.0
    new, replaced = refine(params, costs, keep, 0.5, np.array([90.0, 1.0]),
                           np.array([110.0, 20.0]), np.random.default_rng([1, 0, 0]))
    assert len(replaced) == 20 and 5 not in replaced and 11 not in replaced
    worst = [i for i in np.argsort(-costs) if i not in (5, 11)][:20]
    assert sorted(replaced.tolist()) == sorted(worst)
    untouched = np.setdiff1d(np.arange(n), replaced)
    np.testing.assert_array_equal(new[untouched], params[untouched])
    assert np.all(new >= [90, 1]) and np.all(new <= [110, 20])
    again, _ = refine(params, costs, keep, 0.5, np.array([90.0, 1.0]), np.array([110.0, 20.0]),
                      np.random.default_rng([1, 0, 0]))
    np.testing.assert_array_equal(again, new)


def test_refine_spread_shrinks_as_the_costs_separate():
    """sigma = sqrt(J_best / J_q) * (the bank's rms distance from the best): draws from a large
    bank with wide bounds have that standard deviation about the best."""
    rng = np.random.default_rng(3)
    n = 20000
    params = rng.normal(size=(n, 2)) * [1.0, 2.0] + [50.0, 50.0]
    params[0] = [50.0, 50.0]
    spread = np.sqrt(np.mean((params - params[0]) ** 2, axis=0))
    for j_best, j_rest in ((1.0, 1.0), (0.25, 1.0), (0.01, 1.0)):
        costs = np.full(n, j_rest)
        costs[0] = j_best
        new, replaced = refine(params, costs, (), 0.5, np.zeros(2), np.full(2, 100.0),
                               np.random.default_rng(9))
        drawn = new[replaced] - params[0]
        np.testing.assert_allclose(drawn.std(axis=0), math.sqrt(j_best / j_rest) * spread,
                                   rtol=0.03)


def test_reflection_keeps_any_value_inside():
    lo, hi = np.array([1.0, -2.0]), np.array([3.0, 5.0])
    x = np.random.default_rng(2).normal(size=(1000, 2)) * 1e3
    y = reflect(x, lo, hi)
    assert np.all(y >= lo) and np.all(y <= hi)
    inside = np.array([[2.0, 0.0], [1.0, 5.0]])
    np.testing.assert_array_equal(reflect(inside, lo, hi), inside)
    np.testing.assert_allclose(reflect(np.array([[3.5, -2.5]]), lo, hi), [[2.5, -1.5]])


@pytest.mark.parametrize("selection", [0, 1])
def test_refinement_stays_in_the_bounds_and_repeats_from_its_seed(selection):
    def banks(seed):
        out = []

        def observer(k, t, units):
            out.append(units["supervisor"].core.bank.copy())

        simulate(REPO / "ssp", RunOptions(
            engine="native", stop_time=1.0,
            settings=[GRAM, f"supervisor.selection={selection}", f"supervisor.seed={seed}",
                      "supervisor.refine_period=0.1", "supervisor.refine_fraction=0.5"]),
            observer=observer)
        return np.array(out)

    first = banks(1)
    assert len({b.tobytes() for b in first}) >= 10  # refined at every 0.1 s
    assert np.all(first >= LO) and np.all(first <= HI)
    np.testing.assert_array_equal(banks(1), first)
    assert not np.array_equal(banks(2)[-1], first[-1])


def test_state_round_trip_keeps_a_refined_bank_and_the_gram_matrices(recorded):
    """get_state / set_state (through the FMU state codec) restores the refined bank, the Gram
    matrices and the loop's candidate: the continuation is identical."""
    t, u = recorded
    params = {"cost_form": 1, "selection": 1, "continuous": 0, "refine_period": 0.05,
              "forgetting": 1.0}
    a = Supervisor(params)
    _drive(a, t[:301], u[:301])
    blob = state_to_bytes(a.get_state())
    first = _drive(a, t[300:601] - t[300], u[300:601])
    b = Supervisor(params)
    b.set_state(state_from_bytes(blob))
    np.testing.assert_array_equal(_drive(b, t[300:601] - t[300], u[300:601]), first)
    assert a.n_refinements > 5
    assert not np.array_equal(a.bank, Supervisor(params).bank)


# ------------------------------------------------------------------ parameters and engines


@pytest.mark.parametrize(("name", "value", "match"), [
    ("selection", 2, "selection"), ("cost_form", -1, "cost_form"),
    ("continuous", 0.5, "continuous"), ("forgetting", -0.1, "forgetting"),
    ("refine_period", -1.0, "refine_period"), ("refine_fraction", 1.0, "refine_fraction"),
    ("forgetting", float("nan"), "forgetting"),
])
def test_bad_mode_parameters_name_the_parameter(name, value, match):
    with pytest.raises(ParameterError, match=match):
        Supervisor({name: value})


@pytest.mark.parametrize("name", ["refine_period", "continuous"])
def test_modes_without_a_history_need_the_gram_form(name):
    with pytest.raises(ParameterError, match=f"{name}: needs cost_form = 1"):
        Supervisor({name: 1})


def test_fmi_engine_agrees_with_native_in_the_new_modes(system_with_fmus):
    """The FMU carries the same cores: continuous per-DOF selection with fading memory on a
    plant that changes mid-run gives the same run through FMI as natively."""
    settings = [GRAM, PER_DOF, CONTINUOUS, "supervisor.forgetting=3",
                "supervisor.refine_period=0.1", "plant.change_time=0.25",
                "plant.M11_after=104", "supervisor.alpha=0"]
    native = simulate(system_with_fmus, RunOptions(engine="native", stop_time=0.5,
                                                   settings=settings))
    fmi = simulate(system_with_fmus, RunOptions(engine="fmi", stop_time=0.5, settings=settings))
    for col in [f"plant.{d}" for d in DOF] + [f"supervisor.{p}_hat" for p in PARAMETER_ORDER]:
        np.testing.assert_allclose(fmi[col], native[col], rtol=1e-12, atol=1e-9, err_msg=col)
    for col in NEW_COLUMNS + ("supervisor.n_switches",):
        np.testing.assert_array_equal(fmi[col], native[col])
    assert native["supervisor.n_switches"][-1] > 0


# ------------------------------------------------------------------ verify


def _closed_form_max_re(plant: dict, phi: np.ndarray, v: np.ndarray, l1=25.0, l2=625.0):
    """Per DOF, the roots of s^2 + a1 s + a0 of the frozen computed-torque loop:
    a1 = (Mh/M) L1 + 2 (D - Dh) |v| / M, a0 = (Mh/M) L2."""
    out = []
    for i in range(4):
        M, D = plant[f"M{i + 1}{i + 1}"], plant[f"D{i + 1}{i + 1}"]
        mh, dh = phi[2 * i], phi[2 * i + 1]
        roots = np.roots([1.0, (mh / M) * l1 + 2 * (D - dh) * abs(v[i]) / M, (mh / M) * l2])
        out.append(float(np.max(roots.real)))
    return np.array(out)


@pytest.mark.slow
def test_verify_checks_the_candidate_in_the_loop_per_dof():
    """With continuous per-DOF selection the frozen-time check follows the parameters actually
    in the loop (no bank row): its per-DOF real parts are the closed-form roots; with the
    paper's joint selection it is the selected bank candidate's check."""
    from auvcosim.analysis.verify import VerifyOptions, run_verification

    v = run_verification(REPO / "ssp", VerifyOptions(
        stop_time=2.0, settings=[GRAM, PER_DOF, CONTINUOUS, "supervisor.alpha=0"]))
    li = v.report["linearization"]["in_loop"]
    data, t = v.result.data, v.result.data["time"]
    for j, tj in enumerate(v.report["linearization"]["t"]):
        k = int(np.searchsorted(t, tj - 1e-12))
        phi = np.array([data[f"supervisor.{p}_hat"][k] for p in PARAMETER_ORDER])
        np.testing.assert_array_equal(li["parameters"][j], phi)
        vel = np.array([data[f"plant.{d}_dot"][k] for d in DOF])
        np.testing.assert_allclose(li["max_real_part_per_dof"][j],
                                   _closed_form_max_re(NOMINAL, phi, vel), rtol=1e-6)
    assert (np.asarray(li["rows_per_dof"])[-1] == -1).all()
    assert li["hurwitz_all"]

    joint = run_verification(REPO / "ssp", VerifyOptions(stop_time=1.0)).report["linearization"]
    sel = joint["selected_at_points"]
    np.testing.assert_allclose(joint["in_loop"]["max_real_part"],
                               [joint["candidates_max_real_part"][s][j]
                                for j, s in enumerate(sel)], rtol=1e-12)


def test_verify_refuses_a_changing_plant(tmp_path, capsys):
    from conftest import assert_bad_input

    from auvcosim.cli import main

    rc = main(["verify", str(REPO / "ssp"), "--output-dir", str(tmp_path / "v"), "--set",
               "plant.change_time=10"])
    assert_bad_input(rc, capsys, "change_time")
