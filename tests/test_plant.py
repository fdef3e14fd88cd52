"""The plant core against the equation and scipy's solve_ivp."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auvcosim.errors import StepError
from auvcosim.model.parameters import NOMINAL, ParameterError, vector
from auvcosim.model.plant import Plant, acceleration, dynamics, rk4_advance

M, D = vector(NOMINAL, "M"), vector(NOMINAL, "D")


def test_acceleration_satisfies_the_equation_of_motion():
    rng = np.random.default_rng(3)
    eta_d, force = rng.normal(size=4), rng.normal(size=4) * 100
    a = acceleration(eta_d, force, M, D)
    np.testing.assert_allclose(M * a + D * np.abs(eta_d) * eta_d, force, rtol=1e-13)


@pytest.mark.parametrize("h_int", [1e-3, 5e-4])
def test_plant_matches_solve_ivp_under_constant_force(h_int):
    force = np.array([500.0, -800.0, 300.0, 20.0])
    disturbance = np.array([50.0, 0.0, -10.0, 1.0])
    x0 = np.array([1.0, 1.0, 0.5, 0.1, 0.3, -0.2, 0.0, 0.05])
    params = {f"{d}0": v for d, v in zip(("x", "y", "z", "psi"), x0[:4], strict=True)}
    params |= {f"{d}_dot0": v for d, v in zip(("x", "y", "z", "psi"), x0[4:], strict=True)}
    plant = Plant({**params, "h_int": h_int})
    plant.set_inputs(slice(0, 4), force)
    plant.set_inputs(slice(4, 8), disturbance)
    h, n = 0.01, 200
    for k in range(n):
        plant.do_step(k * h, h)
    u = np.concatenate([force, disturbance])
    ref = solve_ivp(lambda t, x: dynamics(t, x, u, NOMINAL), (0, n * h), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12)
    y = plant.outputs()
    np.testing.assert_allclose(y[:8], ref.y[:, -1], atol=1e-8, rtol=0)
    # the acceleration output belongs to the end state and the held force
    np.testing.assert_allclose(y[8:12], dynamics(0, ref.y[:, -1], u, NOMINAL)[4:], atol=1e-8)
    np.testing.assert_array_equal(y[12:16], force)  # the control force held over the step


def test_rk4_does_not_mutate_its_arguments():
    eta, eta_d, force = np.ones(4), np.full(4, 0.5), np.full(4, 10.0)
    copies = [a.copy() for a in (eta, eta_d, force)]
    rk4_advance(eta, eta_d, force, M, D, 1e-3, 5)
    for a, c in zip((eta, eta_d, force), copies, strict=True):
        np.testing.assert_array_equal(a, c)


def test_outputs_do_not_depend_on_inputs_set_after_the_step():
    plant = Plant()
    before = plant.outputs().copy()
    plant.set_inputs(slice(0, 4), np.full(4, 1e4))
    np.testing.assert_array_equal(plant.outputs(), before)


def test_state_round_trip_and_reset():
    plant = Plant()
    plant.set_inputs(slice(0, 4), np.array([100.0, 0, 0, 0]))
    plant.do_step(0.0, 0.01)
    state = plant.get_state()
    plant.do_step(0.01, 0.01)
    after = plant.outputs().copy()
    plant.set_state(state)
    plant.do_step(0.01, 0.01)
    np.testing.assert_array_equal(plant.outputs(), after)
    plant.reset()
    np.testing.assert_array_equal(plant.outputs()[:4], [1.0, 1.0, 0.5, 0.1])


@pytest.mark.parametrize(("name", "value"), [("M11", 0.0), ("D22", -1.0), ("M44", float("nan")),
                                             ("h_int", 0.0), ("x0", float("inf"))])
def test_bad_parameters_name_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        Plant({name: value})


def test_unknown_parameter_is_refused():
    with pytest.raises(ParameterError, match="M55"):
        Plant({"M55": 1.0})


def test_bad_steps_are_refused():
    plant = Plant()
    with pytest.raises(StepError, match="must be > 0"):
        plant.do_step(0.0, 0.0)
    plant.set_inputs(0, float("nan"))
    with pytest.raises(StepError, match="Tx"):
        plant.do_step(0.0, 1e-3)


def test_a_step_to_a_non_finite_acceleration_is_refused_and_keeps_the_state():
    plant = Plant({"x_dot0": 1e153})
    before = plant.get_state()
    with pytest.raises(StepError, match="non-finite"):
        plant.do_step(0.0, 1e-3)
    np.testing.assert_array_equal(plant.eta_d, before["eta_d"])


#: A changed plant (+30 % mass in x, y, z, other damping in psi) for the change tests.
AFTER = {p: NOMINAL[p] * (1.3 if p in ("M11", "M22", "M33") else 1.0) for p in NOMINAL}
AFTER["D44"] = 2.5


@pytest.mark.parametrize("change_time", [0.05, 0.0537])  # at a communication point; inside one
def test_parameter_change_matches_solve_ivp_with_the_switched_parameters(change_time):
    """Before ``change_time`` the plant is ``M, D``; from it on ``M_after, D_after``: the
    reference integrates the two pieces with scipy (DOP853) and restarts at the change."""
    force = np.array([500.0, -800.0, 300.0, 20.0])
    x0 = np.array([1.0, 1.0, 0.5, 0.1, 0.3, -0.2, 0.0, 0.05])
    params = {f"{d}0": v for d, v in zip(("x", "y", "z", "psi"), x0[:4], strict=True)}
    params |= {f"{d}_dot0": v for d, v in zip(("x", "y", "z", "psi"), x0[4:], strict=True)}
    params |= {f"{p}_after": v for p, v in AFTER.items()} | {"change_time": change_time}
    plant = Plant(params)
    plant.set_inputs(slice(0, 4), force)
    h, n = 0.01, 20
    for k in range(n):
        plant.do_step(k * h, h)
    u = np.concatenate([force, np.zeros(4)])
    mid = solve_ivp(lambda t, x: dynamics(t, x, u, NOMINAL), (0, change_time), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    ref = solve_ivp(lambda t, x: dynamics(t, x, u, AFTER), (change_time, n * h), mid,
                    method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    y = plant.outputs()
    np.testing.assert_allclose(y[:8], ref, atol=1e-8, rtol=0)
    np.testing.assert_allclose(y[8:12], dynamics(0, ref, u, AFTER)[4:], atol=1e-8)
    # the unchanged plant ends elsewhere: the change is seen
    unchanged = Plant({**params, "change_time": -1.0})
    unchanged.set_inputs(slice(0, 4), force)
    for k in range(n):
        unchanged.do_step(k * h, h)
    assert np.max(np.abs(unchanged.outputs()[:8] - ref)) > 1e-4


def test_negative_change_time_means_never():
    params = {f"{p}_after": v for p, v in AFTER.items()}
    plants = [Plant({**params, "change_time": -1.0}), Plant()]
    for plant in plants:
        plant.set_inputs(slice(0, 4), np.array([500.0, -800.0, 300.0, 20.0]))
        for k in range(50):
            plant.do_step(k * 1e-3, 1e-3)
    np.testing.assert_array_equal(plants[0].outputs(), plants[1].outputs())


@pytest.mark.parametrize(("name", "value"), [("M22_after", 0.0), ("D11_after", -1.0),
                                             ("change_time", float("nan"))])
def test_bad_change_parameters_name_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        Plant({name: value})
