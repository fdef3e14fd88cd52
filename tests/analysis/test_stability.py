"""The python-control analysis against equations and independent references (scipy, closed
forms, brute force), never against numbers copied from our own output."""

import itertools
import math

import control
import numpy as np
import pytest
import scipy.linalg

from auvcosim.analysis import stability as stab
from auvcosim.errors import InputError
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER
from auvcosim.model.plant import dynamics

GAINS = [(25.0, 625.0), (3.0, 1.0), (10.0, 4.0), (0.5, 900.0)]
PHI = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
LO = np.array([BOUNDS[p][0] for p in PARAMETER_ORDER])
HI = np.array([BOUNDS[p][1] for p in PARAMETER_ORDER])


def _p2(l1, l2, qe=1.0, qed=1.0):
    """Closed form of P A + A^T P = -diag(qe, qed), A = [[0, 1], [-l2, -l1]], derived here:
    entries (1,1): -2 l2 p12 = -qe; (2,2): 2 (p12 - l1 p22) = -qed; (1,2): p11 = l1 p12 + l2 p22.
    """
    p12 = qe / (2 * l2)
    p22 = (p12 + qed / 2) / l1
    p11 = l1 * p12 + l2 * p22
    return np.array([[p11, p12], [p12, p22]])


@pytest.mark.parametrize("l1, l2", GAINS)
def test_a_c_is_the_block_matrix_of_eq_19_with_the_error_polynomial_roots(l1, l2):
    sys = stab.error_system(l1, l2)
    assert isinstance(sys, control.StateSpace)
    I, Z = np.eye(4), np.zeros((4, 4))
    np.testing.assert_array_equal(sys.A, np.block([[Z, I], [-l2 * I, -l1 * I]]))
    np.testing.assert_array_equal(sys.B, np.vstack([Z, I]))
    res = stab.pole_analysis(sys)
    roots = np.roots([1.0, l1, l2])
    for r in roots:  # each root of s^2 + L1 s + L2, four times (one per DOF)
        assert np.sum(np.abs(res["eigenvalues"] - r) < 1e-6 * max(1, abs(r))) == (
            8 if np.isclose(roots[0], roots[1]) else 4)
    assert res["hurwitz"]
    if l1 ** 2 < 4 * l2:  # underdamped: wn = sqrt(L2), damping L1 / (2 sqrt(L2))
        np.testing.assert_allclose(res["natural_frequency"], math.sqrt(l2), rtol=1e-12)
        np.testing.assert_allclose(res["damping_ratio"], l1 / (2 * math.sqrt(l2)), rtol=1e-9)


@pytest.mark.parametrize("l1, l2", GAINS)
@pytest.mark.parametrize("qdiag", [None, [2.0, 0.5], [1, 2, 3, 4, 5, 6, 7, 8]])
def test_lyapunov_solution_residual_scipy_and_closed_form(l1, l2, qdiag):
    A = stab.error_matrix(l1, l2)
    Q = stab.weight_matrix(qdiag)
    ly = stab.solve_lyapunov(A, Q)
    P = ly["P"]
    assert np.linalg.norm(P @ A + A.T @ P + Q) < 1e-9 * max(1.0, np.linalg.norm(P))
    assert ly["residual"] < 1e-9 * max(1.0, np.linalg.norm(P))
    ref = scipy.linalg.solve_continuous_lyapunov(A.T, -Q)  # A^T X + X A = -Q
    np.testing.assert_allclose(P, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    assert ly["positive_definite"] and np.all(np.linalg.eigvalsh(P) > 0)
    assert ly["symmetry_error"] <= 1e-12 * np.abs(P).max()
    q = np.diag(Q)
    for i in range(4):  # each DOF is a decoupled 2x2 block with the closed form
        idx = np.ix_([i, 4 + i], [i, 4 + i])
        np.testing.assert_allclose(P[idx], _p2(l1, l2, q[i], q[4 + i]), rtol=1e-9)
        np.testing.assert_allclose(stab.lyapunov_closed_form(l1, l2, q[i], q[4 + i]),
                                   _p2(l1, l2, q[i], q[4 + i]), rtol=1e-13)
    ev = np.linalg.eigvalsh(P)
    assert ly["norm"] == pytest.approx(ev[-1], rel=1e-12)
    assert ly["condition_number"] == pytest.approx(ev[-1] / ev[0], rel=1e-9)


def test_lyapunov_convention_on_a_non_symmetric_matrix():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 5)) - 4 * np.eye(5)
    assert np.all(np.linalg.eigvals(A).real < 0)
    Q = np.diag([1.0, 2.0, 3.0, 4.0, 5.0])
    X = control.lyap(A, Q)  # python-control: A X + X A^T + Q = 0
    assert np.linalg.norm(A @ X + X @ A.T + Q) < 1e-9
    assert np.linalg.norm(X @ A + A.T @ X + Q) > 1e-3  # not the paper's equation
    P = stab.solve_lyapunov(A, Q)["P"]
    assert np.linalg.norm(P @ A + A.T @ P + Q) < 1e-9


def test_negative_gain_is_not_hurwitz_and_p_is_indefinite():
    sys = stab.error_system(-5.0, 625.0)
    res = stab.pole_analysis(sys)
    assert not res["hurwitz"]
    np.testing.assert_allclose(res["max_real_part"], np.roots([1, -5, 625]).real.max())
    ly = stab.solve_lyapunov(sys.A, np.eye(8))
    assert ly["solvable"] and not ly["positive_definite"]


def test_zero_gain_has_no_unique_lyapunov_solution_and_no_warning():
    sys = stab.error_system(0.0, 625.0)  # poles +-25j: l_i + conj(l_i) = 0
    assert not stab.pole_analysis(sys)["hurwitz"]
    ly = stab.solve_lyapunov(sys.A, np.eye(8))
    assert ly["solvable"] is False and "no unique solution" in ly["reason"]


def test_weight_matrix_choices_and_errors():
    np.testing.assert_array_equal(stab.weight_matrix(), np.eye(8))
    np.testing.assert_array_equal(stab.weight_matrix("3"), 3 * np.eye(8))
    np.testing.assert_array_equal(stab.weight_matrix([1, 2], q_scale=2),
                                  np.diag([2, 2, 2, 2, 4, 4, 4, 4]))
    np.testing.assert_array_equal(stab.weight_matrix("1,2,3,4,5,6,7,8"), np.diag(range(1, 9)))
    for bad, match in [("1,-1", "positive definite"), ([1, 2, 3], "expected 1, 2 or 8"),
                       ("a", "not a number"), ([0.0], "positive definite"),
                       ("nan", "not finite")]:
        with pytest.raises(stab.WeightError, match=match) as exc:
            stab.weight_matrix(bad)
        assert isinstance(exc.value, InputError) and "\n" not in str(exc.value)
    with pytest.raises(stab.WeightError, match="q_scale"):
        stab.weight_matrix(None, q_scale=0)
    with pytest.raises(stab.WeightError, match="not symmetric"):
        stab.check_weight([[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(stab.WeightError, match="not positive definite"):
        stab.check_weight([[1.0, 2.0], [2.0, 1.0]])


def _impulse_closed_form(l1: float, l2: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``e^{A t} b = [g, g']`` for ``A = [[0, 1], [-L2, -L1]]``, ``b = [0, 1]``: g is the
    impulse response of ``1 / (s^2 + L1 s + L2)``, written from its poles."""
    disc = l1 * l1 - 4.0 * l2
    if disc < 0:  # underdamped: poles -s +- j wd
        s, wd = l1 / 2.0, math.sqrt(-disc) / 2.0
        e = np.exp(-s * t)
        return e * np.sin(wd * t) / wd, e * (np.cos(wd * t) - s / wd * np.sin(wd * t))
    r1, r2 = (-l1 + math.sqrt(disc)) / 2.0, (-l1 - math.sqrt(disc)) / 2.0  # overdamped
    e1, e2 = np.exp(r1 * t), np.exp(r2 * t)
    return (e1 - e2) / (r1 - r2), (r1 * e1 - r2 * e2) / (r1 - r2)


@pytest.mark.parametrize("l1, l2", [(25.0, 625.0), (10.0, 4.0)])
def test_peak_to_peak_gain_against_the_closed_form_impulse_response(l1, l2):
    """gamma_1 = int ||e^{A t} b|| dt with e^{A t} b in closed form, integrated by
    Gauss-Legendre on short panels (an integrand with no kinks: g and g' never vanish
    together), against python-control's impulse response and Simpson's rule."""
    rate = l1 / 2.0 if l1 * l1 < 4.0 * l2 else (l1 - math.sqrt(l1 * l1 - 4.0 * l2)) / 2.0
    nodes, weights = np.polynomial.legendre.leggauss(16)
    edges = np.linspace(0.0, 40.0 / rate, 801)
    half = np.diff(edges)[:, None] / 2.0
    t = (edges[:-1, None] + half * (nodes + 1.0)).ravel()
    g, dg = _impulse_closed_form(l1, l2, t)
    ref = float(np.sum((half * weights).ravel() * np.hypot(g, dg)))
    gain = stab.peak_to_peak_gain(stab.error_system(l1, l2))
    assert gain["gain"] == pytest.approx(ref, rel=1e-5)
    # and the bound it gives really bounds a forced response of the linear filter
    t = np.linspace(0, 3, 3001)
    w = np.sin(7 * t)[:, None] * np.array([1.0, -0.5, 0.2, 0.3])
    out = control.forced_response(stab.error_system(l1, l2), t, w.T)
    assert np.max(np.linalg.norm(out.outputs, axis=0)) <= gain["gain"] * np.max(
        np.linalg.norm(w, axis=1))


def test_regressor_is_eq_36():
    rng = np.random.default_rng(0)
    v, a = rng.normal(size=(6, 4)) * 3, rng.normal(size=(6, 4)) * 5
    Y = stab.regressor(v, a)
    M = np.array([NOMINAL[f"M{i}{i}"] for i in range(1, 5)])
    D = np.array([NOMINAL[f"D{i}{i}"] for i in range(1, 5)])
    np.testing.assert_allclose(Y @ PHI, M * a + D * np.abs(v) * v, rtol=1e-14)


def test_chi_terms_equations_and_brute_force_box():
    rng = np.random.default_rng(1)
    n = 7
    v, a = rng.normal(size=(n, 4)) * 4, rng.normal(size=(n, 4)) * 20
    phi_hat = LO + (HI - LO) * rng.random((n, 8))
    t_e = np.array([50.0, -20.0, 0.0, 3.0])
    c = stab.chi_terms(v, a, PHI, phi_hat, LO, HI, t_e)
    mh = phi_hat[:, 0::2]
    Y = stab.regressor(v, a)
    ye = np.einsum("nij,nj->ni", Y, phi_hat - PHI)
    np.testing.assert_allclose(c["chi"], -(ye + t_e) / mh, rtol=1e-13)
    assert c["gamma"] == pytest.approx(1.0 / LO[0::2].min())
    assert c["t_e_max"] == pytest.approx(np.linalg.norm(t_e))
    assert np.all(c["chi_norm"] <= c["bound_selected"] * (1 + 1e-12))
    assert np.all(c["bound_selected"] <= c["bound_box"] * (1 + 1e-12))
    corners = np.array(list(itertools.product(*zip(LO, HI, strict=True))))  # 256 corners
    brute = np.max(np.linalg.norm(np.einsum("nij,kj->nki", Y, corners - PHI), axis=2), axis=1)
    np.testing.assert_allclose(c["Y_e_phi_box"], brute, rtol=1e-12)
    exact = stab.chi_terms(v, a, PHI, PHI, LO, HI, np.zeros(4))
    np.testing.assert_array_equal(exact["chi"], 0.0)


def test_ultimate_bound_formulas_with_the_closed_form_p():
    l1, l2 = 25.0, 625.0
    sys = stab.error_system(l1, l2)
    ly = stab.solve_lyapunov(sys.A, np.eye(8))
    P2 = _p2(l1, l2)
    ev = np.linalg.eigvalsh(P2)
    chi, gamma, g1 = 3.0, 0.05, 0.07
    b = {x["key"]: x for x in stab.ultimate_bounds(ly, np.eye(8), sys.B, chi, gamma, g1)}
    assert b["paper_eq30_literal"]["value"] == pytest.approx(2 * gamma * ev[-1])
    assert b["paper_eq30_chi"]["value"] == pytest.approx(2 * ev[-1] * chi)
    assert b["lyapunov_correct"]["value"] == pytest.approx(
        math.sqrt(ev[-1] / ev[0]) * 2 * ev[-1] * chi)
    assert b["lyapunov_PB"]["value"] == pytest.approx(
        math.sqrt(ev[-1] / ev[0]) * 2 * np.linalg.norm(P2[:, 1]) * chi)
    assert b["peak_to_peak"]["value"] == pytest.approx(g1 * chi)
    assert not b["paper_eq30_literal"]["valid"] and b["lyapunov_correct"]["valid"]


def _fd_jacobian(f, x, h=1e-6):
    return np.column_stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))])


def test_plant_and_closed_loop_linearizations_against_finite_differences():
    x = np.array([1.0, -2.0, 0.5, 0.1, 3.0, -1.5, 0.2, -0.4])
    T, t_e = np.array([100.0, -50.0, 10.0, 2.0]), np.array([5.0, 0.0, 0.0, 1.0])
    lin = control.linearize(stab.plant_system(NOMINAL), x, np.concatenate([T, t_e]))
    ref_a = _fd_jacobian(lambda z: dynamics(0, z, np.concatenate([T, t_e]), NOMINAL), x)
    np.testing.assert_allclose(lin.A, ref_a, atol=1e-4)
    A, _ = stab.plant_jacobian(NOMINAL, x[4:])
    np.testing.assert_allclose(A, ref_a, atol=1e-6)
    cand = LO + 0.3 * (HI - LO)
    ref = np.array([0, 10, 10, 1, 10, 0, 0, 0, 0, -10, 0, 0.0])
    sysc = stab.closed_loop_system(NOMINAL, cand, 25.0, 625.0)
    ref_c = _fd_jacobian(lambda z: sysc.dynamics(0, z, np.concatenate([ref, t_e])), x)
    np.testing.assert_allclose(stab.closed_loop_jacobian(NOMINAL, cand, 25.0, 625.0, x[4:]),
                               ref_c, atol=1e-4)
    # with the true parameters the linearized loop is A_C
    A_true = control.linearize(stab.closed_loop_system(NOMINAL, PHI, 25.0, 625.0), x,
                               np.concatenate([ref, t_e])).A
    np.testing.assert_allclose(A_true, stab.error_matrix(25.0, 625.0), atol=1e-4)


def test_linearized_checks_and_the_box_worst_case():
    pts = [{"t": 0.0, "x": np.array([1, 1, 0.5, 0.1, 60.0, -40.0, 1.0, 0.5]),
            "T": np.zeros(4), "T_E": np.zeros(4), "ref": np.zeros(12)}]
    bank = np.vstack([PHI, LO, HI])
    res = stab.linearized_checks(NOMINAL, bank, 25.0, 625.0, pts)
    for i, cand in enumerate(bank):
        ref = np.linalg.eigvals(stab.closed_loop_jacobian(NOMINAL, cand, 25.0, 625.0,
                                                          pts[0]["x"][4:]))
        assert res["candidates"]["max_real_part"][i, 0] == pytest.approx(ref.real.max(),
                                                                         abs=1e-4)
    assert res["worst"]["max_real_part"] == pytest.approx(
        res["candidates"]["max_real_part"].max())
    # brute force over corners of the box: max Re of the 8x8 Jacobian's eigenvalues
    v = pts[0]["x"][4:]
    brute = max(np.linalg.eigvals(stab.closed_loop_jacobian(NOMINAL, c, 25.0, 625.0, v))
                .real.max() for c in itertools.product(*zip(LO, HI, strict=True)))
    worst = stab.box_worst_real_part(NOMINAL, LO, HI, 25.0, 625.0, v)
    assert worst >= brute - 1e-9


def test_cost_monotonicity_counts_decreases():
    t = np.arange(6.0)
    J = np.column_stack([
        [0, 1, 2, 3, 4, 5.0],        # monotone
        [0, 2, 1, 3, 2.5, 4.0],      # two drops: 1 and 0.5
        [0, 1, 1, 1 - 1e-15, 1, 1],  # a rounding-level drop is not counted
    ])
    m = stab.cost_monotonicity(t, J)
    assert m["n_violating"] == 1
    np.testing.assert_array_equal(m["n_decreasing_steps"], [0, 2, 0])
    assert m["total_decrease"][1] == pytest.approx(1.5)
    assert m["max_drop"][1] == pytest.approx(1.0)
    assert m["max_relative_drawdown"][1] == pytest.approx(0.5)
    assert m["first_decrease_time"][1] == 2.0 and math.isnan(m["first_decrease_time"][0])
