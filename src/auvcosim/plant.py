"""The 4-DOF AUV of the paper's eq. 4, 35 and 36, integrated with fixed-step RK4.

``M eta_dd + D |eta_d| eta_d = T + T_E`` with diagonal ``M`` and ``D``: four decoupled
second-order equations. The state is ``x = [eta, eta_d]`` (8,).
"""

from __future__ import annotations

import math

import numpy as np

from .core import Core, StepError
from .parameters import PARAMETER_ORDER, check_finite, check_positive, vector
from .variables import DOF, PLANT

__all__ = ["acceleration", "dynamics", "rk4_advance", "Plant"]


def acceleration(eta_d: np.ndarray, force: np.ndarray, M: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``eta_dd = M^-1 (T + T_E - D |eta_d| eta_d)``; ``force`` is ``T + T_E``."""
    return (force - D * np.abs(eta_d) * eta_d) / M


def dynamics(t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
    """Right-hand side ``f(t, x, u, params)`` (python-control's ``nlsys`` convention).

    ``x = [eta, eta_d]`` (8,), ``u = [T, T_E]`` (8,), ``params`` has M11..D44.
    """
    M, D = vector(params, "M"), vector(params, "D")
    eta_d = np.asarray(x[4:], dtype=float)
    return np.concatenate([eta_d, acceleration(eta_d, np.asarray(u[:4]) + u[4:], M, D)])


def rk4_advance(eta, eta_d, force, M, D, h, n):
    """``n`` classical RK4 steps of size ``h`` with ``force`` held; returns new (eta, eta_d).

    The four DOFs are decoupled (diagonal M and D), so each is integrated on its own, on Python
    floats (faster than numpy for 4-vectors). The position derivative is the velocity, so each
    stage evaluates only the acceleration ``a(v) = (T - D |v| v) / M``. Inputs are not modified.
    """
    h2, h6 = 0.5 * h, h / 6.0
    pos, vel = [], []
    for p, v, f, m, d in zip(np.asarray(eta, dtype=float).tolist(),
                             np.asarray(eta_d, dtype=float).tolist(),
                             np.asarray(force, dtype=float).tolist(),
                             np.asarray(M).tolist(), np.asarray(D).tolist(), strict=True):
        fm, dm = f / m, d / m
        for _ in range(n):
            a1 = fm - dm * abs(v) * v
            v2 = v + h2 * a1
            a2 = fm - dm * abs(v2) * v2
            v3 = v + h2 * a2
            a3 = fm - dm * abs(v3) * v3
            v4 = v + h * a3
            a4 = fm - dm * abs(v4) * v4
            p = p + h6 * (v + 2.0 * (v2 + v3) + v4)
            v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
        pos.append(p)
        vel.append(v)
    return np.array(pos), np.array(vel)


class Plant(Core):
    """The AUV plant core: inputs ``T, T_E``; outputs ``eta, eta_d, eta_dd``.

    ``eta_dd`` is the acceleration at the end of the last step, computed with the input held over
    that step (so there is no direct feedthrough); at the start it is the force-free value.
    """

    interface = PLANT
    _state_fields = ("eta", "eta_d", "eta_dd")

    def _configure(self, p: dict) -> None:
        for name in PARAMETER_ORDER:
            check_positive(name, p[name])
        self.M = vector(p, "M")
        self.D = vector(p, "D")
        self.h_int = check_positive("h_int", p["h_int"])
        self.eta0 = np.array([check_finite(f"{d}0", p[f"{d}0"]) for d in DOF])
        self.eta_d0 = np.array([check_finite(f"{d}_dot0", p[f"{d}_dot0"]) for d in DOF])

    def _reset_state(self) -> None:
        self.eta = self.eta0.copy()
        self.eta_d = self.eta_d0.copy()
        self.eta_dd = acceleration(self.eta_d, np.zeros(4), self.M, self.D)

    def _evaluate(self) -> np.ndarray:
        return np.concatenate([self.eta, self.eta_d, self.eta_dd])

    def substeps(self, h: float) -> int:
        """Number of equal RK4 steps that a communication step ``h`` is split into."""
        return max(1, math.ceil(h / self.h_int - 1e-9))

    def _step(self, t: float, h: float) -> None:
        force = self.u[:4] + self.u[4:]
        n = self.substeps(h)
        eta, eta_d = rk4_advance(self.eta, self.eta_d, force, self.M, self.D, h / n, n)
        eta_dd = acceleration(eta_d, force, self.M, self.D)
        if not (np.isfinite(eta).all() and np.isfinite(eta_d).all() and np.isfinite(eta_dd).all()):
            raise StepError(f"AuvPlant: state became non-finite in the step from t = {t}")
        self.eta, self.eta_d, self.eta_dd = eta, eta_d, eta_dd
