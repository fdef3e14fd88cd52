"""The classical baseline: adaptive computed torque of Slotine and Li, per DOF (the
``AdaptiveController`` FMU).

The paper compares its unfalsified controller with "the classical adaptive control design" of
Sahu and Subudhi (2014, its ref. [31]); this is the standard law of that family, J.-J. E.
Slotine and W. Li, "On the adaptive control of robot manipulators", *Int. J. Robotics Research*
6(3), 1987 (and *Applied Nonlinear Control*, 1991, section 9.2), applied to each of the plant's
four decoupled DOFs ``m eta_dd + d |nu| nu = T`` with ``nu = eta_d - v_c`` (v_c the current
known to the controller, 0 for yaw and when unknown). Per DOF, in Slotine and Li's signs,

    e = eta - eta_des  (note: the supervisor's computed torque uses eta_des - eta),
    s = e_d + Lambda e,                           the sliding variable,
    v_r = eta_des_d - Lambda e,  a_r = eta_des_dd - Lambda e_d   (so s = eta_d - v_r),
    Y = [a_r, |nu| nu],  theta = [m, d],          the regressor of the paper's eq. 36,
    T = Y theta_hat - Kd s,
    theta_hat_d = -Gamma Y^T s,  projected onto the box [theta_min, theta_max].

Why these signs: with ``eta_dd - a_r = s_d`` the plant gives ``m s_d = T - d |nu| nu - m a_r =
Y (theta_hat - theta) - Kd s``. For ``V = m s^2 / 2 + theta_tilde^T Gamma^-1 theta_tilde / 2``
(``theta_tilde = theta_hat - theta``), ``V_d = -Kd s^2 + theta_tilde^T (Y^T s + Gamma^-1
theta_hat_d) = -Kd s^2 <= 0``: s -> 0 (Barbalat), hence e -> 0, with bounded estimates. The
projection (componentwise clipping, the Euclidean projection onto a box for a diagonal Gamma)
keeps the estimates in the bounds and only adds a non-positive term to ``V_d`` while the true
parameters are inside (Ioannou and Sun, *Robust Adaptive Control*, 1996, section 4.4). With the
true parameters and ``Gamma = 0`` the loop is exactly ``m s_d = -Kd s``: ``s(t) = s(0)
exp(-Kd t / m)``, and ``e`` follows ``e_d + Lambda e = s`` (the closed form of the tests).

Discretisation (sampled data, step h): the outputs at ``t_k`` use the inputs of ``t_k`` and the
committed ``theta_hat_k`` (the estimates are outputs of the state: no feedthrough to them); the
commit is forward Euler, then the projection:
``theta_hat_{k+1} = clip(theta_hat_k - h Gamma Y_k^T s_k, theta_min, theta_max)``.

Gains (the defaults; Sahu and Subudhi's are not in the paper): ``Lambda = 25 /s`` and
``Kd = 25 /s x`` the middle of each mass's bounds, so that with the true masses (within 10 % of
the middle) the ideal loop has its two poles near -25 /s: critically damped at the paper's
natural frequency ``sqrt(L2) = 25 rad/s`` (its ``s^2 + 25 s + 625``, damping 0.5). The
adaptation gains ``Gamma = 100`` (each, in the parameter's unit per unit of ``Y s`` and second)
were chosen by measurement on the paper's scenario: of the grid 0, 1, 10, ..., 1e4 the value
with the smallest steady tracking error (README). The initial estimates are the middle of the
bounds (Tables 1 and 2). The reference moves in x and y only, so the z and yaw estimates are
not excited after the initial transient and need not converge (tracking does not need them to).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .core import Core
from .parameters import PARAMETER_ORDER
from .variables import ADAPTIVE_CONTROLLER, DOF

__all__ = ["AdaptiveController"]


class AdaptiveController(Core):
    """Adaptive computed-torque core. Inputs: measured ``eta, eta_d``, the reference with two
    derivatives, the known current; outputs: ``T``, the estimates (``PARAMETER_ORDER``) and the
    sliding variables ``s``. ``T`` and ``s`` depend directly on the inputs."""

    interface = ADAPTIVE_CONTROLLER
    _state_fields = ("theta",)

    def _configure(self, p: dict[str, Any]) -> None:
        self.lam = p["Lambda"]
        self.Kd = [p[f"Kd_{d}"] for d in DOF]
        self.Gamma = [p[f"Gamma_{q}"] for q in PARAMETER_ORDER]
        self.lo = [p[f"{q}_min"] for q in PARAMETER_ORDER]
        self.hi = [p[f"{q}_max"] for q in PARAMETER_ORDER]
        self.theta0 = tuple(p[f"{q}_hat0"] for q in PARAMETER_ORDER)

    def _reset_state(self) -> None:
        #: the committed estimates, ``PARAMETER_ORDER`` (M11, D11, M22, ...)
        self.theta: tuple[float, ...] = self.theta0

    def _law(self) -> tuple[list[float], list[float], list[tuple[float, float]]]:
        """``(T, s, Y)`` per DOF from the current inputs and the committed estimates."""
        v = self.u.tolist()
        lam, th = self.lam, self.theta
        T, S, Y = [], [], []
        for i, (pos, vel, p_des, v_des, a_des) in enumerate(zip(
                v[0:4], v[4:8], v[8:12], v[12:16], v[16:20], strict=True)):
            e, e_d = pos - p_des, vel - v_des
            s = e_d + lam * e
            a_r = a_des - lam * e_d
            nu = vel - (v[20 + i] if i < 3 else 0.0)  # velocity relative to the known current
            y = (a_r, abs(nu) * nu)
            T.append(th[2 * i] * y[0] + th[2 * i + 1] * y[1] - self.Kd[i] * s)
            S.append(s)
            Y.append(y)
        return T, S, Y

    def _evaluate(self) -> np.ndarray:
        T, S, _ = self._law()
        return np.array(T + list(self.theta) + S)

    def _step(self, t: float, h: float) -> None:
        _, S, Y = self._law()
        theta = []
        for j, (q, g, lo, hi) in enumerate(zip(self.theta, self.Gamma, self.lo, self.hi,
                                               strict=True)):
            i, k = divmod(j, 2)  # DOF, and 0: mass, 1: damping
            theta.append(min(max(q - h * g * Y[i][k] * S[i], lo), hi))
        self.theta = tuple(theta)
