"""The 4-DOF AUV of the paper's eq. 4, 35 and 36, integrated with fixed-step RK4.

``M eta_dd + D |eta_d| eta_d = T + T_E`` with diagonal ``M`` and ``D``: four decoupled
second-order equations. The state is ``x = [eta, eta_d]`` (8,).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .core import Core, StepError, all_finite
from .errors import ParameterError
from .parameters import PARAMETER_ORDER, check_finite, check_positive, vector
from .variables import DOF, PLANT

__all__ = ["acceleration", "dynamics", "rk4_advance", "Plant", "MAX_SUBSTEPS", "substeps"]

#: Most RK4 steps one communication step may be split into (``ceil(h / h_int)``): a bound on
#: the work of one ``doStep`` (about 0.5 s of Python), so a tiny ``h_int`` is refused instead
#: of running for ever.
MAX_SUBSTEPS = 100_000


def substeps(h: float, h_int: float) -> int:
    """``ceil(h / h_int)`` equal RK4 steps for a communication step ``h`` (at least 1).

    Raises :class:`~auvcosim.model.errors.ParameterError` naming ``h_int`` when that is more
    than :data:`MAX_SUBSTEPS`.
    """
    ratio = h / h_int
    if not ratio <= MAX_SUBSTEPS + 1e-9:
        raise ParameterError(f"parameter h_int = {h_int:g} s splits a {h:g} s step into "
                             f"{ratio:.3g} RK4 steps, more than the limit of {MAX_SUBSTEPS}; "
                             f"use h_int >= {h / MAX_SUBSTEPS:g} s")
    return max(1, math.ceil(ratio - 1e-9))


def acceleration(eta_d: np.ndarray, force: np.ndarray, M: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``eta_dd = M^-1 (T + T_E - D |eta_d| eta_d)``; ``force`` is ``T + T_E``."""
    a: np.ndarray = (force - D * np.abs(eta_d) * eta_d) / M
    return a


def dynamics(t: float, x: np.ndarray, u: np.ndarray, params: Mapping[str, float]
             ) -> np.ndarray:
    """Right-hand side ``f(t, x, u, params)`` (python-control's ``nlsys`` convention).

    ``x = [eta, eta_d]`` (8,), ``u = [T, T_E]`` (8,), ``params`` has M11..D44.
    """
    M, D = vector(params, "M"), vector(params, "D")
    eta_d = np.asarray(x[4:], dtype=float)
    return np.concatenate([eta_d, acceleration(eta_d, np.asarray(u[:4]) + u[4:], M, D)])


def rk4_advance(eta: ArrayLike, eta_d: ArrayLike, force: ArrayLike, M: ArrayLike, D: ArrayLike,
                h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` classical RK4 steps of size ``h`` with ``force`` held; returns new (eta, eta_d).

    The four DOFs are decoupled (diagonal M and D), so each is integrated on its own, on Python
    floats (faster than numpy for 4-vectors): see :func:`_rk4_dof`. Inputs are not modified.
    """
    pos, vel = [], []
    for p, v, f, m, d in zip(np.asarray(eta, dtype=float).tolist(),
                             np.asarray(eta_d, dtype=float).tolist(),
                             np.asarray(force, dtype=float).tolist(),
                             np.asarray(M).tolist(), np.asarray(D).tolist(), strict=True):
        p, v = _rk4_dof(p, v, f / m, d / m, h, n)
        pos.append(p)
        vel.append(v)
    return np.array(pos), np.array(vel)


def _rk4_dof(p: float, v: float, fm: float, dm: float, h: float, n: int) -> tuple[float, float]:
    """``n`` RK4 steps of one DOF, ``p_dot = v``, ``v_dot = a(v) = T/M - (D/M) |v| v``.

    The position derivative is the velocity, so each stage evaluates only the acceleration.
    """
    h2, h6 = 0.5 * h, h / 6.0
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
    return p, v


class Plant(Core):
    """The AUV plant core: inputs ``T, T_E``; outputs ``eta, eta_d, eta_dd, T_applied``.

    ``eta_dd`` is the acceleration at the end of the last step, computed with the input held over
    that step (so there is no direct feedthrough); at the start it is the force-free value.
    ``T_applied`` is the control force held over the last step (zero at the start): with
    ``eta_dd`` it is the measured input/output pair ``{T, Upsilon}`` the supervisor needs.
    """

    interface = PLANT
    _state_fields = ("eta", "eta_d", "eta_dd", "T_applied")

    def _configure(self, p: dict[str, Any]) -> None:
        for name in PARAMETER_ORDER:
            check_positive(name, p[name])
        self.M = vector(p, "M")
        self.D = vector(p, "D")
        self.h_int = check_positive("h_int", p["h_int"])
        self.eta0 = np.array([check_finite(f"{d}0", p[f"{d}0"]) for d in DOF])
        self.eta_d0 = np.array([check_finite(f"{d}_dot0", p[f"{d}_dot0"]) for d in DOF])
        self._MD = list(zip(self.M.tolist(), self.D.tolist(), strict=True))
        self._substeps: dict[float, int] = {}

    def _reset_state(self) -> None:
        self.eta = self.eta0.copy()
        self.eta_d = self.eta_d0.copy()
        self.eta_dd = acceleration(self.eta_d, np.zeros(4), self.M, self.D)
        self.T_applied = np.zeros(4)

    def _evaluate(self) -> np.ndarray:
        return np.concatenate([self.eta, self.eta_d, self.eta_dd, self.T_applied])

    def substeps(self, h: float) -> int:
        """Number of equal RK4 steps that a communication step ``h`` is split into
        (:func:`substeps`; a step that needs more than :data:`MAX_SUBSTEPS` is refused with a
        :class:`StepError`)."""
        try:
            return substeps(h, self.h_int)
        except ParameterError as exc:
            raise StepError(f"AuvPlant: {exc}") from None

    def _step(self, t: float, h: float) -> np.ndarray:
        n = self._substeps.get(h)
        if n is None:
            if len(self._substeps) >= 16:  # a variable-step master: keep the cache bounded
                self._substeps.clear()
            n = self._substeps[h] = self.substeps(h)
        u = self.u.tolist()
        pos, vel, acc = [], [], []
        # per DOF: RK4 with the force T + T_E held, then the acceleration at the end of the step
        # (acceleration() on floats: the same operations in the same order)
        for p, v, tau, te, (m, d) in zip(self.eta.tolist(), self.eta_d.tolist(), u[:4], u[4:],
                                         self._MD, strict=True):
            f = tau + te
            p, v = _rk4_dof(p, v, f / m, d / m, h / n, n)
            pos.append(p)
            vel.append(v)
            acc.append((f - d * abs(v) * v) / m)
        # the outputs at t + h: eta, eta_d, eta_dd and the control force held over the step
        y = np.array(pos + vel + acc + u[:4])
        if not all_finite(y):
            raise StepError(f"AuvPlant: state became non-finite in the step from t = {t}")
        y.flags.writeable = False  # the state is a view of it
        self.eta, self.eta_d, self.eta_dd, self.T_applied = y[0:4], y[4:8], y[8:12], y[12:16]
        return y
