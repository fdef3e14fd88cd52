"""Certified a-priori ultimate bounds on the tracking error of the sampled-data loop.

Nothing simulated enters a bound: it is computed from the plant ``(M, D)``, the candidate in the
loop ``(Mh, Dh)``, the gains ``L1, L2``, the communication step ``h`` over which the force is
held, the reference (the paper's circle) and bounds on the disturbances. The state at the start
of the statement (the last switch, or the initial state) only decides whether the statement
applies (the trapping condition).

The error dynamics, per DOF
---------------------------
The plant ``M a = T_k + T_E - D f(v - v_c)`` (``f(v) = |v| v``) is driven by the computed torque
``T_k = Mh (a_des,k + L1 e_d,k + L2 e_k) + Dh f(v_k)`` evaluated at the sample ``t_k`` and held
over ``[t_k, t_k + h)``. With ``e = eta_des - eta``, ``v = v_des - e_d``, ``k = Mh / M``:

    e_dd(t) = u_ref(t) - k L1 e_d,k - k L2 e_k + p(t)

    u_ref(t) = a_des(t) + (D/M) f(v_des(t) - m) - T_E0 / M   -   k a_des,k - (Dh/M) f(v_des,k)

(continuous part, held part) is known from the reference alone (``m`` the mean current, ``T_E0``
a known constant disturbance), and the state-dependent remainder is

    p(t) = (Dh/M) 2|v_des,k| e_d,k - (D/M) 2|v_des(t) - m| e_d(t)      (linear, time varying)
           - (Dh/M) r_k + (D/M) r(t)                                   (|r| <= (|e_d| + c)^2)
           - (D/M) 2|v_des - m| c~(t) - T_E~(t) / M                    (|c~| <= c, |T_E~| <= T_b)

where ``r`` are the remainders of ``f`` expanded about the reference velocity
(``|f(x + y) - f(x) - 2|x| y| <= y^2``).

The periodic part, exactly
--------------------------
``u_ref`` is a Fourier series in ``theta = omega t``: ``a_des`` has one harmonic and
``f(a cos(theta - phi) + C)`` is piecewise ``+-`` a trigonometric polynomial of degree 2, so its
coefficients are integrated in closed form (:func:`abs_square_coefficients`), with the tail
``sum_{|n| > N} |c_n| <= V(f'') / (2 pi N^2)`` (three integrations by parts; ``V`` the total
variation of ``f''``). Each harmonic ``e^{i nu t}`` is propagated through the sampled-data loop
exactly: over a step the error is a double integrator driven by the held feedback, so

    x(t_k + tau) = Phi(tau) x_k + g(tau) e^{i nu t_k},
    Phi(tau) = [[1 - b tau^2/2, tau - a tau^2/2], [-b tau, 1 - a tau]]

(``a = k L1``, ``b = k L2``; ``g = [tau^2/2, tau]`` for a held harmonic,
``[tau^2 phi2(i nu tau), tau phi1(i nu tau)]`` for a continuous one) and the steady state is
``x_k = X e^{i nu t_k}`` with ``X = (e^{i nu h} I - Phi(h))^{-1} g(h)`` (``Phi(h)`` Schur stable).
The response is evaluated on a grid of the phase ``theta_k`` (by FFT) and of ``tau`` in the step;
its sup is the grid's maximum plus the grid's Lipschitz margin plus the truncated harmonics'
amplitudes (:class:`Periodic`).

The remainder, by a small-gain fixed point
------------------------------------------
``e~ = e - e_P`` obeys the continuous error dynamics ``s^2 + a s + b`` driven by
``w = p + c_h`` with ``c_h = a (e~_d - e~_d,k) + b (e~ - e~_k)`` (the hold's effect on the
remainder, ``|c_h| <= h (a sup|e~_dd| + b sup|e~_d|)``). The L1 norms ``G_e, G_d, G_dd`` of the
impulse responses of ``1, s, s^2`` over ``s^2 + a s + b`` are in closed form (:func:`l1_gains`).
With ``W = sup|w|`` every term of ``p`` is bounded by a polynomial of degree 2 in ``W``:
``W <= F(W) = A0 + A1 W + A2 W^2``. The smallest root ``W-`` of ``F(W) = W`` is found by
iteration from 0 and certified (``F(W-) <= W-`` evaluated); since ``w`` at ``t`` depends only on
the state before ``t``, ``sup_{[t_s, t]}|w|`` cannot jump over the gap ``(W-, W+)`` and starts
at ``F(0) <= W-``: the trapping condition is that the roots are real, with ``A0`` including the
transient from the state at the start ``t_s`` (checked from that state). The tail bound follows
from a windowed refinement (the remainder's history older than a window is bounded by the
trapped ``W`` times the kernels' L1 tails) and the ultimate bound (``t -> inf``) from the fixed
point without transient.

The assumptions are listed in :data:`ASSUMPTIONS` (and in ``docs/verification.md``).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import AuvcosimError
from ..model.variables import DOF

__all__ = [
    "ASSUMPTIONS",
    "Reference",
    "DofLoop",
    "Disturbance",
    "Gains",
    "l1_gains",
    "abs_square_coefficients",
    "mode_response",
    "Periodic",
    "periodic_response",
    "periodic_value",
    "rate_gains",
    "schur_radius",
    "homogeneous_amplitudes",
    "Plant",
    "Candidate",
    "ControlLaw",
    "dof_loops",
    "Start",
    "DofBound",
    "certify_dof",
    "Statement",
    "certify_loop",
    "box_statement",
    "cross_check",
    "FixedRun",
    "simulate_fixed",
    "NoBound",
]

#: What every certified statement assumes (the report and the docs list them).
ASSUMPTIONS = (
    "The plant is M eta_dd + D |eta_d - v_c| (eta_d - v_c) = T + T_E with diagonal M, D and no "
    "thruster saturation; its RK4 integration (h_int) is taken as exact (its error, and "
    "floating-point rounding, below 1e-11 m here, are not bounded).",
    "The supervisor computes T_k = Mh (eta_des_dd + L1 e_d + L2 e) + Dh |eta_d| eta_d at each "
    "communication point t_k from exact measurements of eta, eta_d and the reference at t_k "
    "(Gauss-Seidel, one step h for plant, supervisor and trajectory), and the plant holds it "
    "over [t_k, t_k + h).",
    "The reference is the circle x_des = xc + R sin(w t), y_des = yc + R cos(w t), z_des, "
    "psi_des constant.",
    "The candidate (Mh, Dh) stays in the loop from the start of the statement t_s on (the last "
    "switch): the statement says nothing about the switching phase before it.",
    "The disturbance is T_E = T_E0 + T_E~ with T_E0 known and constant and |T_E~_i| <= T_b,i for "
    "all t; the current is v_c = m + c~ with the mean m known and constant and |c~_i| <= c_i for "
    "all t, and, when known, |c~_i(t) - c~_i(s)| <= rho_i sqrt(|t - s|) (for the Gauss-Markov "
    "current c = 4 sigma and rho = 6 sigma sqrt(2 / tau): probabilistic assumptions, which the "
    "report checks on the run's current).",
    "The error dynamics s^2 + k L1 s + k L2 are underdamped (k L1^2 < 4 L2) and the sampled loop "
    "Phi(h) is Schur stable.",
)

_TWO_PI = 2.0 * math.pi


class NoBound(AuvcosimError, ValueError):
    """The statement cannot be certified (the reason is the message; caught inside this module
    and reported as "no certified bound")."""


# ----------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class Reference:
    """The paper's circle: ``x = xc + R sin(w t)``, ``y = yc + R cos(w t)``, ``z``, ``psi``."""

    radius: float = 10.0
    omega: float = 1.0
    x_center: float = 0.0
    y_center: float = 0.0
    depth: float = 10.0
    heading: float = math.pi / 3

    def velocity_coefficients(self) -> np.ndarray:
        """Per DOF ``(A, B)`` with ``v_des = A cos(theta) + B sin(theta)``, shape (4, 2)."""
        rw = self.radius * self.omega
        return np.array([[rw, 0.0], [0.0, -rw], [0.0, 0.0], [0.0, 0.0]])

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(eta_des, eta_des_dot)`` at ``t``."""
        s, c = math.sin(self.omega * t), math.cos(self.omega * t)
        r, w = self.radius, self.omega
        return (np.array([self.x_center + r * s, self.y_center + r * c, self.depth,
                          self.heading]),
                np.array([r * w * c, -r * w * s, 0.0, 0.0]))


@dataclass(frozen=True)
class Disturbance:
    """Per DOF: the known constant ``T_E0``, the bound ``T_b`` on the rest, the known mean
    current ``m``, the bound ``c`` on its deviation and a Hoelder constant ``rho`` of the
    deviation, ``|c~(t) - c~(s)| <= rho sqrt(|t - s|)`` (``inf``: none known) (each (4,); 0 for
    yaw's current)."""

    te0: np.ndarray = field(default_factory=lambda: np.zeros(4))
    te_bound: np.ndarray = field(default_factory=lambda: np.zeros(4))
    current_mean: np.ndarray = field(default_factory=lambda: np.zeros(4))
    current_bound: np.ndarray = field(default_factory=lambda: np.zeros(4))
    current_rate: np.ndarray = field(default_factory=lambda: np.full(4, math.inf))
    source: str = "none"

    def to_json(self) -> dict[str, Any]:
        return {"T_E0": self.te0, "T_E_bound": self.te_bound, "current_mean": self.current_mean,
                "current_bound": self.current_bound,
                "current_holder": [None if not math.isfinite(x) else x
                                   for x in self.current_rate], "source": self.source}


@dataclass(frozen=True)
class DofLoop:
    """One DOF of the loop: plant ``M, D``, candidate ``Mh, Dh``, gains, step ``h``, the
    reference velocity ``v_des = A cos(theta) + B sin(theta)`` (``theta = omega t``) and the
    disturbance terms of that DOF."""

    M: float
    D: float
    Mh: float
    Dh: float
    lambda1: float
    lambda2: float
    h: float
    A: float
    B: float
    omega: float
    te0: float = 0.0
    te_bound: float = 0.0
    current_mean: float = 0.0
    current_bound: float = 0.0
    current_rate: float = math.inf

    @property
    def k(self) -> float:
        return self.Mh / self.M

    @property
    def a(self) -> float:
        return self.k * self.lambda1

    @property
    def b(self) -> float:
        return self.k * self.lambda2

    @property
    def speed(self) -> float:
        """``sup |v_des|``."""
        return math.hypot(self.A, self.B)


# ------------------------------------------------------------------------------ L1 gains


@dataclass(frozen=True)
class Gains:
    """The continuous error dynamics ``s^2 + a s + b`` (underdamped): ``sigma`` and ``wd``
    (poles ``-sigma +- i wd``) and the L1 norms of the impulse responses of
    ``1/(.)`` (``G_e``), ``s/(.)`` (``G_d``) and ``s^2/(.)`` (``G_dd``, including the unit
    impulse), each in closed form; ``amp_*`` bound the kernels' envelopes
    ``|g(t)| <= amp e^{-sigma t}``."""

    a: float
    b: float
    sigma: float
    wd: float
    G_e: float
    G_d: float
    G_dd: float
    amp_e: float
    amp_d: float
    amp_dd: float

    def tail(self, which: str, T: float) -> float:
        """``int_T^inf |g(t)| dt <= amp e^{-sigma T} / sigma``."""
        amp = {"e": self.amp_e, "d": self.amp_d, "dd": self.amp_dd}[which]
        return amp * math.exp(-self.sigma * T) / self.sigma

    def to_json(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "sigma": self.sigma, "omega_d": self.wd,
                "G_e": self.G_e, "G_d": self.G_d, "G_dd": self.G_dd}


def _damped_l1(rho: float, phase: float, sigma: float, wd: float) -> float:
    """``int_0^inf |rho e^{-sigma t} sin(wd t + phase)| dt`` in closed form: the lobes between
    zeros form a geometric series."""
    if rho == 0.0:
        return 0.0
    phase = phase % math.pi  # sin(x + pi) = -sin(x): the same |.|
    s2 = sigma * sigma + wd * wd

    def F(t: float) -> float:  # antiderivative of e^{-sigma t} sin(wd t + phase)
        x = wd * t + phase
        return -math.exp(-sigma * t) * (sigma * math.sin(x) + wd * math.cos(x)) / s2

    t1 = (math.pi - phase) / wd if phase > 0.0 else math.pi / wd
    first = abs(F(t1) - F(0.0))
    q = math.exp(-sigma * math.pi / wd)
    rest = wd / s2 * math.exp(-sigma * t1) * (1.0 + q) / (1.0 - q)
    return abs(rho) * (first + rest)


def _sin_form(c0: float, c1: float, sigma: float, wd: float) -> tuple[float, float]:
    """``(rho, phase)`` of ``y(t) = e^{-sigma t} rho sin(wd t + phase)`` for the solution of
    ``y'' + 2 sigma y' + (sigma^2 + wd^2) y = 0`` with ``y(0) = c0``, ``y'(0) = c1``."""
    s_part = (c1 + sigma * c0) / wd  # y = e^{-sigma t} (c0 cos + s_part sin)
    return math.hypot(c0, s_part), math.atan2(c0, s_part)


def l1_gains(a: float, b: float) -> Gains:
    """L1 norms of the impulse responses of ``1, s, s^2`` over ``s^2 + a s + b`` (closed form).

    Raises :class:`NoBound` unless ``a > 0``, ``b > 0`` and ``a^2 < 4 b`` (underdamped)."""
    if not (a > 0.0 and b > 0.0 and a * a < 4.0 * b):
        raise NoBound(f"error dynamics s^2 + {a:.4g} s + {b:.4g} are not underdamped and "
                      "stable (the closed forms assume k L1^2 < 4 L2)")
    sigma = 0.5 * a
    wd = math.sqrt(b - sigma * sigma)
    # impulse response of 1/(.): g(0) = 0, g'(0) = 1; of s/(.): g(0) = 1, g'(0) = -a;
    # s^2/(.) = 1 - (a s + b)/(.): the smooth part has g(0) = -a, g'(0) = a^2 - b
    forms = [_sin_form(0.0, 1.0, sigma, wd), _sin_form(1.0, -a, sigma, wd),
             _sin_form(-a, a * a - b, sigma, wd)]
    G = [_damped_l1(r, p, sigma, wd) for r, p in forms]
    return Gains(a=a, b=b, sigma=sigma, wd=wd, G_e=G[0], G_d=G[1], G_dd=1.0 + G[2],
                 amp_e=forms[0][0], amp_d=forms[1][0], amp_dd=forms[2][0])


def homogeneous_amplitudes(g: Gains, e0: float, ed0: float) -> tuple[float, float, float]:
    """Envelope amplitudes of ``e, e_d, e_dd`` of ``e_dd + a e_d + b e = 0`` from
    ``(e0, ed0)``: ``|e(t)| <= A_e e^{-sigma t}`` etc."""
    edd0 = -g.b * e0 - g.a * ed0
    eddd0 = -g.b * ed0 - g.a * edd0
    return (_sin_form(e0, ed0, g.sigma, g.wd)[0], _sin_form(ed0, edd0, g.sigma, g.wd)[0],
            _sin_form(edd0, eddd0, g.sigma, g.wd)[0])


# ------------------------------------------------------------------ Fourier coefficients


@functools.lru_cache(maxsize=64)
def abs_square_coefficients(amp: float, C: float, n_max: int) -> tuple[np.ndarray, float]:
    """Cosine-series coefficients of ``g(psi) = |amp cos(psi) + C| (amp cos(psi) + C)``.

    Returns ``(c, tail)``: ``c[n] = (1/2 pi) int g e^{-i n psi}`` for ``n = 0..n_max`` (real;
    ``g`` is even), integrated in closed form on the pieces where ``amp cos + C`` has one sign
    (there ``g`` is ``+-`` a trigonometric polynomial of degree 2), and ``tail`` a bound on
    ``sum_{|n| > n_max} |c_n|`` (``V(g'') / (2 pi n_max^2)``).
    """
    amp = abs(float(amp))
    n = np.arange(n_max + 1, dtype=float)
    # q^2 = (amp^2/2 + C^2) + 2 amp C cos psi + amp^2/2 cos 2 psi
    q2 = ((0, 0.5 * amp * amp + C * C), (1, 2.0 * amp * C), (2, 0.5 * amp * amp))
    if amp == 0.0 or abs(C) >= amp:
        pieces = [(0.0, math.pi, 1.0 if (C > 0 or (C == 0 and amp > 0)) else -1.0)]
        crossing = None
    else:
        crossing = math.acos(-C / amp)
        pieces = [(0.0, crossing, 1.0), (crossing, math.pi, -1.0)]

    def S(j: np.ndarray, lo: float, hi: float) -> np.ndarray:
        out = np.empty_like(j)
        zero = j == 0
        out[zero] = hi - lo
        jj = j[~zero]
        out[~zero] = (np.sin(jj * hi) - np.sin(jj * lo)) / jj
        return out

    c = np.zeros(n_max + 1)
    for lo, hi, sign in pieces:
        for m, coef in q2:
            c += sign * coef * 0.5 * (S(m - n, lo, hi) + S(m + n, lo, hi))
    c /= math.pi
    if crossing is None:
        tail = 0.0 if n_max >= 2 else float("inf")
    else:
        jumps = 2.0 * 4.0 * (amp * amp - C * C)
        sup_g3 = 2.0 * (1.5 * amp * amp + amp * (amp + abs(C)))
        tail = (jumps + _TWO_PI * sup_g3) / (_TWO_PI * n_max * n_max)
    c.setflags(write=False)
    return c, float(tail)


# -------------------------------------------------------------- sampled-data harmonics


def _phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``phi1 = (e^z - 1)/z`` and ``phi2 = (e^z - 1 - z)/z^2`` (series near 0)."""
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < 0.05
    zs = np.where(small, 1.0, z)
    ez = np.exp(zs)
    p1 = (ez - 1.0) / zs
    p2 = (ez - 1.0 - zs) / (zs * zs)
    s1 = np.zeros_like(z)
    s2 = np.zeros_like(z)
    term = np.ones_like(z)
    for j in range(1, 10):  # z^(j-1)/j! and z^(j-1)/(j+1)!
        s1 += term / math.factorial(j)
        s2 += term / math.factorial(j + 1)
        term = term * z
    return np.where(small, s1, p1), np.where(small, s2, p2)


def _phi(tau: np.ndarray | float, a: float, b: float) -> np.ndarray:
    """``Phi(tau)`` of the step map, shape tau.shape + (2, 2)."""
    tau = np.asarray(tau, dtype=float)
    out = np.empty(tau.shape + (2, 2))
    out[..., 0, 0] = 1.0 - 0.5 * b * tau * tau
    out[..., 0, 1] = tau - 0.5 * a * tau * tau
    out[..., 1, 0] = -b * tau
    out[..., 1, 1] = 1.0 - a * tau
    return out


def schur_radius(a: float, b: float, h: float) -> float:
    """Spectral radius of ``Phi(h)`` (the sampled loop is stable iff < 1)."""
    return float(np.max(np.abs(np.linalg.eigvals(_phi(h, a, b)))))


def mode_response(nu: np.ndarray, h: float, a: float, b: float, taus: np.ndarray,
                  kind: str, n_y: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Steady response of the sampled loop to the harmonic ``e^{i nu t}`` (``kind`` =
    ``"continuous"``) or to its samples held over each step (``"held"``).

    Returns ``(Y, X)``: ``Y[n, j, :]`` = ``(e, e_d, e_dd)`` at ``t_k + taus[j]`` divided by
    ``e^{i nu t_k}``, and ``X[n, :]`` the state ``(e, e_d)`` at the samples (``x_k = X e^{i nu
    t_k}``). ``n_y``: ``Y`` only for the first ``n_y`` harmonics (default all).
    """
    nu = np.asarray(nu, dtype=float)
    taus = np.asarray(taus, dtype=float)
    zh = 1j * nu * h
    if kind == "held":
        gh = np.stack([np.full(nu.shape, 0.5 * h * h, dtype=complex),
                       np.full(nu.shape, h, dtype=complex)], axis=-1)
    else:
        p1, p2 = _phi12(zh)
        gh = np.stack([h * h * p2, h * p1], axis=-1)
    Ph = _phi(h, a, b)
    E = np.exp(zh)
    # X = (E I - Phi(h))^-1 g(h), 2x2 inverse
    m00, m01 = E - Ph[0, 0], -Ph[0, 1] + 0.0 * E
    m10, m11 = -Ph[1, 0] + 0.0 * E, E - Ph[1, 1]
    det = m00 * m11 - m01 * m10
    X0 = (m11 * gh[..., 0] - m01 * gh[..., 1]) / det
    X1 = (-m10 * gh[..., 0] + m00 * gh[..., 1]) / det
    X_all = np.stack([X0, X1], axis=-1)
    Pt = _phi(taus, a, b)  # (J, 2, 2)
    ny = len(nu) if n_y is None else n_y
    X0, X1, nu = X0[:ny], X1[:ny], nu[:ny]
    zt = 1j * nu[:, None] * taus[None, :]
    if kind == "held":
        g0 = np.broadcast_to(0.5 * taus * taus, zt.shape).astype(complex)
        g1 = np.broadcast_to(taus, zt.shape).astype(complex)
        wt = np.ones_like(zt)
    else:
        q1, q2 = _phi12(zt)
        g0 = taus * taus * q2
        g1 = taus * q1
        wt = np.exp(zt)
    X0c, X1c = X0[:, None], X1[:, None]
    e = Pt[None, :, 0, 0] * X0c + Pt[None, :, 0, 1] * X1c + g0
    ed = Pt[None, :, 1, 0] * X0c + Pt[None, :, 1, 1] * X1c + g1
    edd = -b * X0c - a * X1c + wt
    Y = np.stack([e, ed, edd], axis=-1)
    return Y, X_all


def _step_amplitudes(X: np.ndarray, cc: np.ndarray, ch: np.ndarray, nu: np.ndarray, h: float,
                     a: float, b: float) -> np.ndarray:
    """Bounds on ``|e|, |e_d|, |e_dd|`` of the combined harmonic ``n`` over a whole step
    ``tau in [0, h]`` (``X`` its sample state): triangle inequality on the step map's entries,
    with ``|phi1(ix) - 1| <= x/2``, ``|phi2(ix) - 1/2| <= x/6`` and ``|e^{ix} - 1| <= x``, so the
    held and the continuous parts of one harmonic are bounded together."""
    A0, A1 = np.abs(X[..., 0]), np.abs(X[..., 1])
    s = np.abs(cc + ch)
    r = np.abs(cc) * np.abs(nu)
    return np.stack([(1.0 + 0.5 * b * h * h) * A0 + (h + 0.5 * a * h * h) * A1
                     + 0.5 * s * h * h + r * h ** 3 / 6.0,
                     b * h * A0 + (1.0 + a * h) * A1 + s * h + 0.5 * r * h * h,
                     b * A0 + a * A1 + s + r * h], axis=-1)


# ------------------------------------------------------------------ the periodic part


@dataclass(frozen=True)
class Periodic:
    """The steady periodic response ``e_P`` of one DOF to ``u_ref``, on a grid of the phase
    ``theta_k`` (``n_theta``) and the time in the step ``tau`` (``n_tau``).

    ``grid`` (n_theta, n_tau, 3): ``e, e_d, e_dd``; ``margin`` (3,): what the sup over all
    ``(theta, tau)`` may exceed the grid's maximum by (Lipschitz margin of the grid plus the
    harmonics not on the grid); ``sup`` (3,) = grid max + margin; ``q_sup`` the certified sup
    of the known linear part ``q_P`` of ``p`` on ``e_P`` and ``Q`` the bounds on the steady
    response ``(e, e_d, e_dd)`` to it (:func:`_known_part_response`); ``n_modes`` the
    harmonics summed on the grid, ``n_bounded`` those bounded by amplitude beyond it,
    ``coefficient_tail`` the bound on the rest of the forcing's coefficients."""

    grid: np.ndarray
    margin: np.ndarray
    sup: np.ndarray
    q_sup: float
    Q: tuple[float, float, float]
    n_modes: int
    n_bounded: int
    coefficient_tail: float
    thetas: np.ndarray
    taus: np.ndarray
    at_zero: np.ndarray  # (e, e_d) at theta = 0, tau = 0 (t = 0)

    def value_at(self, theta: float) -> np.ndarray:
        """``(e, e_d)`` at the sample of phase ``theta`` (nearest grid phase, tau = 0)."""
        j = int(round((theta % _TWO_PI) / _TWO_PI * len(self.thetas))) % len(self.thetas)
        return self.grid[j, 0, :2]


def _forcing_coefficients(loop: DofLoop, n_max: int) -> tuple[np.ndarray, np.ndarray, float,
                                                                   float]:
    """Coefficients ``c_n`` (``n = 0..n_max``, of ``e^{i n theta}``) of the continuous and the
    held part of ``u_ref``, and bounds on the sums of ``|c_n|`` over ``|n| > n_max``."""
    amp = loop.speed
    phi = math.atan2(loop.B, loop.A) if amp > 0 else 0.0
    rot = np.exp(-1j * np.arange(n_max + 1) * phi)
    g_cont, t_cont = abs_square_coefficients(amp, -loop.current_mean, n_max)
    g_held, t_held = abs_square_coefficients(amp, 0.0, n_max)
    DM, DhM = loop.D / loop.M, loop.Dh / loop.M
    cc = DM * g_cont * rot
    ch = -DhM * g_held * rot
    cc = cc.astype(complex)
    ch = ch.astype(complex)
    if n_max >= 1 and amp > 0:
        ades1 = 0.5j * loop.omega * amp * np.exp(-1j * phi)  # a_des = -w amp sin(theta - phi)
        cc[1] += ades1
        ch[1] += -loop.k * ades1
    cc[0] += -loop.te0 / loop.M
    return cc, ch, DM * t_cont, DhM * t_held


def periodic_response(loop: DofLoop, gains: Gains, *, n_modes: int = 256,
                      n_bounded: int = 4096, n_theta: int = 8192, n_tau: int = 7) -> Periodic:
    """The steady periodic response of the sampled loop to ``u_ref`` (module docstring) and
    its certified sups (``sup`` of ``|e_P|, |e_P,d|, |e_P,dd|``)."""
    if loop.speed == 0.0:  # a constant reference: the forcing is constant (one harmonic, 0)
        n_bounded, n_modes, n_theta = 2, 1, 8
    cc, ch, tail_c, tail_h = _forcing_coefficients(loop, n_bounded)
    n = np.arange(n_bounded + 1)
    nu = n * loop.omega
    taus = np.linspace(0.0, loop.h, n_tau)
    Yc, Xc = mode_response(nu, loop.h, loop.a, loop.b, taus, "continuous", n_modes + 1)
    Yh, Xh = mode_response(nu, loop.h, loop.a, loop.b, taus, "held", n_modes + 1)
    m1 = n_modes + 1
    coef = cc[:m1, None, None] * Yc + ch[:m1, None, None] * Yh  # (n, tau, 3)
    X = cc[:, None] * Xc + ch[:, None] * Xh
    amp_n = _step_amplitudes(X, cc, ch, nu, loop.h, loop.a, loop.b)  # (n, 3): over the step
    weight = np.where(n == 0, 1.0, 2.0)  # real signal: c_0 + 2 Re sum_{n >= 1}
    # the grid: sum over n <= n_modes by FFT in theta
    # Re sum_n d_n e^{i n theta_j} (d_0 = c_0 Y_0, d_n = 2 c_n Y_n) = n_theta irfft(X) with
    # X_0 = d_0, X_n = d_n / 2
    spec = np.zeros((n_theta // 2 + 1,) + coef.shape[1:], dtype=complex)
    spec[: n_modes + 1] = coef
    spec[0] = spec[0].real
    grid = np.fft.irfft(spec, n=n_theta, axis=0) * n_theta  # (theta, tau, 3)
    thetas = np.arange(n_theta) * _TWO_PI / n_theta
    # margins: harmonics beyond the grid's (by amplitude), beyond n_bounded (coefficient tail
    # times the sampled loop's L1 gain), and the grid's Lipschitz constants
    beyond = np.sum(weight[n_modes + 1:, None] * amp_n[n_modes + 1:], axis=0)
    gam = _sampled_gains(gains, loop.h)
    tail_in = 2.0 * (tail_c + tail_h)
    far = tail_in * np.array([gam[0], gam[1], gam[2]])
    near = weight[: n_modes + 1, None] * amp_n[: n_modes + 1]
    L_theta = np.sum(n[: n_modes + 1, None] * near, axis=0)
    # d/dtau: e_dd -> the continuous forcing's rate (closed form: d/dt [a_des + (D/M)
    # f(v_des - m)] = -w^2 v_des + (D/M) 2 |v_des - m| a_des), then e_d -> e_dd and e -> e_d
    # with their certified sups, in that order
    V, w = loop.speed, abs(loop.omega)
    rate_w = w * w * V + 2.0 * loop.D / loop.M * (V + abs(loop.current_mean)) * w * V
    d_theta = _TWO_PI / n_theta
    d_tau = loop.h / (n_tau - 1)
    gmax = np.max(np.abs(grid.reshape(-1, 3)), axis=0)
    margin = beyond + far + 0.5 * d_theta * L_theta
    margin[2] += 0.5 * d_tau * rate_w
    margin[1] += 0.5 * d_tau * (gmax[2] + margin[2])
    margin[0] += 0.5 * d_tau * (gmax[1] + margin[1])
    sup = gmax + margin
    q, qB, LA = _known_linear_part(loop, grid, thetas, taus, sup, L_theta, d_theta, d_tau)
    Q = _known_part_response(gains, loop, q, qB, LA)
    return Periodic(grid=grid, margin=margin, sup=sup, q_sup=q, Q=Q, n_modes=n_modes,
                    n_bounded=n_bounded, coefficient_tail=tail_in, thetas=thetas, taus=taus,
                    at_zero=grid[0, 0, :2].copy())


def periodic_value(loop: DofLoop, t: np.ndarray, n_modes: int = 256,
                   n_bounded: int = 4096) -> tuple[np.ndarray, float, float]:
    """``(e_P, e_P,d)`` at the times ``t`` (shape (len(t), 2)) by the same harmonic sums as
    :func:`periodic_response`, evaluated directly (not on a grid), with the stated error of the
    truncation (``(error on e, error on e_d)``: the amplitudes of the harmonics beyond
    ``n_modes`` plus the coefficient tail through the sampled loop's gains)."""
    g = l1_gains(loop.a, loop.b)
    if loop.speed == 0.0:
        n_bounded, n_modes = 2, 1
    cc, ch, tail_c, tail_h = _forcing_coefficients(loop, n_bounded)
    n = np.arange(n_bounded + 1)
    nu = n * loop.omega
    t = np.asarray(t, dtype=float)
    k = np.floor(t / loop.h + 1e-9)
    tau = np.clip(t - k * loop.h, 0.0, loop.h)
    out = np.zeros((len(t), 2))
    weight = np.where(n == 0, 1.0, 2.0)
    m1 = n_modes + 1
    for j, (kk, ta) in enumerate(zip(k, tau, strict=True)):
        Yc, _ = mode_response(nu[:m1], loop.h, loop.a, loop.b, np.array([ta]), "continuous")
        Yh, _ = mode_response(nu[:m1], loop.h, loop.a, loop.b, np.array([ta]), "held")
        ph = np.exp(1j * n[:m1] * loop.omega * kk * loop.h)
        y = (cc[:m1, None] * Yc[:, 0, :2] + ch[:m1, None] * Yh[:, 0, :2]) * ph[:, None]
        out[j] = np.real(np.sum(weight[:m1, None] * y, axis=0))
    _, Xc = mode_response(nu, loop.h, loop.a, loop.b, np.zeros(1), "continuous", 1)
    _, Xh = mode_response(nu, loop.h, loop.a, loop.b, np.zeros(1), "held", 1)
    amp = _step_amplitudes(cc[:, None] * Xc + ch[:, None] * Xh, cc, ch, nu, loop.h, loop.a,
                           loop.b)
    beyond = np.sum(weight[m1:, None] * amp[m1:], axis=0)
    gam = _sampled_gains(g, loop.h)
    far = 2.0 * (tail_c + tail_h)
    return out, float(beyond[0] + far * gam[0]), float(beyond[1] + far * gam[1])


def _sampled_gains(g: Gains, h: float) -> tuple[float, float, float]:
    """L1-type gains of the *sampled* loop from a bounded input to ``e, e_d, e_dd``:
    ``G / (1 - kappa)``, ``kappa = h (a G_dd + b G_d)`` (the hold's effect by small gain)."""
    kappa = h * (g.a * g.G_dd + g.b * g.G_d)
    if kappa >= 1.0:
        return (float("inf"),) * 3
    return g.G_e / (1 - kappa), g.G_d / (1 - kappa), g.G_dd / (1 - kappa)


def rate_gains(g: Gains, h: float) -> tuple[float, float]:
    """Gains from ``sup|d/dt u|`` of a continuous input ``u`` to the sampled loop's steady
    ``sup|e_d|`` and ``sup|e_dd|``: ``e_d = g_e * u_dot``, ``e_dd = g_d * u_dot`` plus the hold's
    correction ``c_h``, ``sup|c_h| <= h (a G_d + b G_e) / (1 - kappa) sup|u_dot|``."""
    kappa = h * (g.a * g.G_dd + g.b * g.G_d)
    c = h * (g.a * g.G_d + g.b * g.G_e) / (1.0 - kappa)
    return g.G_e + g.G_d * c, g.G_d + g.G_dd * c


def _known_part_response(g: Gains, loop: DofLoop, q_sup: float, qB_sup: float,
                         L_A: float) -> tuple[float, float, float]:
    """Bounds on the steady response ``(e, e_d, e_dd)`` of the sampled loop to ``q_P`` (the
    refinement's Picard step): ``e`` by the L1 gain; for ``e_d`` and ``e_dd`` the sample values
    ``q_P(theta_k, 0)`` (Lipschitz ``L_A`` in ``theta``, so ``|omega| L_A`` in time) are split
    into a continuous signal of that rate plus a bounded hold error ``h |omega| L_A``, and the
    change within the step (sup ``qB_sup``) is bounded by the L1 gains."""
    ge, gd, gdd = _sampled_gains(g, loop.h)
    rd, rdd = rate_gains(g, loop.h)
    rate = abs(loop.omega) * L_A
    e = ge * q_sup
    ed = min(gd * q_sup, rd * rate + gd * (loop.h * rate + qB_sup))
    edd = min(gdd * q_sup, rdd * rate + gdd * (loop.h * rate + qB_sup))
    return float(e), float(ed), float(edd)


@functools.lru_cache(maxsize=16)
def _speed_grids(A: float, B: float, omega: float, m: float, n_theta: int, h: float,
                 n_tau: int) -> tuple[np.ndarray, np.ndarray]:
    """``|v_des(theta_k)|`` (n_theta, 1) and ``|v_des(theta_k + omega tau) - m|`` on the grid
    (the same for every plant and candidate of a box: cached)."""
    thetas = np.arange(n_theta) * _TWO_PI / n_theta
    taus = np.linspace(0.0, h, n_tau)
    th = thetas[:, None] + omega * taus[None, :]
    vk = np.abs(A * np.cos(thetas) + B * np.sin(thetas))[:, None]
    vt = np.abs(A * np.cos(th) + B * np.sin(th) - m)
    vk.setflags(write=False)
    vt.setflags(write=False)
    return vk, vt


def _current_response(loop: DofLoop, g: Gains) -> tuple[float, float, float, float]:
    """Bounds on the steady response ``(e, e_d, e_dd)`` to the current's deviation term
    ``u_c = -(D/M) 2 |v_des - m| c~`` when ``c~`` is Hoelder (``rho``), and ``sup|u_c|``.

    ``e`` by the L1 gain. For ``e_d = g_d * u_c`` (``int g_d = 0``) the deviation is frozen
    at ``t``: ``c~(t)`` times the response to the Lipschitz shape ``-(D/M) 2 |v_des - m|``
    (rate ``2 (D/M) |w| V``, through :func:`rate_gains`), plus ``int |g_d(r)| 2 (D/M) (V + m)
    rho sqrt(r) dr <= amp_d Gamma(3/2) / sigma^(3/2) ...``; for ``e_dd`` (``int g_dd = 0``)
    ``int |g_s(r)| |u_c(t - r) - u_c(t)| dr`` with the smooth kernel ``g_s`` of ``s^2/(.)``.
    The hold's factor ``1/(1 - kappa)`` on the rough parts. ``(0, 0, 0, 0)`` without a current
    deviation, ``None``-like ``inf`` without a Hoelder constant (then the caller bounds the
    term in the remainder instead)."""
    c, rho = loop.current_bound, loop.current_rate
    DM, V, m, w = loop.D / loop.M, loop.speed, abs(loop.current_mean), abs(loop.omega)
    sup_u = 2.0 * DM * (V + m) * c
    if c == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if not math.isfinite(rho):
        return math.inf, math.inf, math.inf, sup_u
    ge, gd, gdd = _sampled_gains(g, loop.h)
    fb = ge / g.G_e
    rd, rdd = rate_gains(g, loop.h)
    shape_rate = 2.0 * DM * w * V
    rough = 2.0 * DM * (V + m) * rho * math.gamma(1.5) / g.sigma ** 1.5
    drift = 2.0 * DM * w * V * c / g.sigma ** 2  # |v_des| changing under a bounded c~
    e = ge * sup_u
    ed = c * rd * shape_rate + fb * g.amp_d * rough
    edd = c * rdd * shape_rate + fb * g.amp_dd * (rough + drift)
    return e, min(ed, gd * sup_u), min(edd, gdd * sup_u), sup_u


def _known(loop: DofLoop, g: Gains, P: Periodic) -> tuple[float, float, float]:
    """The known parts' response bounds: ``q_P`` (``P.Q``) plus the current's deviation when it
    is handled apart (:func:`_current_response`, finite)."""
    C = _current_response(loop, g)
    if not math.isfinite(C[0]):
        return P.Q
    return (P.Q[0] + C[0], P.Q[1] + C[1], P.Q[2] + C[2])


def _known_linear_part(loop: DofLoop, grid: np.ndarray, thetas: np.ndarray, taus: np.ndarray,
                       sup: np.ndarray, L_theta: np.ndarray, d_theta: float,
                       d_tau: float) -> tuple[float, float, float]:
    """The linear part of ``p`` evaluated on the periodic response,
    ``q_P = (Dh/M) 2|v_des,k| e_P,d,k - (D/M) 2|v_des(t) - m| e_P,d(t)``: its certified sup
    (grid max + Lipschitz margin), the certified sup of its change within a step
    ``q_P(theta_k, tau) - q_P(theta_k, 0)`` and a Lipschitz constant in ``theta`` of its value
    at the samples ``q_P(theta_k, 0) = 2 c(theta_k) e_P,d,k`` with
    ``c = (Dh/M)|v_des| - (D/M)|v_des - m|`` (``|c| <= |delta| V + (D/M)|m|``, Lipschitz
    ``|delta| V + 2 (D/M) V [m != 0]``)."""
    vk, vt = _speed_grids(loop.A, loop.B, loop.omega, loop.current_mean, len(thetas),
                          loop.h, len(taus))
    DhM, DM = loop.Dh / loop.M, loop.D / loop.M
    q = 2.0 * DhM * vk * grid[:, :1, 1] - 2.0 * DM * vt * grid[:, :, 1]
    V, m = loop.speed, abs(loop.current_mean)
    # |d/dtheta|: |v| is V-Lipschitz in theta, e_d is L_theta[1]-Lipschitz
    Lt = 2.0 * DhM * (V * sup[1] + V * L_theta[1]) + 2.0 * DM * (V * sup[1] + (V + m) * L_theta[1])
    Ltau = 2.0 * DM * (abs(loop.omega) * V * sup[1] + (V + m) * sup[2])
    q_sup = float(np.max(np.abs(q)) + 0.5 * d_theta * Lt + 0.5 * d_tau * Ltau)
    qB = q - q[:, :1]
    # |qB| <= tau sup|dq/dtau| too (its grid bound carries the theta margin of q twice)
    qB_sup = min(float(np.max(np.abs(qB)) + d_theta * Lt + 0.5 * d_tau * Ltau),
                 loop.h * Ltau)
    dl = abs(loop.Dh - loop.D) / loop.M
    c_sup = dl * V + DM * m
    c_lip = dl * V + (2.0 * DM * V if m > 0 else 0.0)
    L_A = 2.0 * (c_lip * sup[1] + c_sup * L_theta[1])
    return q_sup, qB_sup, float(L_A)


# --------------------------------------------------------------- remainder, fixed point


@dataclass(frozen=True)
class _Poly:
    """``c0 + c1 W + c2 W^2``."""

    c0: float
    c1: float
    c2: float

    def __call__(self, W: float) -> float:
        return self.c0 + self.c1 * W + self.c2 * W * W


def _remainder_poly(loop: DofLoop, g: Gains, P: Periodic, H: tuple[float, float, float],
                    eps: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    split: str = "expansion") -> _Poly:
    """``F(W)``: the bound on ``|w| = |p - q_P + c_h|`` given ``sup|w| <= W``, with the
    remainder's ``e~_d <= H_d + eps_d + Q_d + G_d W`` and ``e~_dd <= H_dd + eps_dd + Q_dd +
    G_dd W`` (``H``: the transient's envelopes, ``eps``: history older than a window, ``Q``: the
    response to the known part ``q_P`` of ``p``, :func:`_known_part_response`).

    The quadratic remainders ``-(Dh/M) r_k + (D/M) r(t)`` are bounded two ways (each valid;
    the caller keeps the better fixed point): ``split = "expansion"``: ``(Dh/M) e_d,k^2 +
    (D/M) (|e_d| + c)^2``; ``split = "increment"``: ``|delta| e_d,k^2 + (D/M) |r(t) - r_k|``
    with ``|r(t) - r_k| <= Y (4 (|w| V h + |m|) + 2 (h sup|e_dd| + c))``, ``Y = sup|e_d| + c``
    (``r = R(x, y)`` has ``|dR/dx| <= 4|y|``, ``|dR/dy| <= 2|y|``)."""
    DhM, DM = loop.Dh / loop.M, loop.D / loop.M
    V, m, c = loop.speed, abs(loop.current_mean), loop.current_bound
    beta = 2.0 * (abs(loop.Dh - loop.D) / loop.M * V
                  + DM * (abs(loop.omega) * V * loop.h + m))
    gamma = 2.0 * DM * (V + m)
    # e~ = e~_q (the response to q_P, bounded by P.Q) + the response to the rest of w
    K = _known(loop, g, P)
    u0, u1 = H[1] + eps[1] + K[1], g.G_d  # e~_d
    v0, v1 = H[2] + eps[2] + K[2], g.G_dd  # e~_dd
    Pd, Pdd = P.sup[1], P.sup[2]
    # the current's deviation term: apart (in K) when it is Hoelder, else bounded here
    apart = c > 0 and math.isfinite(loop.current_rate)
    const = (0.0 if apart else 2.0 * DM * (V + m) * c) + loop.te_bound / loop.M
    # linear terms: beta e~_d + gamma h e~_dd + h (a e~_dd + b e~_d)
    lin0 = beta * u0 + gamma * loop.h * v0 + loop.h * (g.a * v0 + g.b * u0)
    lin1 = beta * u1 + gamma * loop.h * v1 + loop.h * (g.a * v1 + g.b * u1)
    if split == "expansion":
        # (Dh/M)(Pd + e~_d)^2 + (D/M)(Pd + c + e~_d)^2
        s1, s2 = Pd + u0, Pd + c + u0
        c0 = const + lin0 + DhM * s1 * s1 + DM * s2 * s2
        c1 = lin1 + 2.0 * (DhM * s1 + DM * s2) * u1
        c2 = (DhM + DM) * u1 * u1
        return _Poly(c0, c1, c2)
    dl = abs(loop.Dh - loop.D) / loop.M
    s1 = Pd + u0  # e_d <= s1 + u1 W
    y0 = s1 + c  # Y <= y0 + u1 W
    k0 = 4.0 * (abs(loop.omega) * V * loop.h + m) + 2.0 * c  # Y (k0 + 2 h e_dd)
    z0, z1 = 2.0 * loop.h * (Pdd + v0), 2.0 * loop.h * v1
    c0 = const + lin0 + dl * s1 * s1 + DM * y0 * (k0 + z0)
    c1 = lin1 + 2.0 * dl * s1 * u1 + DM * (u1 * (k0 + z0) + y0 * z1)
    c2 = dl * u1 * u1 + DM * u1 * z1
    return _Poly(c0, c1, c2)


SPLITS = ("expansion", "increment")


def _fixed_point(loop: DofLoop, g: Gains, P: Periodic, H: tuple[float, float, float]
                 ) -> tuple[float, float] | None:
    """The best certified ``(W-, W+)`` over the two bounds of the quadratic remainders."""
    roots = [r for r in (_smallest_root(_remainder_poly(loop, g, P, H, split=s))
                         for s in SPLITS) if r is not None]
    return min(roots) if roots else None


def _smallest_root(F: _Poly) -> tuple[float, float] | None:
    """``(W-, W+)`` of ``F(W) = W`` (``None``: no real root, the trapping fails), ``W-``
    found by iteration from 0 and certified by ``F(W-) <= W-``."""
    a1 = 1.0 - F.c1
    if a1 <= 0.0:
        return None
    if F.c2 == 0.0:
        root, big = F.c0 / a1, float("inf")
    else:
        disc = a1 * a1 - 4.0 * F.c0 * F.c2
        if disc < 0.0:
            return None
        sq = math.sqrt(disc)
        root = 2.0 * F.c0 / (a1 + sq)
        big = (a1 + sq) / (2.0 * F.c2)
    W = 0.0
    for _ in range(200):  # monotone iteration from below; stops at the smallest fixed point
        nxt = F(W)
        if nxt <= W * (1.0 + 1e-15):
            break
        W = nxt
    W = max(W, root) * (1.0 + 1e-12)
    if not F(W) <= W or not W < big:
        return None
    return W, big


@dataclass(frozen=True)
class DofBound:
    """The certified statement for one DOF (``status`` ``"certified"`` or ``"no certified
    bound"`` with ``reason``).

    ``ultimate`` ``(e, e_d)``: the bound on ``limsup |e|``, ``limsup |e_d|`` (a priori);
    ``tail`` ``(e, e_d)``: the bound on ``sup |e|, |e_d|`` for ``t >= t_tail`` (adds the
    transient from the state at ``t_s`` and the remainder's history, both tiny);
    ``periodic`` the sups of the periodic part; ``W`` the remainder's radius (ultimate, trapped);
    ``trapping`` the roots of ``F(W) = W`` from the state at ``t_s``."""

    dof: str
    status: str
    reason: str = ""
    ultimate: tuple[float, float] = (math.nan, math.nan)
    tail: tuple[float, float] = (math.nan, math.nan)
    periodic: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    remainder_e: tuple[float, float] = (math.nan, math.nan)  # tail parts of e~, e~_d
    W_ultimate: float = math.nan
    W_trapped: float = math.nan
    W_large_root: float = math.nan
    gains: Gains | None = None
    periodic_data: Periodic | None = None
    refinement_levels: int = 0

    @property
    def certified(self) -> bool:
        return self.status == "certified"

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dof": self.dof, "status": self.status, "reason": self.reason}
        if self.certified:
            P = self.periodic_data
            out.update({
                "ultimate_e": self.ultimate[0], "ultimate_e_dot": self.ultimate[1],
                "tail_e": self.tail[0], "tail_e_dot": self.tail[1],
                "periodic_sup_e": self.periodic[0], "periodic_sup_e_dot": self.periodic[1],
                "periodic_sup_e_ddot": self.periodic[2],
                "remainder_tail_e": self.remainder_e[0],
                "remainder_tail_e_dot": self.remainder_e[1],
                "W_ultimate": self.W_ultimate, "W_trapped": self.W_trapped,
                "W_large_root": self.W_large_root,
                "refinement_levels": self.refinement_levels,
                "gains": self.gains.to_json() if self.gains else None,
                "periodic_margin": P.margin if P else None,
                "harmonics": {"on_grid": P.n_modes, "bounded": P.n_bounded,
                              "coefficient_tail": P.coefficient_tail} if P else None,
            })
        return out



def certify_dof(loop: DofLoop, dof: str, z_start: tuple[float, float] | None,
                theta_start: float, t_span: float | None, *,
                periodic: Periodic | None = None, **grid: int) -> DofBound:
    """Certify one DOF (module docstring).

    ``z_start`` is ``(e, e_d)`` at the start of the statement ``t_s`` (phase
    ``theta_start = omega t_s``; ``None``: only the ultimate bound, no trapping from a state);
    ``t_span`` is ``t_tail - t_s`` (``None``: no tail bound)."""
    try:
        g = l1_gains(loop.a, loop.b)
        rho = schur_radius(loop.a, loop.b, loop.h)
        if rho >= 1.0:
            raise NoBound(f"the sampled loop is unstable at h = {loop.h:g} s (spectral radius "
                          f"{rho:.6g})")
        if _sampled_gains(g, loop.h)[0] == math.inf:
            raise NoBound(f"the hold's small-gain factor h (a G_dd + b G_d) >= 1 at h = "
                          f"{loop.h:g} s")
        P = periodic if periodic is not None else periodic_response(loop, g, **grid)
        ult = _fixed_point(loop, g, P, (0.0, 0.0, 0.0))
        if ult is None:
            raise NoBound("no small-gain fixed point (F(W) = W has no real root even without "
                          "a transient)")
        W_ult = ult[0]
        K = _known(loop, g, P)
        out = DofBound(dof=dof, status="certified", gains=g, periodic_data=P,
                       ultimate=(P.sup[0] + K[0] + g.G_e * W_ult,
                                 P.sup[1] + K[1] + g.G_d * W_ult),
                       periodic=(float(P.sup[0]), float(P.sup[1]), float(P.sup[2])),
                       W_ultimate=W_ult)
        if z_start is None:
            return replace(out, tail=out.ultimate,
                           remainder_e=(K[0] + g.G_e * W_ult, K[1] + g.G_d * W_ult))
        # the transient: z~(t_s) = z(t_s) - z_P(t_s)
        zp = P.value_at(theta_start)
        h0 = homogeneous_amplitudes(g, z_start[0] - zp[0], z_start[1] - zp[1])
        # the periodic value at t_s is on the grid (nearest phase): widen by the grid margin
        mg = _amp_margin(g, P)
        Hamp = (h0[0] + mg[0], h0[1] + mg[1], h0[2] + mg[2])
        # the response to q_P switched on at t_s: the boundary term of e_d = g_e * d/dt q_P
        # (and of e_dd = g_d * d/dt q_P), through the hold's factor
        kap = 1.0 - g.G_e / _sampled_gains(g, loop.h)[0]
        su_c = _current_response(loop, g)[3] if math.isfinite(loop.current_rate) else 0.0
        Hamp = (Hamp[0], Hamp[1] + g.amp_e * (P.q_sup + su_c) / (1 - kap),
                Hamp[2] + g.amp_d * (P.q_sup + su_c) / (1 - kap))
        trap = _fixed_point(loop, g, P, Hamp)
        if trap is None:
            raise NoBound("the trapping condition fails from the state at the start of the "
                          f"statement (e = {z_start[0]:.4g}, e_d = {z_start[1]:.4g}): F(W) = W "
                          "has no real root with the transient")
        W0, big = trap
        out = replace(out, W_trapped=W0, W_large_root=big)
        if t_span is None:
            return replace(out, tail=out.ultimate,
                           remainder_e=(K[0] + g.G_e * W_ult, K[1] + g.G_d * W_ult))
        return _tail_refinement(out, loop, g, P, Hamp, W0, t_span)
    except NoBound as exc:
        return DofBound(dof=dof, status="no certified bound", reason=str(exc))


def _amp_margin(g: Gains, P: Periodic) -> tuple[float, float, float]:
    """What the transient's amplitudes may grow by when ``z_P(t_s)`` is read off the grid (off
    by at most the grid's margins): the amplitudes are norms of a linear map of the initial
    state, so the worst case is at a vertex of the box of errors."""
    de, ded = float(P.margin[0]), float(P.margin[1])
    out = np.zeros(3)
    for se in (-1.0, 1.0):
        for sd in (-1.0, 1.0):
            out = np.maximum(out, homogeneous_amplitudes(g, se * de, sd * ded))
    return float(out[0]), float(out[1]), float(out[2])


#: Windows of the tail refinement, in time constants ``1 / sigma`` of the error dynamics (each
#: gives a valid bound; the smallest is kept).
WINDOW_DECAYS = (1.5, 3.0)


def _tail_refinement(out: DofBound, loop: DofLoop, g: Gains, P: Periodic,
                     Hamp: tuple[float, float, float], W0: float, t_span: float) -> DofBound:
    """The tightest of :func:`_windowed` over :data:`WINDOW_DECAYS`."""
    best = [_windowed(out, loop, g, P, Hamp, W0, t_span, w) for w in WINDOW_DECAYS]
    e_t = min(b.remainder_e[0] for b in best)
    ed_t = min(b.remainder_e[1] for b in best)
    return replace(best[0], tail=(P.sup[0] + e_t, P.sup[1] + ed_t), remainder_e=(e_t, ed_t))


def _windowed(out: DofBound, loop: DofLoop, g: Gains, P: Periodic,
              Hamp: tuple[float, float, float], W0: float, t_span: float,
              decays: float) -> DofBound:
    """Windowed refinement (one Picard step per window): with windows of
    ``T = decays / sigma``
    and ``tau_j = t_s + j T``, ``Z_{j+1} = min(Z_j, F_j(Z_j))`` bounds ``|w|`` on
    ``[tau_{j+1}, inf)``: the remainder's recent history (lags below ``T - h``) by ``Z_j`` and
    the L1 gains, its history at lags in ``[i T - h, (i+1) T - h)`` (times after
    ``tau_{j-i}``) by ``Z_{j-i}`` times the kernels' L1 tails (``W0``, the trapped radius,
    before ``tau_0``). The tail ``t >= t_s + t_span`` the same way from the last level."""
    h = loop.h
    T = max(decays / g.sigma, 4.0 * h)
    levels = max(int(t_span / T - 0.5), 0)
    Zs = [W0]
    geo = 1.0 / (1.0 - math.exp(-g.sigma * T))
    amps = {"e": g.amp_e, "d": g.amp_d, "dd": g.amp_dd}

    def env(t: float) -> tuple[float, float, float]:
        f = math.exp(-g.sigma * max(t, 0.0))
        return (Hamp[0] * f, Hamp[1] * f, Hamp[2] * f)

    q = math.exp(-g.sigma * T)
    S = 0.0  # S_j = sum_{i=1}^{j} q^(i-1) Z_{j-i}  (S_{j+1} = Z_j + q S_j)

    def history(j: int, lag0: float) -> tuple[float, float, float]:
        # sum_{i >= 1} tail(lag0 + (i - 1) T) Z_{j-i}, Z_{<0} = W0 (a geometric series)
        base = math.exp(-g.sigma * lag0) / g.sigma * (S + q ** j * W0 * geo)
        return (amps["e"] * base, amps["d"] * base, amps["dd"] * base)

    for j in range(levels):
        H = env((j + 1) * T - h)
        eps = history(j, T - h)
        Z = Zs[-1]
        Zs.append(min([Z] + [_remainder_poly(loop, g, P, H, eps, split=s)(Z)
                             for s in SPLITS]))
        S = Z + q * S
    Z = Zs[-1]
    r = t_span - levels * T
    H = env(t_span)
    hist = history(levels, r)
    K = _known(loop, g, P)
    e_t = H[0] + K[0] + g.G_e * Z + hist[0]
    ed_t = H[1] + K[1] + g.G_d * Z + hist[1]
    tail = (P.sup[0] + e_t, P.sup[1] + ed_t)
    return replace(out, tail=tail, remainder_e=(e_t, ed_t), refinement_levels=levels)


# ------------------------------------------------------------------- whole-loop statements


@dataclass(frozen=True)
class Statement:
    """A certified statement over the four DOFs: per DOF bounds and the bound on ``||zeta||``
    (``zeta = [e; e_d]``), or ``no certified bound`` with the reasons."""

    name: str
    dofs: list[DofBound]
    zeta_ultimate: float
    zeta_tail: float
    periodic_zeta: float
    seconds: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def certified(self) -> bool:
        return all(d.certified for d in self.dofs)

    @property
    def reasons(self) -> list[str]:
        return [f"{d.dof}: {d.reason}" for d in self.dofs if not d.certified]

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "status": "certified" if self.certified
                else "no certified bound", "reasons": self.reasons,
                "zeta_norm_ultimate": self.zeta_ultimate if self.certified else None,
                "zeta_norm_tail": self.zeta_tail if self.certified else None,
                "periodic_zeta_norm_sup": self.periodic_zeta if self.certified else None,
                "dofs": [d.to_json() for d in self.dofs], "seconds": self.seconds,
                **self.extra}


def _sq(P: Periodic) -> np.ndarray:
    """``e_P^2 + e_P,d^2`` on the grid (a constant reference: its max over the phase, shape
    (1, n_tau), which broadcasts against the others)."""
    sq = P.grid[..., 0] ** 2 + P.grid[..., 1] ** 2
    return sq.max(axis=0, keepdims=True) if len(P.thetas) <= 8 else sq


def _zeta_sup(bounds: Sequence[DofBound]) -> float:
    """Certified ``sup_{theta, tau} ||z_P||`` over the four DOFs (shared grid)."""
    sq = sum(_sq(b.periodic_data) for b in bounds if b.periodic_data is not None)
    margin = math.sqrt(sum(float(b.periodic_data.margin[0] ** 2 + b.periodic_data.margin[1] ** 2)
                           for b in bounds if b.periodic_data is not None))
    return float(np.sqrt(np.max(sq))) + margin


def _combine(name: str, bounds: list[DofBound], periodic_zeta: float, t0: float,
             extra: dict[str, Any] | None = None) -> Statement:
    if not all(b.certified for b in bounds):
        return Statement(name, bounds, math.nan, math.nan, math.nan, time.perf_counter() - t0,
                         extra or {})
    rem_ult = math.sqrt(sum((b.ultimate[0] - b.periodic[0]) ** 2
                            + (b.ultimate[1] - b.periodic[1]) ** 2 for b in bounds))
    rem_tail = math.sqrt(sum(b.remainder_e[0] ** 2 + b.remainder_e[1] ** 2 for b in bounds))
    return Statement(name, bounds, periodic_zeta + rem_ult, periodic_zeta + rem_tail,
                     periodic_zeta, time.perf_counter() - t0, extra or {})


@dataclass(frozen=True)
class Plant:
    """The true plant's diagonal mass ``M`` and damping ``D``: shape (4,) for one loop, (B, 4)
    for a batch of rows (:func:`simulate_fixed`)."""

    M: np.ndarray
    D: np.ndarray


@dataclass(frozen=True)
class Candidate:
    """The controller's model: the candidate's diagonal mass ``Mh`` and damping ``Dh``, shaped
    like :class:`Plant`'s."""

    Mh: np.ndarray
    Dh: np.ndarray


@dataclass(frozen=True)
class ControlLaw:
    """The computed-torque law's gains ``lambda1``, ``lambda2`` and the step ``h`` over which
    its force is held."""

    lambda1: float
    lambda2: float
    h: float


def dof_loops(plant: Plant, candidate: Candidate, law: ControlLaw, ref: Reference,
              dist: Disturbance) -> list[DofLoop]:
    """The four :class:`DofLoop` of a loop."""
    AB = ref.velocity_coefficients()
    M, D, Mh, Dh = plant.M, plant.D, candidate.Mh, candidate.Dh
    return [DofLoop(M=float(M[i]), D=float(D[i]), Mh=float(Mh[i]), Dh=float(Dh[i]),
                    lambda1=law.lambda1, lambda2=law.lambda2, h=law.h, A=float(AB[i, 0]),
                    B=float(AB[i, 1]), omega=ref.omega, te0=float(dist.te0[i]),
                    te_bound=float(dist.te_bound[i]), current_mean=float(dist.current_mean[i]),
                    current_bound=float(dist.current_bound[i]),
                    current_rate=float(dist.current_rate[i])) for i in range(4)]


Start = tuple[np.ndarray, float, float]  # (z = [e (4), e_d (4)], theta = omega t_s, t_tail - t_s)


def _certify_starts(lp: DofLoop, dof: str, i: int, starts: Sequence[Start],
                    latest_only: bool = False) -> DofBound:
    """One DOF from several starts of the statement: each start whose trapping condition holds
    gives a valid bound for ``t >= t_tail``, so their elementwise minimum is one (the periodic
    part is computed once). Without starts: the ultimate bound only. ``latest_only``: the
    latest start whose trapping condition holds (faster, for the box's grid)."""
    if not starts:
        return certify_dof(lp, dof, None, 0.0, None)
    first = None
    results: list[DofBound] = []
    for z, theta, span in (reversed(starts) if latest_only else starts):
        if latest_only and results:
            break
        b = certify_dof(lp, dof, (float(z[i]), float(z[4 + i])), theta, span,
                        periodic=None if first is None else first.periodic_data)
        if first is None and b.periodic_data is not None:
            first = b
        if b.certified:
            results.append(b)
    if not results:
        return b
    best = results[0]
    return replace(best, tail=(min(r.tail[0] for r in results), min(r.tail[1] for r in results)),
                   remainder_e=(min(r.remainder_e[0] for r in results),
                                min(r.remainder_e[1] for r in results)))


def certify_loop(loops: Sequence[DofLoop], starts: Sequence[Start],
                 name: str = "candidate in the loop") -> Statement:
    """Statement 1: per DOF and ``||zeta||`` for the loop ``loops`` from the states ``starts``
    (see :func:`_certify_starts`)."""
    t0 = time.perf_counter()
    bounds = [_certify_starts(lp, DOF[i], i, starts) for i, lp in enumerate(loops)]
    pz = _zeta_sup(bounds) if all(b.certified for b in bounds) else math.nan
    return _combine(name, bounds, pz, t0)


def box_statement(name: str, loops: Sequence[DofLoop], which: str,
                  box: Mapping[str, tuple[float, float]], starts: Sequence[Start],
                  n_grid: int = 3) -> Statement:
    """Statements 2 (``which = "candidate"``: ``Mh, Dh`` over the box) and 3 (``"plant"``:
    ``M, D`` over the box): per DOF the maximum of the certified bound over the damping's two
    endpoints and ``n_grid`` masses (the periodic part is affine in the damping); ``||zeta||``
    from the phase-wise maximum of the periodic parts over the grid points."""
    t0 = time.perf_counter()
    out: list[DofBound] = []
    sq = None
    margin2 = 0.0
    rem_ult2 = rem_tail2 = 0.0
    points: list[dict[str, float]] = []
    for i, lp in enumerate(loops):
        d = DOF[i]
        mlo, mhi = box[f"M{i + 1}{i + 1}"]
        dlo, dhi = box[f"D{i + 1}{i + 1}"]
        best: DofBound | None = None
        worst_sq = None
        marg = 0.0
        for m in np.linspace(mlo, mhi, n_grid):
            for dd in (dlo, dhi):
                trial = replace(lp, Mh=float(m), Dh=float(dd)) if which == "candidate" \
                    else replace(lp, M=float(m), D=float(dd))
                b = _certify_starts(trial, d, i, starts, latest_only=True)
                if not b.certified:
                    best = b
                    break
                P = b.periodic_data
                assert P is not None
                s = _sq(P)
                worst_sq = s if worst_sq is None else np.maximum(worst_sq, s)
                marg = max(marg, float(P.margin[0] ** 2 + P.margin[1] ** 2))
                if best is None or b.tail[0] > best.tail[0]:
                    best = b
                rem_u = (b.ultimate[0] - b.periodic[0]) ** 2 + (b.ultimate[1] - b.periodic[1]) ** 2
                rem_t = b.remainder_e[0] ** 2 + b.remainder_e[1] ** 2
                points.append({"dof": i, "M": float(m), "D": float(dd), "tail_e": b.tail[0],
                               "tail_e_dot": b.tail[1], "rem_u": rem_u, "rem_t": rem_t})
            if best is not None and not best.certified:
                break
        assert best is not None
        if best.certified:
            # the box's bound per DOF: the max over the grid of each component
            mine = [p for p in points if p["dof"] == i]
            best = replace(best, tail=(max(p["tail_e"] for p in mine),
                                       max(p["tail_e_dot"] for p in mine)))
            rem_ult2 += max(p["rem_u"] for p in mine)
            rem_tail2 += max(p["rem_t"] for p in mine)
            sq = worst_sq if sq is None else sq + worst_sq
            margin2 += marg
        out.append(best)
    if not all(b.certified for b in out):
        return Statement(name, out, math.nan, math.nan, math.nan, time.perf_counter() - t0)
    assert sq is not None
    pz = float(np.sqrt(np.max(sq))) + math.sqrt(margin2)
    return Statement(name, out, pz + math.sqrt(rem_ult2), pz + math.sqrt(rem_tail2), pz,
                     time.perf_counter() - t0,
                     {"grid": {"masses": n_grid, "dampings": 2,
                               "note": "max over the damping's endpoints (the periodic part is "
                                       "affine in it) and a grid of masses; between the masses "
                                       "of the grid the bound is not certified"}})


# ------------------------------------------------------------------------- cross-check


def cross_check(loop: DofLoop, n_theta: int = 4096) -> tuple[float, float]:
    """The closed-form peak-to-peak check of one DOF: ``e = h_e * u_ref`` and
    ``e_d = h_e * d/dt u_ref`` (continuous time, ``G_e`` the L1 norm of ``h_e``), then the
    hold: the held part ``u_h`` differs from its continuous value within a step by
    ``-u_h'(t_k) tau + O(tau^2)``: a held mean ``-u_h' h/2`` (through ``G_e``, and its rate
    ``h/2 sup|u_h''|`` for ``e_d``) plus a zero-mean sawtooth whose integral is at most
    ``h^2/8 sup|u_h'|`` (through ``G_d`` for ``e``, ``G_dd`` for ``e_d``); the held feedback
    by small gain on the slow response (:func:`rate_gains`); the linear remainder
    ``2 |delta| V |e_d|`` and the disturbance bounds on top.

    Returns ``(|e| bound, |e_d| bound)``; easy to audit by hand (sups of explicit trigonometric
    expressions on a grid of ``n_theta`` phases, with their Lipschitz margins)."""
    g = l1_gains(loop.a, loop.b)
    gam = _sampled_gains(g, loop.h)
    rd, _ = rate_gains(g, loop.h)
    fb = gam[0] / g.G_e  # 1 / (1 - kappa)
    th = np.arange(n_theta) * _TWO_PI / n_theta
    w = loop.omega
    A, B = loop.A, loop.B
    v = A * np.cos(th) + B * np.sin(th)
    vdot = w * (-A * np.sin(th) + B * np.cos(th))
    vddot = -w * w * v
    k, DM, DhM = loop.k, loop.D / loop.M, loop.Dh / loop.M
    m = loop.current_mean
    # continuous-time u_ref = (1 - k) a_des - (Dh/M) f(v) + (D/M) f(v - m) - T_E0/M
    u = (1 - k) * vdot - DhM * np.abs(v) * v + DM * np.abs(v - m) * (v - m) - loop.te0 / loop.M
    udot = (1 - k) * vddot - 2 * DhM * np.abs(v) * vdot + 2 * DM * np.abs(v - m) * vdot
    V, aw, DD = loop.speed, abs(w), DhM + DM
    # Lipschitz constants in theta: sup|d/dt u| / |w| and sup|d^2/dt^2 u| / |w| (closed form)
    Lu = abs(1 - k) * aw * V + 2 * DD * (V + abs(m)) * V
    Lud = abs(1 - k) * aw * aw * V + 2 * DD * aw * V * V + 2 * DD * (V + abs(m)) * aw * V
    dth = _TWO_PI / n_theta
    su = float(np.max(np.abs(u))) + 0.5 * dth * Lu
    sud = float(np.max(np.abs(udot))) + 0.5 * dth * Lud
    # the held part u_h = -k a_des - (Dh/M) f(v): sup of its first and second derivatives
    U1 = k * w * w * V + 2 * DhM * V * aw * V
    U2 = k * aw ** 3 * V + 4 * DhM * w * w * V * V
    h = loop.h
    hold_e = gam[0] * (0.5 * h * U1 + 0.5 * h * h * U2) + fb * g.G_d * h * h / 8 * U1
    hold_d = rd * 0.5 * h * U2 + gam[1] * h * h * U2 + fb * g.G_dd * h * h / 8 * U1
    dist = 2 * DM * (V + abs(m)) * loop.current_bound + loop.te_bound / loop.M
    # the held feedback on the slow response: c_h <= h (a sup|e_dd| + b sup|e_d|), solved with
    # e_d = g_e * u_dot and e_dd = g_d * u_dot (rate_gains)
    c_fb = loop.h * (g.a * g.G_d + g.b * g.G_e) * fb * sud
    e_b = g.G_e * (su + c_fb) + hold_e + gam[0] * dist
    ed_b = rd * sud + hold_d + gam[1] * dist
    lin = 2 * abs(loop.Dh - loop.D) / loop.M * V * ed_b
    return e_b + gam[0] * lin, ed_b + gam[1] * lin


# ------------------------------------------------------------- the loop, simulated fast


@dataclass(frozen=True)
class FixedRun:
    """What :func:`simulate_fixed` simulates: until ``stop_time`` from ``(eta0, eta_d0)`` at
    ``t = start h``, recording from ``record_from``, with ``n_int`` RK4 steps per
    communication step."""

    stop_time: float
    eta0: np.ndarray
    eta_d0: np.ndarray
    start: int = 0
    record_from: float = 0.0
    n_int: int = 1


def simulate_fixed(plant: Plant, candidate: Candidate, law: ControlLaw, ref: Reference,
                   run: FixedRun, *, te: np.ndarray | None = None,
                   current: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The loop with one fixed candidate per row, for a batch of rows (``plant`` and
    ``candidate`` of shape (B, 4)): the computed torque at each ``t_k = k h`` held over the
    step, the plant integrated with ``run.n_int`` RK4 steps per communication step (the plant
    core's scheme).

    The run starts at ``t = run.start h`` from ``(run.eta0, run.eta_d0)``; ``te`` (4,) is a
    constant disturbance, ``current`` (4,) a constant current (the damping acts on
    ``eta_d - current``, the plant core's ``|v - c| (v - c)``). Returns ``(t, e, e_d)`` for
    ``t >= run.record_from`` (``e``, ``e_d`` of shape (N, B, 4))."""
    lambda1, lambda2, h = law.lambda1, law.lambda2, law.h
    stop_time, eta0, eta_d0 = run.stop_time, run.eta0, run.eta_d0
    n_int, record_from, start = run.n_int, run.record_from, run.start
    M, D, Mh, Dh = (np.atleast_2d(np.asarray(x, dtype=float))
                    for x in (plant.M, plant.D, candidate.Mh, candidate.Dh))
    nb = M.shape[0]
    eta = np.broadcast_to(np.asarray(eta0, dtype=float), (nb, 4)).copy()
    vel = np.broadcast_to(np.asarray(eta_d0, dtype=float), (nb, 4)).copy()
    te_ = np.zeros(4) if te is None else np.asarray(te, dtype=float)
    vc = np.zeros(4) if current is None else np.asarray(current, dtype=float)
    n_steps = int(round(stop_time / h))
    k0 = int(math.ceil(record_from / h - 1e-9))
    ts, es, eds = [], [], []
    dm = D / M
    hi = h / n_int
    h2, h6 = 0.5 * hi, hi / 6.0
    R, w = ref.radius, ref.omega
    for k in range(start, n_steps + 1):
        t = k * h
        s, c = math.sin(w * t), math.cos(w * t)
        pos_d = np.array([ref.x_center + R * s, ref.y_center + R * c, ref.depth, ref.heading])
        vel_d = np.array([R * w * c, -R * w * s, 0.0, 0.0])
        acc_d = np.array([-R * w * w * s, -R * w * w * c, 0.0, 0.0])
        e = pos_d - eta
        ed = vel_d - vel
        if k >= k0:
            ts.append(t)
            es.append(e)
            eds.append(ed)
        if k == n_steps:
            break
        T = Mh * (acc_d + lambda1 * ed + lambda2 * e) + Dh * np.abs(vel) * vel
        fm = (T + te_) / M
        p, v = eta, vel
        for _ in range(n_int):
            r1 = v - vc
            a1 = fm - dm * np.abs(r1) * r1
            v2 = v + h2 * a1
            r2 = v2 - vc
            a2 = fm - dm * np.abs(r2) * r2
            v3 = v + h2 * a2
            r3 = v3 - vc
            a3 = fm - dm * np.abs(r3) * r3
            v4 = v + hi * a3
            r4 = v4 - vc
            a4 = fm - dm * np.abs(r4) * r4
            p = p + h6 * (v + 2.0 * (v2 + v3) + v4)
            v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
        eta, vel = p, v
    return np.array(ts), np.array(es), np.array(eds)
