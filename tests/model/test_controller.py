"""The computed-torque loop with exact parameters has the error poles of s^2 + L1 s + L2."""

import control
import numpy as np
from scipy.integrate import solve_ivp

from auvcosim.model.controller import computed_torque, error_poles
from auvcosim.model.parameters import NOMINAL, vector
from auvcosim.model.plant import dynamics
from auvcosim.model.trajectory import circle

M, D = vector(NOMINAL, "M"), vector(NOMINAL, "D")
L1, L2 = 25.0, 625.0


def closed_loop(t, x):
    pos, vel, acc = circle(t)
    T = computed_torque(M, D, L1, L2, x[:4], x[4:], pos, vel, acc)
    return dynamics(t, x, np.concatenate([T, np.zeros(4)]), NOMINAL)


def test_poles_are_the_roots_of_the_error_polynomial():
    poles = np.sort_complex(error_poles(L1, L2))
    # closed form: -L1/2 +- j sqrt(L2 - L1^2/4)
    expected = np.sort_complex(np.array([-12.5 - 1j * np.sqrt(625 - 156.25),
                                         -12.5 + 1j * np.sqrt(625 - 156.25)]))
    np.testing.assert_allclose(poles, expected)


def test_exact_loop_error_follows_the_second_order_response():
    x0 = np.array([1.0, 1.0, 0.5, 0.1, 0, 0, 0, 0])
    t = np.linspace(0, 1.0, 101)
    sol = solve_ivp(closed_loop, (0, 1.0), x0, t_eval=t, method="DOP853", rtol=1e-11, atol=1e-11)
    pos, vel, _ = circle(t)
    e = pos - sol.y[:4]
    e_d = vel - sol.y[4:]
    # e_dd + L1 e_d + L2 e = 0, solved by python-control from the initial error
    sys = control.ss([[0, 1], [-L2, -L1]], [[0], [0]], np.eye(2), np.zeros((2, 1)))
    for i in range(4):
        resp = control.initial_response(sys, T=t, X0=[e[i, 0], e_d[i, 0]])
        np.testing.assert_allclose(e[i], resp.outputs[0], atol=1e-7)
    # and the linearised closed loop about the trajectory has those poles, four times each
    lin = control.linearize(control.nlsys(lambda t, x, u, p: closed_loop(t, x), states=8,
                                          inputs=0, outputs=8), sol.y[:, 50], [])
    err = np.linalg.eigvals(lin.A)
    expected = np.tile(error_poles(L1, L2), 4)
    np.testing.assert_allclose(np.sort(err.real), np.sort(expected.real), atol=1e-4)
    np.testing.assert_allclose(np.sort(err.imag), np.sort(expected.imag), atol=1e-4)
