"""The supervisor: bank, fictitious-reference filter, cost, hysteresis switching."""

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from auvcosim.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER, ParameterError
from auvcosim.simulation import simulate
from auvcosim.supervisor import (
    Supervisor,
    draw_bank,
    expm,
    filter_matrices,
    hysteresis_switch,
    load_bank,
    write_bank,
)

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
                                             ("n_candidates", 0), ("M22_min", float("nan"))])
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
            worst.append(float(np.max(np.abs(sup.pending["E"][7]))))

    res = simulate("ssp", engine="native", stop_time=10.0,
                   steps={"supervisor": supervisor_step, "trajectory": supervisor_step},
                   settings=[f"supervisor.bank_file={path}"], observer=observe)
    assert len(worst) > 100
    assert max(worst) < 1e-6
    assert res["supervisor.selected"][-1] == 7
    for i, p in enumerate(PARAMETER_ORDER):
        assert res[f"supervisor.{p}_hat"][-1] == TRUE[i]


def test_candidates_are_independent_of_the_rest_of_the_bank(tmp_path):
    """Vectorised update: a candidate's fictitious error does not depend on its neighbours."""
    res = simulate("ssp", engine="native", stop_time=1.0)
    big = Supervisor({"n_candidates": 50, "seed": 9})
    single = Supervisor({"bank_file": str(_write(tmp_path, big.bank[[13]]))})
    names = big.interface.input_names
    cols = [f"plant.{n}" if not n.endswith(("_des", "_des_dot", "_des_ddot")) else
            f"trajectory.{n}" for n in names]
    inputs = np.column_stack([res[c] for c in cols])
    for k in range(len(inputs)):
        for sup in (big, single):
            sup.set_inputs(slice(None), inputs[k])
        # drive both with the same force: the bank's own choice would differ
        big.outputs()
        single.outputs()
        np.testing.assert_allclose(big.pending["E"][13], single.pending["E"][0],
                                   rtol=1e-12, atol=1e-15)
        big.do_step(k * 1e-3, 1e-3)
        single.do_step(k * 1e-3, 1e-3)
        single.T_prev = big.T_prev.copy()


def _write(tmp_path, bank):
    path = tmp_path / "one.csv"
    write_bank(path, bank)
    return path


def test_cost_is_the_papers_ratio():
    sup = Supervisor({"n_candidates": 4, "seed": 2, "alpha": 1e-6, "rho": 2.0})
    u = np.zeros(24)
    u[:4] = [1, 1, 0.5, 0.1]
    sup.set_inputs(slice(None), u)
    sup.outputs()
    sup.do_step(0.0, 0.01)
    u[8:12] = [0.3, -0.1, 0.2, 0.0]
    sup.set_inputs(slice(None), u)
    sup.outputs()
    p = sup.pending
    np.testing.assert_allclose(p["J"], (p["Ie"] + 1e-6 * p["IT"]) / (p["Ir"] + 2.0))
    # trapezoid of |e|^2 over one interval (e(0) = 0)
    np.testing.assert_allclose(p["Ie"], 0.005 * np.sum(p["E"] ** 2, axis=1))
