"""The supervisor: bank, fictitious-reference filter, cost, hysteresis switching."""

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from auvcosim.model.controller import computed_torque
from auvcosim.model.parameters import (
    BOUNDS,
    D_COLUMNS,
    M_COLUMNS,
    NOMINAL,
    PARAMETER_ORDER,
    ParameterError,
)
from auvcosim.model.supervisor import (
    Supervisor,
    draw_bank,
    expm,
    filter_matrices,
    hysteresis_switch,
    load_bank,
    write_bank,
)
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
TRUE = np.array([NOMINAL[p] for p in PARAMETER_ORDER])


def test_expm_matches_scipy():
    rng = np.random.default_rng(0)
    for scale in (1e-3, 0.3, 5.0, 40.0):
        a = rng.normal(size=(3, 3)) * scale
        np.testing.assert_allclose(expm(a), scipy.linalg.expm(a), rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("h", [1e-3, 1e-2])
def test_filter_discretisation_is_exact_for_a_held_input(h):
    L1, L2, w = 25.0, 625.0, 3.7
    Ad, Bd = filter_matrices(L1, L2, h)
    z0 = np.array([0.2, -1.0])
    ref = solve_ivp(lambda t, z: [z[1], -L2 * z[0] - L1 * z[1] + w], (0, h), z0,
                    rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Ad @ z0 + Bd * w, ref.y[:, -1], atol=1e-11)


def test_bank_is_uniform_in_the_bounds_and_reproducible():
    bank = draw_bank(BOUNDS, 2000, seed=7)
    lo = np.array([BOUNDS[p][0] for p in PARAMETER_ORDER])
    hi = np.array([BOUNDS[p][1] for p in PARAMETER_ORDER])
    assert np.all(bank >= lo) and np.all(bank <= hi)
    # the mean of a uniform sample: within 4 standard errors of the midpoint
    se = (hi - lo) / np.sqrt(12 * len(bank))
    assert np.all(np.abs(bank.mean(axis=0) - (lo + hi) / 2) < 4 * se)
    np.testing.assert_array_equal(bank, draw_bank(BOUNDS, 2000, seed=7))


def test_bank_file_round_trip(tmp_path):
    bank = draw_bank(BOUNDS, 5, seed=1)
    write_bank(tmp_path / "bank.csv", bank)
    np.testing.assert_array_equal(load_bank(tmp_path / "bank.csv"), bank)


@pytest.mark.parametrize(("text", "match"), [
    ("M11,D11\n1,2\n", "header"),
    (",".join(PARAMETER_ORDER) + "\n1,2,3,4,5,6,7,x\n", "line 2: not a number"),
    (",".join(PARAMETER_ORDER) + "\n1,2,3,4,5,6,7,-8\n", "line 2: D44"),
    (",".join(PARAMETER_ORDER) + "\n", "no candidate"),
])
def test_bad_bank_files_name_file_and_line(tmp_path, text, match):
    path = tmp_path / "bank.csv"
    path.write_text(text)
    with pytest.raises(ParameterError, match=match) as err:
        load_bank(path)
    assert "bank.csv" in str(err.value)


@pytest.mark.parametrize(("name", "value"), [("Lambda1", 0.0), ("Lambda2", -1.0), ("rho", 0.0),
                                             ("alpha", -1e-9), ("hysteresis", -0.1),
                                             ("n_candidates", 0), ("n_candidates", 10**11),
                                             ("M22_min", float("nan"))])
def test_bad_supervisor_parameters_name_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        Supervisor({name: value})


def test_bound_with_min_above_max_is_refused():
    with pytest.raises(ParameterError, match="M11_min"):
        Supervisor({"M11_min": 120.0, "M11_max": 110.0})


def test_hysteresis_never_switches_on_a_margin_below_h():
    rng = np.random.default_rng(5)
    h = 0.1
    for _ in range(2000):
        costs = rng.uniform(0.5, 1.5, size=6)
        current = int(rng.integers(6))
        new = hysteresis_switch(current, costs, h)
        if new != current:
            assert costs[current] > (1 + h) * costs.min()
            assert costs[new] == costs.min()
        else:
            assert costs[current] <= (1 + h) * costs.min()


def test_hysteresis_stops_switching_on_monotone_costs():
    # monotone non-decreasing, bounded costs J_i(t) = a_i (1 - exp(-b_i t)) + c_i
    rng = np.random.default_rng(11)
    n = 20
    a, b, c = rng.uniform(1, 2, n), rng.uniform(0.1, 10, n), rng.uniform(1e-3, 1e-2, n)
    t = np.linspace(0, 50, 20001)
    current, switches = int(np.argmin(c)), []
    for tk in t:
        new = hysteresis_switch(current, a * (1 - np.exp(-b * tk)) + c, 0.05)
        if new != current:
            switches.append(tk)
            current = new
    assert len(switches) <= n - 1
    limits = a + c
    assert limits[current] <= 1.05 * limits.min()
    assert not switches or switches[-1] < 25.0  # settled long before the end


def _bank_with_truth(tmp_path, row=7, n=20, seed=3):
    bank = draw_bank(BOUNDS, n, seed)
    bank[row] = TRUE
    path = tmp_path / "bank.csv"
    write_bank(path, bank)
    return path


@pytest.mark.parametrize("supervisor_step", [1e-3, 1e-2])
def test_true_candidate_has_zero_fictitious_error_and_is_selected(tmp_path, supervisor_step):
    """The method's premise: a candidate equal to the plant is never falsified."""
    path = _bank_with_truth(tmp_path)
    worst = []

    def observe(k, t, units):
        sup = units["supervisor"].core
        if sup.pending is not None:
            worst.append(float(np.max(np.abs(sup.pending.E[7]))))

    res = simulate(REPO / "ssp", RunOptions(
        engine="native", stop_time=10.0,
        steps={"supervisor": supervisor_step, "trajectory": supervisor_step},
        settings=[f"supervisor.bank_file={path}"]), observer=observe)
    assert len(worst) > 100
    assert max(worst) < 1e-6
    assert res["supervisor.selected"][-1] == 7
    for i, p in enumerate(PARAMETER_ORDER):
        assert res[f"supervisor.{p}_hat"][-1] == TRUE[i]


def test_candidates_are_independent_of_the_rest_of_the_bank(tmp_path):
    """Vectorised update: a candidate's fictitious error does not depend on its neighbours."""
    res = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=1.0))
    big = Supervisor({"n_candidates": 50, "seed": 9})
    single = Supervisor({"bank_file": str(_write(tmp_path, big.bank[[13]]))})
    names = [n for n in big.interface.input_names if not n.startswith("vc_")]  # no current
    cols = [f"plant.{n}" if not n.endswith(("_des", "_des_dot", "_des_ddot")) else
            f"trajectory.{n}" for n in names]
    inputs = np.column_stack([res[c] for c in cols] + [np.zeros(len(res.data))] * 3)
    for k in range(len(inputs)):
        for sup in (big, single):
            sup.set_inputs(slice(None), inputs[k])
        # drive both with the same force: the bank's own choice would differ
        big.outputs()
        single.outputs()
        np.testing.assert_allclose(big.pending.E[13], single.pending.E[0],
                                   rtol=1e-12, atol=1e-15)
        big.do_step(k * 1e-3, 1e-3)
        single.do_step(k * 1e-3, 1e-3)
        single.T_prev = big.T_prev.copy()


def _write(tmp_path, bank):
    path = tmp_path / "one.csv"
    write_bank(path, bank)
    return path


@pytest.mark.parametrize("known_current", [False, True])
def test_costs_and_force_match_an_independent_implementation(known_current):
    """Eq. 20 filtered per candidate and per DOF with scipy's expm, trapezoidal integrals of
    |e|^2 and |r|^2, the applied force held over each interval, eq. 31 and eq. 13: written out
    here candidate by candidate, against the supervisor's vectorised, shared-channel form.
    With a known current ``v_c`` the damping terms use ``eta_d - v_c`` (yaw has none)."""
    rng = np.random.default_rng(4)
    n, L1, L2, h, alpha, rho = 5, 25.0, 625.0, 0.004, 1e-6, 2.0
    sup = Supervisor({"n_candidates": n, "seed": 3, "alpha": alpha, "rho": rho,
                      "hysteresis": 0.0})
    Mh, Dh = sup.bank[:, M_COLUMNS], sup.bank[:, D_COLUMNS]
    phi = scipy.linalg.expm(np.array([[0, 1, 0], [-L2, -L1, 1], [0, 0, 0.0]]) * h)
    z = np.zeros((n, 4, 2))
    Ie, Ir, IT = np.zeros(n), np.zeros(n), 0.0
    e2_prev = r2_prev = c_prev = None
    for k in range(30):
        u = rng.normal(size=28) * np.repeat([1.0, 2.0, 5.0, 10.0, 3.0, 4.0, 300.0], 4)
        c = rng.normal(size=3) if known_current else np.zeros(3)
        u = np.concatenate([u, c])
        sup.set_inputs(slice(None), u)
        y = sup.outputs()
        eta, v, a, applied = u[0:4], u[4:8], u[8:12], u[24:28]
        rel = v - np.append(c, 0.0)  # in the force: the current now
        if k == 0:
            e2, r2 = np.zeros(n), np.full(n, eta @ eta)
        else:
            held = v - np.append(c_prev, 0.0)  # in w: the current held over the interval
            w = (applied - Dh * np.abs(held) * held) / Mh - a  # eq. 20 minus eta's dynamics
            for i in range(n):
                for d in range(4):
                    z[i, d] = (phi @ [z[i, d, 0], z[i, d, 1], w[i, d]])[:2]
            E = z[:, :, 0]
            e2, r2 = (E**2).sum(1), ((E + eta) ** 2).sum(1)
            Ie += 0.5 * h * (e2_prev + e2)
            Ir += 0.5 * h * (r2_prev + r2)
            IT += h * applied @ applied
        J = (Ie + alpha * IT) / (Ir + rho)
        np.testing.assert_allclose(sup.pending.J, J, rtol=1e-9, atol=1e-300)
        sel = int(np.argmin(J)) if k else 0
        assert y[4] == sel
        e_, e_d = u[12:16] - eta, u[16:20] - v
        force = Mh[sel] * (u[20:24] + L1 * e_d + L2 * e_) + Dh[sel] * np.abs(rel) * rel
        np.testing.assert_allclose(y[:4], force, rtol=1e-12)
        if not known_current:
            np.testing.assert_allclose(y[:4], computed_torque(Mh[sel], Dh[sel], L1, L2, eta, v,
                                                              u[12:16], u[16:20], u[20:24]),
                                       rtol=1e-13)
        e2_prev, r2_prev, c_prev = e2, r2, c
        sup.do_step(k * h, h)


@pytest.mark.parametrize(("algorithm", "measured_force", "premise_holds"), [
    ("jacobi", 1, True), ("jacobi", 0, False)])
def test_measured_force_keeps_the_premise_under_jacobi(tmp_path, algorithm, measured_force,
                                                       premise_holds):
    """Under Jacobi (libcosim's algorithm) the plant receives the force read before the
    supervisor saw the new measurement, not the one the supervisor committed: only the force
    measured at the plant pairs correctly with the measured acceleration."""
    path = _bank_with_truth(tmp_path)
    worst = []

    def observe(k, t, units):
        p = units["supervisor"].core.pending
        if p is not None:
            worst.append(float(np.max(np.abs(p.E[7]))))

    res = simulate(REPO / "ssp", RunOptions(engine="native", algorithm=algorithm, stop_time=3.0,
                                            settings=[f"supervisor.bank_file={path}",
                             f"supervisor.measured_force={measured_force}"]),
                   observer=observe)
    assert (max(worst) < 1e-6) == premise_holds
    assert (res["supervisor.selected"][-1] == 7) == premise_holds
