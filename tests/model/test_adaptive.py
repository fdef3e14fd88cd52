"""The Slotine-Li baseline against its closed forms and its Lyapunov function.

With the true parameters and no adaptation the closed loop is ``M s_dot = -Kd s`` exactly, so
``s(t) = s(0) exp(-Kd t / M)`` and ``e`` (with ``e_d + Lambda e = s``) has the closed form
``e(t) = e0 exp(-Lambda t) + s0 (exp(-k t) - exp(-Lambda t)) / (Lambda - k)``, ``k = Kd / M``.
With adaptation ``V = M s^2 / 2 + sum theta_tilde^2 / (2 Gamma)`` does not increase.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auvcosim.model.adaptive import AdaptiveController
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER, ParameterError
from auvcosim.model.trajectory import circle
from auvcosim.model.variables import DOF
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
H = 1e-4  # a fine sampled-data loop, close to continuous time
TRUE = [f"controller.{p}_hat0={NOMINAL[p]}" for p in PARAMETER_ORDER]
ETA0, LAM = np.array([1.0, 1.0, 0.5, 0.1]), 25.0


def _baseline(settings, stop, h=H):
    steps = {"plant": h, "controller": h, "trajectory": h}
    return simulate(REPO / "ssp", RunOptions(engine="native", variant="nominal_baseline",
                                             stop_time=stop, base_step=h, steps=steps,
                                             settings=[f"plant.h_int={h}", *settings]))


def test_on_the_true_parameters_without_adaptation_s_decays_as_exp_minus_kd_over_m():
    """The sampled-data loop (force held over each step h) converges to the closed form at
    first order in h: halving h halves the error, which is below 1 % of s(0) at h = 0.1 ms."""
    gains = {"x": 1500.0, "y": 2000.0, "z": 1000.0, "psi": 400.0}
    settings = TRUE + [f"controller.Gamma_{p}=0" for p in PARAMETER_ORDER] \
        + [f"controller.Kd_{d}={k}" for d, k in gains.items()]
    runs = {h: _baseline(settings, 0.4, h) for h in (2 * H, H)}
    pos, vel, _ = circle(0.0)
    e0, s0 = ETA0 - pos, (0.0 - vel) + LAM * (ETA0 - pos)
    M = np.array([NOMINAL[f"M{i}{i}"] for i in range(1, 5)])
    for i, d in enumerate(DOF):
        k = gains[d] / M[i]
        scale = abs(s0[i])
        err = {}
        for h, res in runs.items():
            t = res["time"]
            s_closed = s0[i] * np.exp(-k * t)
            e_closed = e0[i] * np.exp(-LAM * t) + s0[i] * (np.exp(-k * t) - np.exp(-LAM * t)) \
                / (LAM - k)
            e = res[f"plant.{d}"] - res[f"trajectory.{d}_des"]
            err[h] = (np.max(np.abs(res[f"controller.s_{d}"] - s_closed)) / scale,
                      np.max(np.abs(e - e_closed)) / (scale / LAM))
        assert err[H][0] < 1e-2 and err[H][1] < 1e-2, (d, err)
        assert err[H][0] < 0.6 * err[2 * H][0], (d, err)  # first order in h
        # the decay rate is Kd / M: a gain 2 % off would be seen
        res = runs[H]
        t, s = res["time"], res[f"controller.s_{d}"]
        late = (t > 0.02) & (t < 0.25)
        rate = -np.polyfit(t[late], np.log(np.abs(s[late])), 1)[0]
        assert rate == pytest.approx(k, rel=0.01), d


def test_the_lyapunov_function_does_not_increase_with_adaptation():
    """From the corners of the bounds, with the default gains: V(t) is non-increasing (to the
    discretisation's O(h) per step) and falls by orders of magnitude."""
    start = {p: BOUNDS[p][i % 2] for i, p in enumerate(PARAMETER_ORDER)}
    res = _baseline([f"controller.{p}_hat0={v}" for p, v in start.items()], stop=2.0)
    gamma = 100.0
    V = np.zeros(len(res.data))
    for i, d in enumerate(DOF):
        m = NOMINAL[f"M{i + 1}{i + 1}"]
        V += 0.5 * m * res[f"controller.s_{d}"] ** 2
    for p in PARAMETER_ORDER:
        V += 0.5 * (res[f"controller.{p}_hat"] - NOMINAL[p]) ** 2 / gamma
    rises = np.diff(V)
    assert rises.max() < 1e-3 * V[0]
    assert V[-1] < 1e-3 * V[0]


def test_the_estimates_converge_where_the_reference_excites_them_and_stay_in_bounds():
    """On the circle x and y are excited (persistently: sin and cos), z and yaw are not after
    the transient: from the wrong corner of the bounds the x and y estimates converge to the
    plant's; every estimate stays in its bounds (the projection)."""
    start = {"M11": 90.0, "D11": 20.0, "M22": 120.0, "D22": 390.0}
    res = simulate(REPO / "ssp", RunOptions(
        engine="native", variant="nominal_baseline", stop_time=20.0,
        settings=[f"controller.{p}_hat0={v}" for p, v in start.items()]))
    for p in start:
        error = np.abs(res[f"controller.{p}_hat"] - NOMINAL[p])
        assert error[-1] < 0.1 * error[0], p
    for p in PARAMETER_ORDER:
        lo, hi = BOUNDS[p]
        assert np.all((res[f"controller.{p}_hat"] >= lo) & (res[f"controller.{p}_hat"] <= hi))
    assert np.abs(res["plant.x"][-1000:] - res["trajectory.x_des"][-1000:]).max() < 1e-3


def test_the_projection_clips_a_step_that_would_leave_the_bounds():
    core = AdaptiveController({"Gamma_M11": 1e9, "M11_hat0": 109.0})
    u = np.zeros(23)
    u[0], u[8], u[16] = -1.0, 0.0, 5.0  # e_x = -1, a_r = 5: theta_dot = -Gamma a_r s > 0
    core.set_inputs(slice(None), u)
    core.do_step(0.0, 1e-3)
    assert core.theta[0] == BOUNDS["M11"][1]


def test_the_force_is_the_law_written_out():
    rng = np.random.default_rng(2)
    core = AdaptiveController({"Lambda": 7.0, "Kd_y": 300.0})
    u = rng.normal(size=23)
    core.set_inputs(slice(None), u)
    y = core.outputs()
    th = core.theta
    for i, d in enumerate(DOF):
        e, e_d = u[i] - u[8 + i], u[4 + i] - u[12 + i]
        s = e_d + 7.0 * e
        nu = u[4 + i] - (u[20 + i] if i < 3 else 0.0)
        kd = 300.0 if d == "y" else core.Kd[i]
        T = th[2 * i] * (u[16 + i] - 7.0 * e_d) + th[2 * i + 1] * abs(nu) * nu - kd * s
        assert y[i] == pytest.approx(T, rel=1e-12)
        assert y[12 + i] == pytest.approx(s, rel=1e-12)
    mid = [0.5 * (BOUNDS[p][0] + BOUNDS[p][1]) for p in PARAMETER_ORDER]
    np.testing.assert_array_equal(y[4:12], mid)


@pytest.mark.parametrize(("name", "value"), [("Lambda", 0.0), ("Kd_psi", -1.0),
                                             ("Gamma_D22", -1.0), ("M11_hat0", 200.0),
                                             ("D44_min", 5.0)])
def test_bad_parameters_name_themselves(name, value):
    with pytest.raises(ParameterError, match=name):
        AdaptiveController({name: value})


def test_lambda_and_kd_give_the_paper_s_natural_frequency():
    """The defaults: Lambda = 25 /s and Kd / M = 25 /s at the middle of the mass bounds."""
    core = AdaptiveController()
    assert core.lam == 25.0
    for i in range(4):
        lo, hi = BOUNDS[f"M{i + 1}{i + 1}"]
        assert core.Kd[i] / (0.5 * (lo + hi)) == pytest.approx(25.0, rel=1e-12)
    assert math.sqrt(625.0) == core.lam
