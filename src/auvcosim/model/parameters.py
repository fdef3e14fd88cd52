"""Nominal plant values, candidate bounds and the controller's working parameters.

Symbols follow the paper (Rasul and Mukherjee, "Data-Driven Approach for Parameter Estimation
and Control of an Autonomous Underwater Vehicle", JEMS 2024) and Fossen's SNAME notation:
``eta = [x, y, z, psi]``, ``M = diag(M11, M22, M33, M44)``, ``D = diag(D11, D22, D33, D44)``.

* ``M11..M33`` are masses including added mass [kg]; ``M44`` is the yaw inertia [kg m^2].
* ``D11..D33`` are quadratic damping coefficients [N s^2/m^2] (regressor ``|eta_d| eta_d`` of
  the paper's eq. 36); ``D44`` is in [N m s^2/rad^2]. The paper's tables say "kg/s", which does
  not fit the quadratic regressor it uses.

Nominal values and bounds are the paper's Tables 1 and 2 (nominal values from Sahu and
Subudhi 2014, the paper's ref. [31]).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .errors import ParameterError

__all__ = [
    "PARAMETER_ORDER",
    "M_COLUMNS",
    "D_COLUMNS",
    "NOMINAL",
    "BOUNDS",
    "UNITS",
    "PAPER_ESTIMATES",
    "SUPERVISOR_DEFAULTS",
    "PAPER_COST",
    "ParameterError",
    "finite_float",
    "check_finite",
    "vector",
]

#: Order of the parameter vector phi = [phi_1 .. phi_8] of the paper's eq. 36, and of the
#: columns of a bank CSV file.
PARAMETER_ORDER: tuple[str, ...] = ("M11", "D11", "M22", "D22", "M33", "D33", "M44", "D44")

#: Columns of the mass and damping parameters in a ``PARAMETER_ORDER`` vector or bank row.
M_COLUMNS: tuple[int, ...] = tuple(PARAMETER_ORDER.index(f"M{i}{i}") for i in range(1, 5))
D_COLUMNS: tuple[int, ...] = tuple(PARAMETER_ORDER.index(f"D{i}{i}") for i in range(1, 5))

#: Nominal plant parameters (paper's Tables 1 and 2).
NOMINAL: dict[str, float] = {
    "M11": 100.0,
    "M22": 109.0,
    "M33": 125.0,
    "M44": 28.8,
    "D11": 10.0,
    "D22": 400.18,
    "D33": 10.0,
    "D44": 1.8,
}

#: Candidate bounds (min, max) of the paper's Tables 1 and 2.
BOUNDS: dict[str, tuple[float, float]] = {
    "M11": (90.0, 110.0),
    "M22": (100.0, 120.0),
    "M33": (115.0, 135.0),
    "M44": (20.0, 40.0),
    "D11": (1.0, 20.0),
    "D22": (390.0, 410.0),
    "D33": (1.0, 20.0),
    "D44": (1.0, 3.0),
}

UNITS: dict[str, str] = {
    "M11": "kg",
    "M22": "kg",
    "M33": "kg",
    "M44": "kg.m2",
    "D11": "N.s2/m2",
    "D22": "N.s2/m2",
    "D33": "N.s2/m2",
    "D44": "N.m.s2",
}

#: The estimates the paper reports (Tables 1 and 2), for comparison only.
PAPER_ESTIMATES: dict[str, float] = {
    "M11": 98.04,
    "M22": 116.8,
    "M33": 127.2,
    "M44": 21.93,
    "D11": 3.5,
    "D22": 393.5,
    "D33": 18.84,
    "D44": 2.95,
}

#: Working defaults of the supervisor. Gains are the paper's (Lambda1 = 25, Lambda2 = 625).
#: The paper gives no alpha, rho or hysteresis constant; alpha = 1e-8 (the value the paper's
#: published set-up is known to use) makes the control-energy term dominate the cost and picks a
#: poor candidate, so the working default is alpha = 1e-14 (see ARCHITECTURE.md).
SUPERVISOR_DEFAULTS: dict[str, float] = {
    "Lambda1": 25.0,
    "Lambda2": 625.0,
    "alpha": 1e-14,
    "rho": 1.0,
    "hysteresis": 0.05,
}

#: The paper's own cost weighting, kept as an alternative parameter set.
PAPER_COST: dict[str, float] = {"alpha": 1e-8, "rho": 1.0}


def finite_float(value: object) -> float:
    """``value`` as a finite float; ``ValueError`` saying why not (the one number check that
    parameters, settings and the Lyapunov weight share)."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{value!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{v} is not finite")
    return v


def check_finite(name: str, value: float) -> float:
    """Return ``value`` as float, or raise :class:`ParameterError` naming ``name``."""
    try:
        return finite_float(value)
    except ValueError as exc:
        raise ParameterError(f"parameter {name}: {exc}") from None


def vector(values: Mapping[str, float], prefix: str) -> np.ndarray:
    """The 4-vector ``[values[prefix+'11'], .. prefix+'44']`` (e.g. prefix 'M' or 'D')."""
    return np.array([values[f"{prefix}{i}{i}"] for i in range(1, 5)], dtype=float)
