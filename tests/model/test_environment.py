"""The Environment core: the JONSWAP spectrum and its moments, the wave forces through their
transfer functions, and the Gauss-Markov current, against formulas written out here and scipy.

References are independent of the code: the JONSWAP formula of DNV-RP-C205 (section 3.5.5)
typed in again below and integrated with ``scipy.integrate.quad``; the Pierson-Moskowitz
closed form (gamma = 1); the force spectra ``|H(w)|^2 S(w)`` with ``H`` from linear deep-water
kinematics; the Ornstein-Uhlenbeck process's moments.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from auvcosim.model.environment import Environment, jonswap
from auvcosim.model.parameters import ParameterError

G = 9.81


def _dnv(w: float, Hs: float, Tp: float, gamma: float) -> float:
    """JONSWAP as DNV-RP-C205 prints it, normalisation A = 1 - 0.287 ln(gamma) included."""
    wp = 2 * math.pi / Tp
    sigma = 0.07 if w <= wp else 0.09
    pm = 5 / 16 * Hs**2 * wp**4 * w**-5 * math.exp(-1.25 * (wp / w) ** 4)
    return (1 - 0.287 * math.log(gamma)) * pm * gamma ** math.exp(
        -0.5 * ((w - wp) / (sigma * wp)) ** 2)


@pytest.mark.parametrize(("Hs", "Tp", "gamma"), [(2.5, 8.0, 3.3), (1.0, 5.0, 1.0),
                                                 (4.0, 12.0, 7.0)])
def test_the_spectrum_is_jonswap_with_m0_equal_to_hs_squared_over_16(Hs, Tp, gamma):
    wp = 2 * math.pi / Tp
    m0 = sum(quad(lambda w: float(jonswap(np.array([w]), Hs, Tp, gamma)[0]), a, b,
                  limit=200)[0] for a, b in ((0, wp), (wp, 3 * wp), (3 * wp, np.inf)))
    assert m0 == pytest.approx(Hs**2 / 16, rel=1e-6)
    w = np.linspace(0.3, 6.0, 200) * wp
    ours = jonswap(w, Hs, Tp, gamma)
    dnv = np.array([_dnv(x, Hs, Tp, gamma) for x in w])
    ratio = ours / dnv  # the same shape; only the normalisation differs (DNV's is approximate)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
    assert ratio[0] == pytest.approx(1.0, abs=0.03 if gamma > 1 else 1e-12)


def _series(params: dict, stop: float, h: float, position=(0.0, 0.0, 0.0)) -> np.ndarray:
    env = Environment(params)
    env.set_inputs(slice(None), list(position))
    out = [env.outputs().copy()]
    for k in range(int(round(stop / h))):
        env.do_step(k * h, h)
        out.append(env.outputs().copy())
    return np.array(out)


WAVES = {"Hs": 2.5, "Tp": 8.0, "gamma": 3.3, "n_waves": 200, "seed": 4}
BAND = (0.5, 5.0)


def _spectrum(Hs: float = 2.5, Tp: float = 8.0, gamma: float = 3.3):
    """The DNV formula renormalised here (quad over 0..inf) so that ``m0 = Hs^2 / 16``."""
    wp = 2 * math.pi / Tp
    m0 = sum(quad(lambda w: _dnv(w, Hs, Tp, gamma), a, b, limit=200)[0]
             for a, b in ((1e-9, wp), (wp, 3 * wp), (3 * wp, np.inf)))
    scale = Hs**2 / 16 / m0
    return lambda w: scale * _dnv(w, Hs, Tp, gamma)


def _band_moment(f, Tp: float = 8.0) -> float:
    """``int f(w) S(w) dw`` over the sampled band ``[0.5, 5] w_p``."""
    wp = 2 * math.pi / Tp
    S = _spectrum(Tp=Tp)
    return quad(lambda w: f(w) * S(w), BAND[0] * wp, BAND[1] * wp, points=[wp], limit=200)[0]


def test_the_elevation_has_the_spectrum_s_moments():
    """Time averages over 2000 s of the sampled sea: the variance of the elevation is
    ``m0 = Hs^2 / 16`` (less the 0.2 % outside the band) and that of its rate is ``m2``."""
    h = 0.05
    y = _series(WAVES, 2000.0, h)
    zeta = y[:, 7]
    m0 = _band_moment(lambda w: 1.0)
    assert m0 == pytest.approx(2.5**2 / 16, rel=5e-3)  # the band holds nearly all of it
    assert np.mean(zeta) == pytest.approx(0.0, abs=0.02)
    assert np.var(zeta) == pytest.approx(m0, rel=0.04)
    rate = np.diff(zeta) / h
    assert np.var(rate) == pytest.approx(_band_moment(lambda w: w**2), rel=0.05)


@pytest.mark.parametrize("depth", [0.0, 5.0])
def test_the_wave_forces_have_the_spectra_of_their_transfer_functions(depth):
    """At a fixed point the forces filter the elevation: ``H_x = Mw11 cos(b) w^2 e^{-w^2 z /
    g}``, ``H_z = Mw33 w^2 e^{-w^2 z / g}``, so ``var TE = int |H|^2 S dw``; ``TE_y`` is
    ``TE_x Mw22 tan(b) / Mw11``; no yaw moment."""
    b = 0.6
    params = {**WAVES, "wave_direction": b, "Mw11": 100.0, "Mw22": 150.0, "Mw33": 125.0}
    y = _series(params, 2000.0, 0.05, position=(3.0, -2.0, depth))
    TEx, TEy, TEz, TEpsi = y[:, 3], y[:, 4], y[:, 5], y[:, 6]

    def gain(w: float) -> float:
        return w**4 * math.exp(-2 * w**2 * depth / G)

    assert np.var(TEx) == pytest.approx(100.0**2 * math.cos(b) ** 2 * _band_moment(gain),
                                        rel=0.05)
    assert np.var(TEz) == pytest.approx(125.0**2 * _band_moment(gain), rel=0.05)
    np.testing.assert_allclose(TEy, TEx * 150.0 * math.tan(b) / 100.0, rtol=1e-12, atol=1e-9)
    assert not TEpsi.any()


def test_the_waves_move_with_the_vehicle_s_position():
    """One component: the phase is ``w t - k (x cos b + y sin b) + p``, so moving by a wave
    length along the direction gives the same elevation; half of one, its negative."""
    params = {"Hs": 1.0, "Tp": 6.0, "n_waves": 1, "wave_band_min": 0.999, "wave_band_max": 1.001,
              "wave_direction": 0.3}
    env = Environment(params)
    k = env.waves.k[0]
    lam = 2 * math.pi / k
    along = np.array([math.cos(0.3), math.sin(0.3)])
    values = []
    for shift in (0.0, lam, lam / 2):
        env.set_inputs(slice(None), [*(along * shift + [1.0, 2.0]), 4.0])
        values.append(env.outputs()[7])
    assert values[1] == pytest.approx(values[0], abs=1e-9)
    assert values[2] == pytest.approx(-values[0], abs=1e-9)
    assert k == pytest.approx(env.waves.omega[0] ** 2 / G, rel=1e-15)  # deep water


def test_under_a_crest_the_water_accelerates_down_and_not_along():
    """Airy kinematics of one component: where the elevation peaks (``zeta = a``) the water
    particle is at the top of its orbit, so its acceleration is ``w^2 a e^{-k z}`` downwards
    (z is positive down) and zero horizontally; a quarter period later it is horizontal."""
    z = 4.0
    env = Environment({"Hs": 1.0, "Tp": 6.0, "n_waves": 1, "wave_band_min": 0.999,
                       "wave_band_max": 1.001, "Mw11": 1.0, "Mw33": 1.0})
    w, a, p = env.waves.omega[0], env.waves.a[0], env.waves.phase[0]
    env.set_inputs(slice(None), [0.0, 0.0, z])
    amp = w**2 * a * math.exp(-w**2 / G * z)
    env.time = (2 * math.pi - p) / w  # theta = 0: a crest at x = 0
    y = env.outputs()
    assert y[7] == pytest.approx(a, rel=1e-12)
    assert (y[3], y[5]) == (pytest.approx(0.0, abs=1e-12 * amp), pytest.approx(amp, rel=1e-12))
    env.time += math.pi / (2 * w)  # theta = pi / 2: the elevation falls to zero
    env.set_inputs(slice(None), [0.0, 0.0, z])  # (the outputs are re-evaluated)
    y = env.outputs()
    assert (y[3], y[5]) == (pytest.approx(-amp, rel=1e-12), pytest.approx(0.0, abs=1e-12 * amp))


def test_no_waves_give_no_force():
    y = _series({"Hs": 0.0}, 1.0, 0.01, position=(1.0, 2.0, 3.0))
    assert not y[:, 3:].any()


@pytest.mark.parametrize("h", [0.01, 0.5])
def test_the_current_is_the_ornstein_uhlenbeck_process_sampled_exactly(h):
    """Stationary mean and standard deviation, and the one-step regression
    ``v_{k+1} - m = phi (v_k - m) + noise`` with ``phi = exp(-h / tau)`` and noise of standard
    deviation ``sigma sqrt(1 - phi^2)``: exact at any step (the two steps agree)."""
    mean, sigma, tau = np.array([0.5, -0.2, 0.1]), 0.1, 2.0
    params = {"vc_x_mean": 0.5, "vc_y_mean": -0.2, "vc_z_mean": 0.1, "current_sigma": sigma,
              "current_tau": tau, "seed": 9}
    n = 40000
    y = _series(params, n * h, h)
    vc = y[:, :3]
    phi = math.exp(-h / tau)
    x0, x1 = vc[:-1] - mean, vc[1:] - mean
    fitted = (x0 * x1).sum(0) / (x0 * x0).sum(0)
    np.testing.assert_allclose(fitted, phi, atol=5 * math.sqrt((1 - phi**2) / n))
    resid = x1 - phi * x0
    np.testing.assert_allclose(resid.std(0), sigma * math.sqrt(1 - phi**2), rtol=0.02)
    ess = n * (1 - phi) / (1 + phi)  # effective sample size of a correlated mean
    np.testing.assert_allclose(vc.mean(0), mean, atol=5 * sigma / math.sqrt(ess))
    np.testing.assert_allclose(vc.std(0), sigma, rtol=10 / math.sqrt(ess))


def test_a_current_without_variance_is_constant_and_reproducible():
    y = _series({"vc_x_mean": 0.7, "current_sigma": 0.0}, 2.0, 0.01)
    np.testing.assert_array_equal(y[:, 0], 0.7)
    a = _series({"current_sigma": 0.2, "seed": 3}, 1.0, 0.01)
    b = _series({"current_sigma": 0.2, "seed": 3}, 1.0, 0.01)
    c = _series({"current_sigma": 0.2, "seed": 4}, 1.0, 0.01)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize(("name", "value"), [("Hs", -1.0), ("Tp", 0.0), ("gamma", 0.5),
                                             ("n_waves", 0), ("current_tau", 0.0),
                                             ("current_sigma", -0.1), ("wave_band_min", 6.0),
                                             ("Mw22", 0.0), ("seed", -1)])
def test_bad_parameters_name_themselves(name, value):
    with pytest.raises(ParameterError, match=name):
        Environment({name: value})
