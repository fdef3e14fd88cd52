"""The 4-DOF AUV of the paper's eq. 4, 35 and 36, integrated with fixed-step RK4.

``M eta_dd + D |eta_d - v_c| (eta_d - v_c) = sat(T) + T_E`` with diagonal ``M`` and ``D``: four
decoupled second-order equations. The state is ``x = [eta, eta_d]`` (8,).

Three additions to the paper's model, all inactive at their defaults (the paper's scenario is
unchanged bit for bit):

* **Water current** ``v_c = [vc_x, vc_y, vc_z, 0]`` (inputs, m/s, default 0; yaw has none): the
  damping acts on the velocity relative to the water, ``eta_d - v_c`` (Fossen 2011, *Handbook
  of Marine Craft Hydrodynamics and Motion Control*, section 10.3: an irrotational current
  enters the hydrodynamic terms through the relative velocity). The added-mass force of a
  current that changes in time is left out, as in the paper's model.
* **Thruster limits** ``T_max_x .. T_max_psi`` (parameters, 0 = unlimited): the plant applies
  ``sat(T)_i = min(max(T_i, -T_max_i), T_max_i)``, holds it over the step and reports it as
  ``T*_applied``; paired with the acceleration at the step's end that is the measured
  input/output pair of a saturated plant, so the supervisor's fictitious references stay
  exact under saturation.
* **A changing plant** (a payload dropped or taken on): with ``change_time = t_c >= 0`` the
  parameters are ``M11..D44`` before ``t_c`` and ``M11_after..D44_after`` from ``t_c`` on. A
  communication step that contains ``t_c`` is integrated in two pieces, ``[t, t_c]`` with the
  old and ``[t_c, t + h]`` with the new parameters (each split into ``ceil(length / h_int)``
  equal RK4 steps, the saturated force and the current held), so the change is exact in time;
  a ``t_c`` within ``1e-9 h`` of a communication point counts as that point. The acceleration
  output is the new plant's from ``t_c`` on. A negative ``change_time`` (the default,
  ``variables.NEVER``) means never.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .core import Core, StepError, all_finite
from .errors import ParameterError
from .parameters import PARAMETER_ORDER, vector
from .variables import DOF, PLANT

__all__ = ["acceleration", "saturate", "dynamics", "rk4_advance", "Plant", "MAX_SUBSTEPS",
           "substeps"]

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


def acceleration(eta_d: np.ndarray, force: np.ndarray, M: np.ndarray, D: np.ndarray,
                 v_c: ArrayLike = 0.0) -> np.ndarray:
    """``eta_dd = M^-1 (T + T_E - D |eta_d - v_c| (eta_d - v_c))``; ``force`` is ``T + T_E``
    (``T`` saturated), ``v_c`` the current (4,) with 0 for yaw, or 0."""
    rel = eta_d - np.asarray(v_c, dtype=float)
    a: np.ndarray = (force - D * np.abs(rel) * rel) / M
    return a


def saturate(T: ArrayLike, T_max: ArrayLike) -> np.ndarray:
    """``min(max(T_i, -T_max_i), T_max_i)`` where ``T_max_i > 0``; ``T_i`` where it is 0."""
    T, T_max = np.asarray(T, dtype=float), np.asarray(T_max, dtype=float)
    return np.where(T_max > 0.0, np.clip(T, -T_max, T_max), T)


def dynamics(t: float, x: np.ndarray, u: np.ndarray, params: Mapping[str, float]
             ) -> np.ndarray:
    """Right-hand side ``f(t, x, u, params)`` (python-control's ``nlsys`` convention).

    ``x = [eta, eta_d]`` (8,), ``u = [T, T_E]`` (8,) or ``[T, T_E, vc_x, vc_y, vc_z]`` (11,),
    ``params`` has M11..D44 and optionally the thruster limits ``T_max_x .. T_max_psi``.
    """
    M, D = vector(params, "M"), vector(params, "D")
    T_max = [float(params.get(f"T_max_{d}", 0.0)) for d in DOF]
    eta_d = np.asarray(x[4:], dtype=float)
    u = np.asarray(u, dtype=float)
    v_c = np.append(u[8:11], 0.0) if len(u) > 8 else 0.0
    force = saturate(u[:4], T_max) + u[4:8]
    return np.concatenate([eta_d, acceleration(eta_d, force, M, D, v_c)])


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


def _rk4_dof(p: float, v: float, fm: float, dm: float, h: float, n: int, c: float = 0.0
             ) -> tuple[float, float]:
    """``n`` RK4 steps of one DOF, ``p_dot = v``, ``v_dot = a(v) = T/M - (D/M) |v - c| (v - c)``
    with the current ``c`` (``v - 0.0`` is ``v`` exactly: no current, the paper's operations).

    The position derivative is the velocity, so each stage evaluates only the acceleration.
    """
    h2, h6 = 0.5 * h, h / 6.0
    for _ in range(n):
        r1 = v - c
        a1 = fm - dm * abs(r1) * r1
        v2 = v + h2 * a1
        r2 = v2 - c
        a2 = fm - dm * abs(r2) * r2
        v3 = v + h2 * a2
        r3 = v3 - c
        a3 = fm - dm * abs(r3) * r3
        v4 = v + h * a3
        r4 = v4 - c
        a4 = fm - dm * abs(r4) * r4
        p = p + h6 * (v + 2.0 * (v2 + v3) + v4)
        v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    return p, v


class Plant(Core):
    """The AUV plant core: inputs ``T, T_E, v_c``; outputs ``eta, eta_d, eta_dd, T_applied``.

    ``eta_dd`` is the acceleration at the end of the last step, computed with the input held over
    that step (so there is no direct feedthrough); at the start it is the force-free value.
    ``T_applied`` is the control force held over the last step, saturated at the thruster
    limits (zero at the start): with ``eta_dd`` it is the measured input/output pair
    ``{T, Upsilon}`` the supervisor needs.
    """

    interface = PLANT
    _state_fields = ("eta", "eta_d", "eta_dd", "T_applied")

    def _configure(self, p: dict[str, Any]) -> None:
        self.M = vector(p, "M")
        self.D = vector(p, "D")
        self.h_int = p["h_int"]
        self.eta0 = np.array([p[f"{d}0"] for d in DOF])
        self.eta_d0 = np.array([p[f"{d}_dot0"] for d in DOF])
        self.T_max = [p[f"T_max_{d}"] for d in DOF]
        self._saturates = any(self.T_max)
        self._MD = list(zip(self.M.tolist(), self.D.tolist(), strict=True))
        self._substeps: dict[float, int] = {}
        self.change_time = p["change_time"]
        after = {q: p[f"{q}_after"] for q in PARAMETER_ORDER}
        self._MD_after = list(zip(vector(after, "M").tolist(), vector(after, "D").tolist(),
                                  strict=True))

    def _reset_state(self) -> None:
        self.eta = self.eta0.copy()
        self.eta_d = self.eta_d0.copy()
        # the force-free acceleration of the plant at the start: the changed one if the change
        # is at (or before) the start time
        M, D = self.M, self.D
        if 0.0 <= self.change_time <= self.time:
            M = np.array([m for m, _ in self._MD_after])
            D = np.array([d for _, d in self._MD_after])
        self.eta_dd = acceleration(self.eta_d, np.zeros(4), M, D)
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
        if self.change_time >= 0.0 and t + h > self.change_time + 1e-9 * h:
            return self._step_changing(t, h)
        n = self._substeps.get(h)
        if n is None:
            if len(self._substeps) >= 16:  # a variable-step master: keep the cache bounded
                self._substeps.clear()
            n = self._substeps[h] = self.substeps(h)
        u = self.u.tolist()
        T, current = self._held_inputs(u)
        pos, vel, acc = [], [], []
        # per DOF: RK4 with the force T + T_E held, then the acceleration at the end of the step
        # (acceleration() on floats: the same operations in the same order)
        for p, v, tau, te, c, (m, d) in zip(self.eta.tolist(), self.eta_d.tolist(), T,
                                            u[4:8], current, self._MD, strict=True):
            f = tau + te
            p, v = _rk4_dof(p, v, f / m, d / m, h / n, n, c)
            pos.append(p)
            vel.append(v)
            r = v - c
            acc.append((f - d * abs(r) * r) / m)
        # the outputs at t + h: eta, eta_d, eta_dd and the control force held over the step
        return self._commit(np.array(pos + vel + acc + T), t)

    def _held_inputs(self, u: list[float]) -> tuple[list[float], list[float]]:
        """From the inputs ``u``: the force the plant applies over the step (``T`` saturated at
        the thrusters' limits, 0: unlimited) and the current ``[vc_x, vc_y, vc_z, 0]`` (yaw has
        none), both held."""
        T = u[:4]
        if self._saturates:
            T = [min(max(tau, -tm), tm) if tm > 0.0 else tau
                 for tau, tm in zip(T, self.T_max, strict=True)]
        return T, u[8:11] + [0.0]

    def _commit(self, y: np.ndarray, t: float) -> np.ndarray:
        """Take the outputs ``y`` at ``t + h`` as the state (refused if not finite)."""
        if not all_finite(y):
            raise StepError(f"AuvPlant: state became non-finite in the step from t = {t}")
        y.flags.writeable = False  # the state is a view of it
        self.eta, self.eta_d, self.eta_dd, self.T_applied = y[0:4], y[4:8], y[8:12], y[12:16]
        return y

    def _step_changing(self, t: float, h: float) -> np.ndarray:
        """A step that ends after ``change_time``: the part before it with ``M, D``, the part
        from it with the parameters after (see the module docstring); the same saturated force
        and current over both pieces, so the step's ``T_applied`` is one value."""
        self.substeps(h)  # the whole step is bounded as a plain one (MAX_SUBSTEPS)
        tc = self.change_time
        pieces = [(h, self._MD_after)] if t >= tc - 1e-9 * h else \
            [(tc - t, self._MD), (t + h - tc, self._MD_after)]
        u = self.u.tolist()
        T, current = self._held_inputs(u)
        f = [tau + te for tau, te in zip(T, u[4:8], strict=True)]
        pos, vel = self.eta.tolist(), self.eta_d.tolist()
        for length, md in pieces:
            n = self.substeps(length)
            for i, (m, d) in enumerate(md):
                pos[i], vel[i] = _rk4_dof(pos[i], vel[i], f[i] / m, d / m, length / n, n,
                                          current[i])
        rel = [v - c for v, c in zip(vel, current, strict=True)]
        acc = [(f[i] - d * abs(rel[i]) * rel[i]) / m for i, (m, d) in enumerate(self._MD_after)]
        return self._commit(np.array(pos + vel + acc + T), t)
