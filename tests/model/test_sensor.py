"""The Sensor core: noise statistics, quantisation, the exact delay, dropouts that hold, and
``T*_applied`` delayed with the acceleration; against what each operation means, sample by
sample, with statistical bounds from the normal and binomial distributions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvcosim.model.parameters import ParameterError
from auvcosim.model.sensor import Sensor
from auvcosim.model.variables import SENSOR

CHANNELS = SENSOR.output_names  # x .. psi_ddot, then Tx_applied .. Tpsi_applied
N = len(CHANNELS)


def _truth(k: int) -> np.ndarray:
    """A deterministic, non-repeating input sequence: every channel different at every k."""
    i = np.arange(N)
    return np.sin(0.37 * k * (i + 1) + i) * (i + 1) + 0.01 * k


def _run(params: dict, n: int, inputs=_truth, reads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(inputs, outputs) of ``n`` samples; the outputs are read ``reads`` times per sample."""
    sensor = Sensor(params)
    u_all, y_all = [], []
    for k in range(n):
        u = inputs(k)
        sensor.set_inputs(slice(None), u)
        for _ in range(reads):
            y = sensor.outputs().copy()
        u_all.append(u)
        y_all.append(y)
        sensor.do_step(k * 1e-3, 1e-3)
    return np.array(u_all), np.array(y_all)


def test_an_ideal_sensor_passes_everything_through_exactly():
    u, y = _run({}, 200)
    np.testing.assert_array_equal(y, u)


def test_the_noise_is_gaussian_white_with_the_given_sigma():
    """Constant inputs, 20000 samples: per channel mean 0 and standard deviation sigma within
    5 standard errors, no lag-1 correlation, no correlation between channels; the applied
    force has none."""
    sig = {c: 0.01 * (i + 1) for i, c in enumerate(CHANNELS[:12])}
    n = 20000
    u, y = _run({f"sigma_{c}": s for c, s in sig.items()}, n, inputs=lambda k: np.ones(N))
    noise = y[:, :12] - 1.0
    s = np.array(list(sig.values()))
    np.testing.assert_allclose(noise.mean(0), 0.0, atol=5 * (s / math.sqrt(n)).max())
    np.testing.assert_allclose(noise.std(0), s, rtol=5 / math.sqrt(2 * n))
    z = noise / s
    lag1 = (z[1:] * z[:-1]).mean(0)
    assert np.all(np.abs(lag1) < 5 / math.sqrt(n))
    corr = np.corrcoef(z.T) - np.eye(12)
    assert np.all(np.abs(corr) < 5 / math.sqrt(n))
    np.testing.assert_array_equal(y[:, 12:], 1.0)  # T*_applied: no noise


def test_quantisation_rounds_to_the_nearest_multiple():
    q = {f"quantum_{c}": 0.1 * (i + 1) for i, c in enumerate(CHANNELS[:12])}
    u, y = _run(q, 500)
    steps = np.array(list(q.values()))
    ratio = y[:, :12] / steps
    np.testing.assert_allclose(ratio, np.round(ratio), atol=1e-9)  # multiples of the quantum
    assert np.all(np.abs(y[:, :12] - u[:, :12]) <= steps / 2 + 1e-12)  # the nearest one
    np.testing.assert_array_equal(y[:, 12:], u[:, 12:])


@pytest.mark.parametrize("delays", [(0, 3, 1), (5, 0, 2), (2, 2, 0)])
def test_the_delay_is_exact_in_samples_and_the_force_goes_with_the_acceleration(delays):
    """``y(k) = u(k - d)`` for ``k >= d`` and ``u(0)`` before, per group; ``T*_applied`` has
    the acceleration's delay."""
    params = dict(zip(("delay_position", "delay_velocity", "delay_acceleration"), delays,
                      strict=True))
    u, y = _run(params, 60)
    group = [0] * 4 + [1] * 4 + [2] * 4 + [2] * 4
    for i, g in enumerate(group):
        d = delays[g]
        expected = np.concatenate([np.repeat(u[:1, i], d), u[: len(u) - d, i]])
        np.testing.assert_array_equal(y[:, i], expected, err_msg=CHANNELS[i])


def test_dropouts_hold_the_last_value_at_the_given_rate():
    """A lost sample repeats the group's previous output (all four channels together); the
    fraction lost is p within 5 binomial standard errors; other groups are untouched."""
    n, p = 20000, 0.2
    u, y = _run({"dropout_velocity": p}, n)
    vel = slice(4, 8)
    lost = np.all(y[1:, vel] == y[:-1, vel], axis=1) & np.any(y[1:, vel] != u[1:, vel], axis=1)
    fresh = np.all(y[1:, vel] == u[1:, vel], axis=1)
    assert np.all(lost | fresh)  # every sample is either held or fresh, as a whole group
    assert lost.mean() == pytest.approx(p, abs=5 * math.sqrt(p * (1 - p) / n))
    np.testing.assert_array_equal(y[0], u[0])  # sample 0 is never lost
    others = [i for i in range(N) if i not in range(4, 8)]
    np.testing.assert_array_equal(y[:, others], u[:, others])


def test_reading_the_outputs_does_not_consume_the_random_stream():
    params = {"sigma_x": 0.1, "dropout_acceleration": 0.3, "seed": 8}
    _, once = _run(params, 300)
    _, thrice = _run(params, 300, reads=3)
    np.testing.assert_array_equal(once, thrice)
    _, other = _run({**params, "seed": 9}, 300)
    assert not np.array_equal(once, other)


def test_state_round_trip_continues_the_same_stream():
    s = Sensor({"sigma_y": 0.1, "delay_position": 2, "dropout_velocity": 0.5})
    for k in range(10):
        s.set_inputs(slice(None), _truth(k))
        s.do_step(k * 1e-3, 1e-3)
    state = s.get_state()

    def rest() -> list:
        out = []
        for k in range(10, 30):
            s.set_inputs(slice(None), _truth(k))
            out.append(s.outputs().copy())
            s.do_step(k * 1e-3, 1e-3)
        return out

    first = rest()
    s.set_state(state)
    np.testing.assert_array_equal(rest(), first)


@pytest.mark.parametrize(("name", "value"), [("sigma_x", -1.0), ("quantum_psi_ddot", -0.1),
                                             ("delay_velocity", -1), ("delay_position", 1.5),
                                             ("dropout_acceleration", 1.0), ("seed", -2)])
def test_bad_parameters_name_themselves(name, value):
    with pytest.raises(ParameterError, match=name):
        Sensor({name: value})
