"""The reference trajectory of the paper's eq. 37: a circle at constant depth and heading.

``x_des = xc + R sin(w t)``, ``y_des = yc + R cos(w t)``, ``z_des = depth``, ``psi_des = heading``.
The paper prints psi_des garbled; we use pi/3 (the fraction legible in it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .core import Core
from .variables import TRAJECTORY

__all__ = ["circle", "Trajectory"]


def circle(t: ArrayLike, radius: float = 10.0, omega: float = 1.0, x_center: float = 0.0,
           y_center: float = 0.0, depth: float = 10.0, heading: float = np.pi / 3
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(eta_des, eta_des_dot, eta_des_ddot)``, each shape (4,) or (4, len(t)) for array t."""
    t = np.asarray(t, dtype=float)
    s, c = np.sin(omega * t), np.cos(omega * t)
    zero = np.zeros_like(t)
    pos = np.array([x_center + radius * s, y_center + radius * c, depth + zero, heading + zero])
    vel = np.array([radius * omega * c, -radius * omega * s, zero, zero])
    acc = np.array([-radius * omega**2 * s, -radius * omega**2 * c, zero, zero])
    return pos, vel, acc


class Trajectory(Core):
    """Reference generator core: no inputs; outputs ``eta_des``, its first and second derivative."""

    interface = TRAJECTORY

    def _configure(self, p: dict[str, Any]) -> None:
        self.shape = {k: p[k] for k in ("radius", "omega", "x_center", "y_center", "depth",
                                        "heading")}

    def _reset_state(self) -> None:
        pass

    def _evaluate(self) -> np.ndarray:
        s = self.shape
        w, r = s["omega"], s["radius"]
        sin, cos = math.sin(w * self.time), math.cos(w * self.time)
        # the scalar form of circle(): x, y, z, psi; their rates; their accelerations
        return np.array([
            s["x_center"] + r * sin, s["y_center"] + r * cos, s["depth"], s["heading"],
            r * w * cos, -r * w * sin, 0.0, 0.0,
            -r * w * w * sin, -r * w * w * cos, 0.0, 0.0,
        ])

    def _step(self, t: float, h: float) -> None:
        pass
