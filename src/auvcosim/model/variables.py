"""The one declaration of every FMU variable.

The FMU wrappers (``fmu_src/``), the SSD connectors, the native engine and the tests all read
these tables, so a variable is named, typed and documented exactly once.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .parameters import BOUNDS, NOMINAL, PARAMETER_ORDER, SUPERVISOR_DEFAULTS, UNITS, finite_float

__all__ = [
    "Variable",
    "Interface",
    "DOF",
    "NEVER",
    "PLANT",
    "SUPERVISOR",
    "TRAJECTORY",
    "INTERFACES",
    "COMPONENT_MODELS",
    "coerce",
    "base_unit",
]

#: Degrees of freedom, in the order of eta.
DOF: tuple[str, ...] = ("x", "y", "z", "psi")
_POS_UNIT = {"x": "m", "y": "m", "z": "m", "psi": "rad"}
_VEL_UNIT = {"x": "m/s", "y": "m/s", "z": "m/s", "psi": "rad/s"}
_ACC_UNIT = {"x": "m/s2", "y": "m/s2", "z": "m/s2", "psi": "rad/s2"}
_FORCE_UNIT = {"x": "N", "y": "N", "z": "N", "psi": "N.m"}


@dataclass(frozen=True)
class Variable:
    """One FMI 2.0 scalar variable.

    ``causality`` is ``input``, ``output`` or ``parameter``; ``type`` is ``Real``, ``Integer``
    or ``String``. Parameters are ``fixed``; Integer outputs ``discrete``; other Reals
    ``continuous``.
    """

    name: str
    causality: str
    type: str = "Real"
    start: float | int | str | None = None
    unit: str = ""
    description: str = ""

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        if self.type != "Real":
            return "discrete"
        return "continuous"


@dataclass(frozen=True)
class Interface:
    """All variables of one FMU, by causality, in a fixed order."""

    model: str
    description: str
    variables: tuple[Variable, ...]
    #: True if some output depends directly on an input at the same instant.
    feedthrough: bool = False

    def _of(self, causality: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality == causality)

    @property
    def inputs(self) -> tuple[Variable, ...]:
        return self._of("input")

    @property
    def outputs(self) -> tuple[Variable, ...]:
        return self._of("output")

    @property
    def parameters(self) -> tuple[Variable, ...]:
        return self._of("parameter")

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.outputs)

    def defaults(self) -> dict[str, object]:
        """Parameter name -> start value."""
        return {v.name: v.start for v in self.parameters}

    def __getitem__(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


_BASE_FACTORS = {
    "1": {}, "m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}
_BASE_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def base_unit(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit written like ``N.s2/m2`` (factors joined by ``.``, an
    integer exponent after the symbol, at most one ``/``)."""
    exps: dict[str, int] = {}
    num, _, den = unit.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        for factor in filter(None, part.split(".")):
            m = re.fullmatch(r"([A-Za-z]+|1)(-?\d+)?", factor)
            if m is None or m.group(1) not in _BASE_FACTORS:
                raise ValueError(f"unit {unit!r}: unknown factor {factor!r} (known: "
                                 f"{', '.join(_BASE_FACTORS)})")
            power = sign * int(m.group(2) or 1)
            for base, e in _BASE_FACTORS[m.group(1)].items():
                exps[base] = exps.get(base, 0) + e * power
    return {b: exps[b] for b in _BASE_ORDER if exps.get(b)}


def coerce(type_name: str, value: object) -> float | int | bool | str:
    """``value`` (a string from ``--set`` or an SSV, or a number) as an FMI scalar of
    ``type_name`` (Real, Integer, Enumeration, Boolean, String); ``ValueError`` if it is not."""
    if type_name == "String":
        return str(value)
    if type_name == "Boolean":
        if isinstance(value, str):
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"{value!r} is not a Boolean")
            return value.lower() in ("true", "1")
        if value not in (0, 1):
            raise ValueError(f"{value!r} is not a Boolean")
        return bool(value)
    if type_name not in ("Real", "Integer", "Enumeration"):
        raise ValueError(f"variables of type {type_name} are not supported")
    try:
        x = finite_float(value)
    except ValueError as exc:
        raise ValueError(f"{value!r} is not a finite {type_name}: {exc}") from None
    if type_name == "Real":
        return x
    if not x.is_integer():
        raise ValueError(f"{value!r} is not an {type_name}")
    return int(x)


def _signals(causality: str, suffix: str, units: dict[str, str], what: str) -> list[Variable]:
    return [
        Variable(f"{d}{suffix}", causality, start=0.0, unit=units[d], description=f"{what} {d}")
        for d in DOF
    ]


def _measured(causality: str, prefix: str = "") -> list[Variable]:
    return (
        _signals(causality, "", _POS_UNIT, f"{prefix}position")
        + _signals(causality, "_dot", _VEL_UNIT, f"{prefix}velocity")
        + _signals(causality, "_ddot", _ACC_UNIT, f"{prefix}acceleration")
    )


def _reference(causality: str) -> list[Variable]:
    return (
        _signals(causality, "_des", _POS_UNIT, "desired position")
        + _signals(causality, "_des_dot", _VEL_UNIT, "desired velocity")
        + _signals(causality, "_des_ddot", _ACC_UNIT, "desired acceleration")
    )


def _forces(causality: str, prefix: str, what: str, suffix: str = "") -> list[Variable]:
    return [
        Variable(f"{prefix}{d}{suffix}", causality, start=0.0, unit=_FORCE_UNIT[d],
                 description=f"{what} {d}")
        for d in DOF
    ]


_ETA0 = {"x": 1.0, "y": 1.0, "z": 0.5, "psi": 0.1}

#: ``change_time`` of a plant that never changes (any negative time means never).
NEVER = -1.0

PLANT = Interface(
    model="AuvPlant",
    description="4-DOF AUV M eta_dd + D |eta_d| eta_d = T + T_E (paper eq. 4, 35, 36), RK4",
    variables=tuple(
        _forces("input", "T", "control force/torque along")
        + _forces("input", "TE", "environmental disturbance along")
        + _measured("output")
        + _forces("output", "T", "control force/torque held over the last step along",
                  suffix="_applied")
        + [
            Variable(p, "parameter", start=NOMINAL[p], unit=UNITS[p], description=f"plant {p}")
            for p in PARAMETER_ORDER
        ]
        + [
            Variable(f"{d}0", "parameter", start=_ETA0[d], unit=_POS_UNIT[d],
                     description=f"initial {d}")
            for d in DOF
        ]
        + [
            Variable(f"{d}_dot0", "parameter", start=0.0, unit=_VEL_UNIT[d],
                     description=f"initial {d} velocity")
            for d in DOF
        ]
        + [Variable("h_int", "parameter", start=1e-3, unit="s",
                    description="internal RK4 step (each communication step is split into "
                                "ceil(h/h_int) equal RK4 steps)")]
        + [Variable("change_time", "parameter", start=NEVER, unit="s",
                    description="time at which M11..D44 step to M11_after..D44_after "
                                "(negative: never, the default)")]
        + [
            Variable(f"{p}_after", "parameter", start=NOMINAL[p], unit=UNITS[p],
                     description=f"plant {p} from change_time on")
            for p in PARAMETER_ORDER
        ]
    ),
    feedthrough=False,
)

SUPERVISOR = Interface(
    model="UnfalsifiedSupervisor",
    description="Unfalsified supervisor: computed-torque bank (eq. 13), fictitious reference "
                "(eq. 20), cost (eq. 31), hysteresis switching",
    variables=tuple(
        _measured("input", "measured ")
        + _reference("input")
        + _forces("input", "T", "force/torque applied at the plant over the last interval "
                                "(measured; paired with the acceleration at its end) along",
                  suffix="_applied")
        + _forces("output", "T", "commanded force/torque along")
        + [Variable("selected", "output", type="Integer", start=0,
                    description="0-based index (bank row) of the candidate in the loop")]
        + [
            Variable(f"{p}_hat", "output", start=NOMINAL[p], unit=UNITS[p],
                     description=f"estimate of {p} (selected candidate)")
            for p in PARAMETER_ORDER
        ]
        + [
            Variable("J_selected", "output", start=0.0, description="cost eq. 31 of the selected"),
            Variable("J_min", "output", start=0.0, description="smallest cost in the bank"),
            Variable("n_switches", "output", type="Integer", start=0,
                     description="switches since the start"),
            Variable("e_fict_selected", "output", start=0.0, unit="m",
                     description="norm of the selected candidate's fictitious error r - eta"),
        ]
        + [
            Variable(f"selected_{d}", "output", type="Integer", start=0,
                     description=f"bank row whose (M, D) of DOF {d} is in the loop (-1: a "
                                 "continuous candidate, continuous = 1)")
            for d in DOF
        ]
        + [
            Variable("n_candidates", "parameter", type="Integer", start=20,
                     description="bank size when drawn from the bounds"),
            Variable("seed", "parameter", type="Integer", start=1,
                     description="random seed of the bank draw (numpy default_rng)"),
            Variable("measured_force", "parameter", type="Integer", start=1,
                     description="1: the fictitious references are driven by the measured "
                                 "force T*_applied (right under any master algorithm); 0: by "
                                 "this supervisor's own last output (right only when the plant "
                                 "receives it unchanged, e.g. Gauss-Seidel)"),
            Variable("bank_file", "parameter", type="String", start="",
                     description="CSV M11,D11,M22,D22,M33,D33,M44,D44 one candidate a row; "
                                 "overrides n_candidates/seed when set"),
        ]
        + [
            Variable(f"{p}_{end}", "parameter", start=BOUNDS[p][i], unit=UNITS[p],
                     description=f"{end} bound of candidate {p}")
            for p in PARAMETER_ORDER
            for i, end in enumerate(("min", "max"))
        ]
        + [
            Variable("Lambda1", "parameter", start=SUPERVISOR_DEFAULTS["Lambda1"], unit="1/s",
                     description="error-dynamics gain on e_d"),
            Variable("Lambda2", "parameter", start=SUPERVISOR_DEFAULTS["Lambda2"], unit="1/s2",
                     description="error-dynamics gain on e"),
            Variable("alpha", "parameter", start=SUPERVISOR_DEFAULTS["alpha"],
                     description="weight of int |T|^2 in the cost (eq. 31)"),
            Variable("rho", "parameter", start=SUPERVISOR_DEFAULTS["rho"],
                     description="regularisation of the cost's denominator (eq. 31)"),
            Variable("hysteresis", "parameter", start=SUPERVISOR_DEFAULTS["hysteresis"],
                     description="switch only when J_current > (1 + hysteresis) min J"),
            Variable("selection", "parameter", type="Integer", start=0,
                     description="0: joint (the paper: one bank row for all DOFs, output "
                                 "selected); 1: per DOF (each DOF's cost ranks its own (M, D), "
                                 "outputs selected_x..selected_psi)"),
            Variable("forgetting", "parameter", start=0.0, unit="1/s",
                     description="fading memory of the cost integrals of eq. 31: weight "
                                 "exp(-forgetting (t - s)); 0: none (the paper)"),
            Variable("cost_form", "parameter", type="Integer", start=0,
                     description="0: each candidate's own integrals (the paper); 1: per DOF the "
                                 "4x4 Gram matrix of [F[T], F[|v|v], -F[eta_dd], eta], from "
                                 "which any candidate's cost follows"),
            Variable("refine_period", "parameter", start=0.0, unit="s",
                     description="every refine_period the worst refine_fraction of the bank is "
                                 "redrawn around the best (needs cost_form = 1); 0: never"),
            Variable("refine_fraction", "parameter", start=0.25,
                     description="fraction of the bank replaced at each refinement"),
            Variable("continuous", "parameter", type="Integer", start=0,
                     description="1: the challenger is the minimiser of the cost over the box "
                                 "of bounds, per DOF (needs cost_form = 1); 0: the bank's best"),
        ]
    ),
    feedthrough=True,
)

TRAJECTORY = Interface(
    model="ReferenceTrajectory",
    description="Paper's eq. 37: x = xc + R sin(w t), y = yc + R cos(w t), z = depth, "
                "psi = heading (pi/3; garbled in the paper)",
    variables=tuple(
        _reference("output")
        + [
            Variable("radius", "parameter", start=10.0, unit="m", description="circle radius R"),
            Variable("omega", "parameter", start=1.0, unit="rad/s", description="angular rate w"),
            Variable("x_center", "parameter", start=0.0, unit="m", description="circle centre x"),
            Variable("y_center", "parameter", start=0.0, unit="m", description="circle centre y"),
            Variable("depth", "parameter", start=10.0, unit="m", description="desired z"),
            Variable("heading", "parameter", start=math.pi / 3, unit="rad",
                     description="desired psi"),
        ]
    ),
    feedthrough=False,
)

INTERFACES: dict[str, Interface] = {i.model: i for i in (PLANT, SUPERVISOR, TRAJECTORY)}

#: Component name in the SSD -> FMU model name (the interface contract).
COMPONENT_MODELS: dict[str, str] = {
    "plant": PLANT.model,
    "supervisor": SUPERVISOR.model,
    "trajectory": TRAJECTORY.model,
}
