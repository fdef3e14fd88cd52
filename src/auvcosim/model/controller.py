"""The computed-torque law of the paper's eq. 10 and 13, for one or many parameter vectors.

``T = Mh (eta_des_dd + L1 e_d + L2 e) + Dh |eta_d| eta_d`` with ``e = eta_des - eta``. With the
true parameters and no disturbance the tracking error obeys ``e_dd + L1 e_d + L2 e = 0``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["computed_torque", "error_poles"]


def computed_torque(Mh: ArrayLike, Dh: ArrayLike, lambda1: float, lambda2: float, eta: np.ndarray,
                    eta_d: np.ndarray, eta_des: np.ndarray, eta_des_d: np.ndarray,
                    eta_des_dd: np.ndarray) -> np.ndarray:
    """Force/torque (4,) for parameters ``Mh, Dh`` of shape (4,) (or (n, 4) for n candidates)."""
    e = eta_des - eta
    e_d = eta_des_d - eta_d
    T: np.ndarray = np.asarray(Mh) * (eta_des_dd + lambda1 * e_d + lambda2 * e) \
        + np.asarray(Dh) * np.abs(eta_d) * eta_d
    return T


def error_poles(lambda1: float, lambda2: float) -> np.ndarray:
    """Roots of ``s^2 + L1 s + L2``: the error poles of the exact computed-torque loop."""
    return np.asarray(np.roots([1.0, lambda1, lambda2]))
