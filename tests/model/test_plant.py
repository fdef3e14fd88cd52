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


def test_a_change_at_the_start_gives_the_changed_plant_from_the_first_output():
    """change_time = 0 (the start): the first acceleration is the changed plant's force-free
    one, -D_after |v0| v0 / M_after (closed form), and a later one at 0.5 s is not."""
    v0 = {"x_dot0": 2.0, "y_dot0": -1.5}
    after = {"M11_after": 300.0, "D11_after": 40.0, "M22_after": 150.0, "D22_after": 900.0}
    for change_time, M, D in ((0.0, (300.0, 150.0), (40.0, 900.0)),
                              (0.5, (NOMINAL["M11"], NOMINAL["M22"]),
                               (NOMINAL["D11"], NOMINAL["D22"]))):
        plant = Plant({**v0, **after, "change_time": change_time})
        out = dict(zip(plant.interface.output_names, plant.outputs(), strict=True))
        for d, m, dd, v in zip("xy", M, D, v0.values(), strict=True):
            assert out[f"{d}_ddot"] == pytest.approx(-dd * abs(v) * v / m, rel=1e-15), change_time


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


# ------------------------------------------------------------------ current and thruster limits


def _rhs(F, M, D, c):
    """``M v_dot = F - D |v - c| (v - c)``, ``p_dot = v``, per DOF (written out here)."""
    def f(t, x):
        v = x[4:]
        r = v - c
        return np.concatenate([v, (F - D * np.abs(r) * r) / M])
    return f


def _relative_velocity(t, r0, T, m, d):
    """Closed form of ``m r_dot = T - d |r| r`` from ``r0`` (no change of sign on the way):
    ``T = 0``: ``r0 / (1 + d |r0| t / m)``; else ``r_inf tanh(|r_inf| d t / m + atanh(r0 /
    r_inf))`` with the steady relative velocity ``r_inf = sign(T) sqrt(|T| / d)``."""
    if T == 0.0:
        return r0 / (1.0 + d * abs(r0) * t / m)
    r_inf = np.sign(T) * np.sqrt(abs(T) / d)
    return r_inf * np.tanh(abs(r_inf) * d * t / m + np.arctanh(r0 / r_inf))


def test_under_a_current_the_relative_velocity_follows_the_closed_form_to_its_steady_value():
    """With a constant current ``c`` and force ``T`` the damping acts on ``r = v - c``, which
    tends to ``sign(T) sqrt(|T| / D)`` (tanh; without force it decays as ``1 / t``: the vehicle
    drifts with the water); positions against solve_ivp."""
    c = np.array([0.5, -0.3, 0.2, 0.0])
    T = np.array([0.0, 400.18 * 4.0, -10.0 * 9.0, 1.8 * 0.25])
    plant = Plant({"x_dot0": 0.0, "y_dot0": 0.0})
    plant.set_inputs(slice(0, 4), T)
    plant.set_inputs(slice(8, 11), c[:3])
    x0 = np.concatenate([[1.0, 1.0, 0.5, 0.1], np.zeros(4)])
    ref = solve_ivp(_rhs(T, M, D, c), (0, 2.0), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    h = 0.01
    for k in range(3000):
        plant.do_step(k * h, h)
        t = (k + 1) * h
        if k + 1 in (1, 50, 200, 3000):
            r = [_relative_velocity(t, -c[i], T[i], M[i], D[i]) for i in range(4)]
            np.testing.assert_allclose(plant.outputs()[4:8] - c, r, rtol=0, atol=1e-9)
        if k + 1 == 200:
            np.testing.assert_allclose(plant.outputs()[:8], ref.y[:, -1], atol=1e-8, rtol=0)
    steady = c + np.sign(T) * np.sqrt(np.abs(T) / D)
    assert plant.outputs()[5] == pytest.approx(steady[1], abs=1e-9)  # y: time constant 0.14 s
    assert plant.outputs()[6] == pytest.approx(steady[2], abs=1e-5)  # z: 4 s
    assert abs(plant.outputs()[4] - 0.5) < 0.25  # no force: towards the current's 0.5 m/s


def test_thruster_limits_clip_the_applied_force_and_the_dynamics_follow_it():
    """The plant applies ``min(max(T, -T_max), T_max)`` (0: no limit), reports it as
    ``T*_applied``, and moves as solve_ivp with the clipped force."""
    limits = {"T_max_x": 50.0, "T_max_y": 0.0, "T_max_z": 20.0, "T_max_psi": 1.0}
    T = np.array([500.0, -800.0, -300.0, 0.5])
    applied = np.array([50.0, -800.0, -20.0, 0.5])
    plant = Plant(limits)
    plant.set_inputs(slice(0, 4), T)
    h = 0.01
    for k in range(150):
        plant.do_step(k * h, h)
        np.testing.assert_array_equal(plant.outputs()[12:16], applied)
    x0 = np.concatenate([[1.0, 1.0, 0.5, 0.1], np.zeros(4)])
    ref = solve_ivp(_rhs(applied, M, D, np.zeros(4)), (0, 1.5), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plant.outputs()[:8], ref.y[:, -1], atol=1e-8, rtol=0)
    free = Plant()  # the default: unlimited
    free.set_inputs(slice(0, 4), T)
    free.do_step(0.0, h)
    np.testing.assert_array_equal(free.outputs()[12:16], T)


def test_the_reference_rhs_takes_the_current_and_the_limits():
    x = np.array([0.0, 0.0, 0.0, 0.0, 1.0, -2.0, 0.5, 0.3])
    u = np.array([100.0, -5000.0, 10.0, 2.0, 1.0, 2.0, 3.0, 4.0, 0.4, 0.1, -0.2])
    params = {**NOMINAL, "T_max_y": 1000.0}
    force = np.array([101.0, -998.0, 13.0, 6.0])
    rel = x[4:] - np.array([0.4, 0.1, -0.2, 0.0])
    np.testing.assert_allclose(dynamics(0.0, x, u, params)[4:],
                               (force - D * np.abs(rel) * rel) / M, rtol=1e-14)


@pytest.mark.parametrize("name", ["T_max_x", "T_max_psi"])
def test_a_negative_thruster_limit_is_refused(name):
    with pytest.raises(ParameterError, match=name):
        Plant({name: -1.0})


def test_a_change_under_a_current_and_thruster_limits_matches_solve_ivp():
    """The step that contains ``change_time`` (integrated in two pieces) applies the saturated
    force and the relative velocity in both: against solve_ivp with the clipped force, the
    current and the switched parameters, restarted at the change; ``T*_applied`` is the clipped
    force throughout."""
    change_time = 0.0537
    c = np.array([0.4, -0.3, 0.2, 0.0])
    limits = {"T_max_x": 50.0, "T_max_y": 0.0, "T_max_z": 20.0, "T_max_psi": 1.0}
    T = np.array([500.0, -800.0, -300.0, 0.5])
    applied = np.array([50.0, -800.0, -20.0, 0.5])
    plant = Plant({**limits, "change_time": change_time,
                   **{f"{p}_after": v for p, v in AFTER.items()}})
    plant.set_inputs(slice(0, 4), T)
    plant.set_inputs(slice(8, 11), c[:3])
    h, n = 0.01, 20
    for k in range(n):
        plant.do_step(k * h, h)
        np.testing.assert_array_equal(plant.outputs()[12:16], applied)
    M_after, D_after = vector(AFTER, "M"), vector(AFTER, "D")
    x0 = np.concatenate([[1.0, 1.0, 0.5, 0.1], np.zeros(4)])
    mid = solve_ivp(_rhs(applied, M, D, c), (0, change_time), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    ref = solve_ivp(_rhs(applied, M_after, D_after, c), (change_time, n * h), mid,
                    method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    y = plant.outputs()
    np.testing.assert_allclose(y[:8], ref, atol=1e-8, rtol=0)
    np.testing.assert_allclose(y[8:12], _rhs(applied, M_after, D_after, c)(0.0, ref)[4:],
                               atol=1e-8)
