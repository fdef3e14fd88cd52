"""The vehicle's sensors between the plant and the controller (the ``Sensor`` FMU).

The paper's controller reads ``Upsilon = [eta, eta_d, eta_dd]`` (eq. 20) exactly; a vehicle
reads a navigation solution (position, heading), a DVL (velocity) and an IMU (acceleration).
The accelerations drive every candidate's fictitious reference, so their noise reaches the
cost directly. This core takes the plant's outputs (inputs ``x_true .. Tpsi_applied_true``) and
gives them under the plant's names (``x .. Tpsi_applied``) to the controller, so it drops in
between the two in an SSD (FMI 2.0 wants every variable name of an FMU unique, hence the
suffix on the inputs).

At each communication point ``k`` (a *sample*; ``h`` is the sensor's step) and for each of the
three groups ``g`` (position ``x y z psi``, velocity ``*_dot``, acceleration ``*_ddot``) and
each channel ``c`` of the group, with true input ``u_c(k)``:

1. noise and quantisation: ``z_c(k) = Q_c(u_c(k) + sigma_c n_c(k))``, ``n_c(k)`` standard
   normal, ``Q_c(v) = q_c floor(v / q_c + 1/2)`` (round half up to a multiple of the quantum
   ``q_c = quantum_c``; ``q_c = 0``: no quantisation);
2. delay: ``d_g = delay_g`` samples, ``m_c(k) = z_c(k - d_g)``; before ``d_g`` samples exist the
   first one is repeated, ``m_c(k) = z_c(0)``;
3. dropout: with probability ``p_g = dropout_g`` the group's sample is lost (one Bernoulli draw
   per group and sample: a lost packet), and every output of the group holds its last value,
   ``y_c(k) = y_c(k - 1)``; else ``y_c(k) = m_c(k)``. Sample 0 is never lost.

The applied force ``T*_applied`` is the plant's own record of its thrust, not a measurement of
the vehicle's motion: it gets no noise, no quantisation and no dropout, but it is delayed with
the acceleration (``d_acceleration`` samples), so the pair ``{T, eta_dd}`` the supervisor
filters stays aligned in time. With equal delays on velocity and acceleration (and no noise)
the true candidate's fictitious error stays zero: the whole fictitious reference is only late.

Random draws per sample, from ``default_rng(seed)``: 12 standard normals (channel order of the
outputs), then 3 uniforms in [0, 1) for the dropouts (position, velocity, acceleration; lost
when ``u < p_g``), drawn at every sample whatever the sigmas and probabilities. The draws of
sample ``k`` are made when sample ``k - 1`` is committed, so reading the outputs any number of
times does not change them. Outputs depend directly on the inputs (with zero delay).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .core import Core, Seeded
from .rules import MAX_DELAY
from .variables import SENSOR, SENSOR_GROUPS

__all__ = ["quantise", "Sensor", "MAX_DELAY"]
_N = sum(len(c) for c in SENSOR_GROUPS.values())  # measured channels (12)


def quantise(v: float, q: float) -> float:
    """``q floor(v / q + 1/2)``: ``v`` rounded half up to a multiple of ``q`` (``q = 0``: ``v``)."""
    if q == 0.0:
        return v
    return q * math.floor(v / q + 0.5)


class Sensor(Seeded, Core):
    """Sensor core: inputs and outputs are the plant's measured outputs (eta, eta_d, eta_dd
    and ``T*_applied``), in the plant's order."""

    interface = SENSOR
    _state_fields = ("ring", "y_prev", "k", "draws", "rng_state")

    def _configure(self, p: dict[str, Any]) -> None:
        channels = [c for chans in SENSOR_GROUPS.values() for c in chans]
        self.sigma = [p[f"sigma_{c}"] for c in channels]
        self.quantum = [p[f"quantum_{c}"] for c in channels]
        self.delay = [p[f"delay_{g}"] for g in SENSOR_GROUPS]
        self.dropout = [p[f"dropout_{g}"] for g in SENSOR_GROUPS]
        self.seed = p["seed"]
        # per output: its group (0..2); T*_applied goes with the acceleration (2)
        self._group = [i // 4 for i in range(_N)] + [2, 2, 2, 2]
        self._depth = max(max(self.delay), 1)  # rows of the ring of past samples

    def _reset_state(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        #: the last ``max(delay)`` samples ``z`` (noisy, quantised; 16 channels) as a ring:
        #: ``z(j)`` is row ``j % rows``
        self.ring = np.zeros((self._depth, len(self.interface.outputs)))
        self.y_prev = np.zeros(len(self.interface.outputs))
        self.k = 0
        self.draws = self._draw()

    def _draw(self) -> tuple[float, ...]:
        """The draws of the next sample: 12 normals, then 3 uniforms (module docstring)."""
        return tuple(self._rng.standard_normal(_N).tolist() + self._rng.random(3).tolist())

    def _sample(self) -> tuple[float, ...]:
        """``z(k)``: this sample's inputs with noise and quantisation (``T*_applied`` as is)."""
        u = self.u.tolist()
        n = self.draws
        z = [quantise(u[i] + s * n[i], q) if s or q else u[i]
             for i, (s, q) in enumerate(zip(self.sigma, self.quantum, strict=True))]
        return tuple(z + u[_N:])

    def _measure(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``(z(k), y(k))``: this sample and the outputs (delayed; held where dropped)."""
        z = self._sample()
        k, ring, n, rows = self.k, self.ring, self.draws, self._depth
        delayed = []
        for d in self.delay:
            if d == 0:
                delayed.append(z)
            elif k >= d:
                delayed.append(tuple(ring[(k - d) % rows].tolist()))
            else:  # z(0), the first sample (k = 0: this one)
                delayed.append(tuple(ring[0].tolist()) if k else z)
        lost = [k > 0 and n[_N + g] < prob for g, prob in enumerate(self.dropout)]
        y_prev = self.y_prev.tolist()
        y = tuple(y_prev[i] if lost[g] else delayed[g][i] for i, g in enumerate(self._group))
        return z, y

    def _evaluate(self) -> np.ndarray:
        return np.array(self._measure()[1])

    def _step(self, t: float, h: float) -> None:
        z, y = self._measure()
        if any(self.delay):
            self.ring[self.k % self._depth] = z
        self.y_prev = np.array(y)
        self.k += 1
        self.draws = self._draw()

