"""The sea state: a water current and first-order wave forces (the ``Environment`` FMU).

The paper tests one calm case; its model has the disturbance ``T_E`` (eq. 4) and the text names
waves and currents as what an AUV meets. This core makes both, for the plant's inputs
``vc_x vc_y vc_z`` and ``TEx .. TEpsi``. Frame: the plant's inertial frame, z positive down
(the trajectory's depth is ``z = 10`` m); ``h`` is the communication step, ``t_k = t0 + k h``.

Current: first-order Gauss-Markov (Ornstein-Uhlenbeck) per axis
-----------------------------------------------------------------
``dv_c = -(v_c - m) / tau dt + sigma sqrt(2 / tau) dW``, with mean ``m = vc_*_mean``,
stationary standard deviation ``sigma = current_sigma`` and correlation time
``tau = current_tau`` (the first-order Gauss-Markov current of Fossen 2011, *Handbook of Marine
Craft Hydrodynamics and Motion Control*, chapter "Environmental forces and moments"). It is
sampled exactly at the communication points (the OU transition is Gaussian; Gillespie 1996,
Phys. Rev. E 54, 2084):

    v_c(t_{k+1}) = m + phi (v_c(t_k) - m) + sigma sqrt(1 - phi^2) xi_k,   phi = exp(-h / tau),

``xi_k`` standard normal (3 per step, x y z order), ``v_c(t0) = m + sigma xi_0`` (stationary
from the start); the output is held over each step. ``sigma = 0`` gives the constant current
``m``. The current is uniform in space.

Waves: long-crested JONSWAP sea, linear (Airy) deep-water kinematics
--------------------------------------------------------------------
The elevation is a sum of ``N = n_waves`` sinusoids (the random-phase method)

    zeta(t, x, y) = sum_j a_j cos(theta_j),  theta_j = w_j t - k_j (x cos b + y sin b) + p_j,

with ``b = wave_direction`` (the direction the waves travel towards), deep-water dispersion
``k_j = w_j^2 / g`` (g = 9.81 m/s^2), phases ``p_j`` uniform in [0, 2 pi), and frequencies
stratified over the band ``[w_lo, w_hi] = [wave_band_min, wave_band_max] * w_p``: ``N`` equal
bins of width ``dw``, ``w_j`` uniform in bin j (no repetition period), amplitude
``a_j = sqrt(2 S(w_j) dw)``. The draws come from ``default_rng([seed, 1])``: N uniforms for the
frequencies, then N for the phases. ``S`` is the JONSWAP spectrum (Hasselmann et al. 1973, in
the Hs-Tp form of DNV-RP-C205, section 3.5.5):

    S(w) = A (5/16) Hs^2 w_p^4 w^-5 exp(-5/4 (w_p / w)^4) gamma^r,
    r = exp(-(w - w_p)^2 / (2 s^2 w_p^2)),  s = 0.07 (w <= w_p), 0.09 (w > w_p),  w_p = 2 pi / Tp,

where the normalisation ``A`` is computed (not DNV's approximation ``1 - 0.287 ln gamma``) so
that ``m0 = int S dw = Hs^2 / 16`` exactly (:func:`jonswap_normalisation`).

Force model: a small body in long waves
---------------------------------------
The vehicle (about 0.1 m^3 and 1 m across) is small against the wave lengths of a sea state
(``2 pi g / w_p^2`` = 100 m at Tp = 8 s), so its first-order wave excitation is that of a body in
the undisturbed flow's acceleration ``a_w`` (the long-wavelength approximation: Froude-Krylov
force ``rho V a_w`` plus the diffraction force ``A a_w``; Faltinsen 1990, *Sea Loads on Ships
and Offshore Structures*, chapters 2-3; the inertia term of Morison et al. 1950):

    TEx = Mw11 cos(b) a_h,  TEy = Mw22 sin(b) a_h,  TEz = Mw33 a_v,  TEpsi = 0,
    a_h = -sum_j w_j^2 a_j e^{-k_j z} sin(theta_j),  a_v = sum_j w_j^2 a_j e^{-k_j z} cos(theta_j),

at the vehicle's position (inputs ``x, y, z``; ``z`` is clipped at 0, the mean surface, above
which the linear kinematics do not apply). ``Mw_ii = rho V + A_ii``: for the neutrally buoyant
vehicle (``m = rho V``) that is the plant's ``M_ii`` (mass plus added mass), the default. The
fluid acceleration is uniform over a small body, so it exerts no first-order yaw moment:
``TEpsi = 0`` (a moment comes with the next order in ``k L``, left out). Evaluated at a fixed
point the forces are linear filters of the elevation with the transfer functions

    H_x(w) = Mw11 cos(b) w^2 e^{-w^2 z / g},  H_y(w) = Mw22 sin(b) w^2 e^{-w^2 z / g},
    H_z(w) = Mw33 w^2 e^{-w^2 z / g},

so their spectra are ``|H(w)|^2 S(w)``. At a moving vehicle the phase ``k_j x`` adds the
encounter-frequency shift. Second-order (drift) forces and wave-current interaction are left
out. The sums run over j in ascending order (for a C twin: the same terms, the same order).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from .core import Core, Seeded
from .variables import ENVIRONMENT

__all__ = ["G", "jonswap_shape", "jonswap_normalisation", "jonswap", "WaveComponents",
           "draw_waves", "ou_step", "Environment"]

#: Gravity [m/s^2] of the dispersion relation.
G = 9.81


def jonswap_shape(omega: np.ndarray, Tp: float, gamma: float) -> np.ndarray:
    """The JONSWAP spectrum for ``Hs = 1`` m without the normalisation ``A`` [m^2 s]."""
    omega = np.asarray(omega, dtype=float)
    wp = 2.0 * math.pi / Tp
    out = np.zeros_like(omega)
    pos = omega > 0.0
    w = omega[pos]
    s = np.where(w <= wp, 0.07, 0.09)
    r = np.exp(-((w - wp) ** 2) / (2.0 * s**2 * wp**2))
    out[pos] = 5.0 / 16.0 * wp**4 * w**-5.0 * np.exp(-1.25 * (wp / w) ** 4) * gamma**r
    return out


@functools.lru_cache(maxsize=64)
def jonswap_normalisation(gamma: float, n: int = 200_000) -> float:
    """``A`` such that ``int_0^inf S dw = Hs^2 / 16``.

    With ``x = w / w_p`` and ``u = exp(-5/4 x^-4)`` (so ``du = 5 x^-5 exp(-5/4 x^-4) dx``) the
    unnormalised ``m0`` is ``Hs^2 / 16 * int_0^1 gamma^r(x(u)) du``: a smooth integrand on
    (0, 1), integrated with the midpoint rule on ``n`` points (``A = 1`` for ``gamma = 1``).
    """
    u = (np.arange(n) + 0.5) / n
    x = (-1.25 / np.log(u)) ** 0.25
    s = np.where(x <= 1.0, 0.07, 0.09)
    r = np.exp(-((x - 1.0) ** 2) / (2.0 * s**2))
    return 1.0 / float(np.mean(gamma**r))


def jonswap(omega: np.ndarray, Hs: float, Tp: float, gamma: float) -> np.ndarray:
    """The normalised JONSWAP spectrum ``S(w)`` [m^2 s] (module docstring)."""
    spectrum: np.ndarray = Hs**2 * jonswap_normalisation(gamma) * jonswap_shape(omega, Tp, gamma)
    return spectrum


class WaveComponents:
    """The sinusoids of a sea state: frequencies ``omega``, wave numbers ``k``, amplitudes
    ``a`` and phases ``phase`` (each (N,)), and the direction ``beta``."""

    def __init__(self, omega: np.ndarray, a: np.ndarray, phase: np.ndarray, beta: float):
        self.omega, self.a, self.phase, self.beta = omega, a, phase, beta
        self.k = omega**2 / G
        self.w2a = omega**2 * a  # acceleration amplitude at the surface
        self.cos_b, self.sin_b = math.cos(beta), math.sin(beta)

    def theta(self, t: float, x: float, y: float) -> np.ndarray:
        """Phases ``w_j t - k_j (x cos b + y sin b) + p_j``."""
        th: np.ndarray = self.omega * t - self.k * (x * self.cos_b + y * self.sin_b) + self.phase
        return th

    def elevation(self, t: float, x: float, y: float) -> float:
        return float(self.a @ np.cos(self.theta(t, x, y)))

    def acceleration(self, t: float, x: float, y: float, z: float) -> tuple[float, float]:
        """``(a_h, a_v)``: horizontal (along the direction) and downward fluid acceleration."""
        th = self.theta(t, x, y)
        amp = self.w2a * np.exp(-self.k * max(z, 0.0))
        return -float(amp @ np.sin(th)), float(amp @ np.cos(th))


def draw_waves(Hs: float, Tp: float, gamma: float, n: int, band: tuple[float, float],
               beta: float, seed: int) -> WaveComponents:
    """The ``n`` sinusoids of the module docstring (``Hs = 0``: none)."""
    if Hs == 0.0:
        empty = np.zeros(0)
        return WaveComponents(empty, empty, empty, beta)
    wp = 2.0 * math.pi / Tp
    lo, hi = band[0] * wp, band[1] * wp
    dw = (hi - lo) / n
    rng = np.random.default_rng([seed, 1])
    omega = lo + (np.arange(n) + rng.random(n)) * dw
    phase = 2.0 * math.pi * rng.random(n)
    a = np.sqrt(2.0 * jonswap(omega, Hs, Tp, gamma) * dw)
    return WaveComponents(omega, a, phase, beta)


def ou_step(v: np.ndarray, mean: np.ndarray, sigma: float, tau: float, h: float,
            xi: np.ndarray) -> np.ndarray:
    """Exact step ``h`` of the Ornstein-Uhlenbeck current (module docstring), noise ``xi``."""
    phi = math.exp(-h / tau)
    out: np.ndarray = mean + phi * (v - mean) + sigma * math.sqrt(1.0 - phi * phi) * xi
    return out


class Environment(Seeded, Core):
    """Environment core. Inputs: the vehicle's position ``x, y, z``; outputs: the current
    ``vc_x, vc_y, vc_z``, the wave forces ``TEx .. TEpsi`` and the elevation ``zeta`` at the
    vehicle. The forces depend directly on the position (direct feedthrough)."""

    interface = ENVIRONMENT
    _state_fields = ("vc", "rng_state")

    def _configure(self, p: dict[str, Any]) -> None:
        self.vc_mean = np.array([p[f"vc_{d}_mean"] for d in ("x", "y", "z")])
        self.sigma = p["current_sigma"]
        self.tau = p["current_tau"]
        self.seed = p["seed"]
        self.Mw = [p[f"Mw{i}{i}"] for i in (1, 2, 3)]
        self.waves = draw_waves(p["Hs"], p["Tp"], p["gamma"], p["n_waves"],
                                (p["wave_band_min"], p["wave_band_max"]), p["wave_direction"],
                                self.seed)

    def _reset_state(self) -> None:
        self._rng = np.random.default_rng([self.seed, 2])
        self.vc = self.vc_mean + self.sigma * self._rng.standard_normal(3)


    def _evaluate(self) -> np.ndarray:
        x, y, z = self.u.tolist()
        w = self.waves
        if len(w.omega):
            a_h, a_v = w.acceleration(self.time, x, y, z)
            zeta = w.elevation(self.time, x, y)
        else:
            a_h = a_v = zeta = 0.0
        forces = [self.Mw[0] * w.cos_b * a_h, self.Mw[1] * w.sin_b * a_h, self.Mw[2] * a_v, 0.0]
        return np.array(self.vc.tolist() + forces + [zeta])

    def _step(self, t: float, h: float) -> None:
        xi = self._rng.standard_normal(3)
        self.vc = ou_step(self.vc, self.vc_mean, self.sigma, self.tau, h, xi)

