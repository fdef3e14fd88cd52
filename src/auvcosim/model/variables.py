"""The one declaration of every FMU variable.

The FMU wrappers (``fmu_src/``), the SSD connectors, the native engine and the tests all read
these tables, so a variable is named, typed and documented exactly once.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, replace

from .parameters import BOUNDS, NOMINAL, PARAMETER_ORDER, SUPERVISOR_DEFAULTS, UNITS, finite_float

__all__ = [
    "Variable",
    "Interface",
    "DOF",
    "NEVER",
    "PLANT",
    "SUPERVISOR",
    "TRAJECTORY",
    "ENVIRONMENT",
    "SENSOR",
    "ADAPTIVE_CONTROLLER",
    "ADAPTIVE_DEFAULTS",
    "SENSOR_GROUPS",
    "CURRENT_DOF",
    "INTERFACES",
    "COMPONENT_MODELS",
    "ROLE_MODELS",
    "FMI_INTEGER",
    "fmi_type_error",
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
    #: For a feedthrough model: each output's inputs at the same instant (ModelStructure).
    dependencies: Mapping[str, tuple[str, ...]] | None = None

    def output_dependencies(self) -> dict[str, tuple[str, ...]]:
        """Output name -> the inputs it depends on at the same instant (none without
        feedthrough); ``ValueError`` if the declaration is incomplete or names a stranger."""
        if not self.feedthrough:
            return {name: () for name in self.output_names}
        deps = dict(self.dependencies or {})
        if set(deps) != set(self.output_names):
            raise ValueError(f"{self.model}: feedthrough declared without the dependencies of "
                             f"{sorted(set(self.output_names) - set(deps))}")
        strangers = {n for ds in deps.values() for n in ds} - set(self.input_names)
        if strangers:
            raise ValueError(f"{self.model}: dependencies name unknown inputs {sorted(strangers)}")
        return {name: deps[name] for name in self.output_names}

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


#: The range of an FMI 2.0 Integer (and Enumeration): ``fmi2Integer`` is a 32-bit ``int``.
FMI_INTEGER: tuple[int, int] = (-2**31, 2**31 - 1)


def fmi_type_error(type_name: str, value: object) -> str | None:
    """Why ``value`` cannot travel as an FMI ``type_name`` without being changed on the way,
    or None: an Integer (Enumeration) outside :data:`FMI_INTEGER` (a host would wrap it), a
    String holding a NUL character (a C FMU would read it cut short). The one wording of these
    rules: the host's :func:`coerce` and the cores' parameter checks both give it."""
    if type_name in ("Integer", "Enumeration"):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        lo, hi = FMI_INTEGER
        if isinstance(value, int) and not isinstance(value, bool) and not lo <= value <= hi:
            return f"{value} is outside the FMI Integer range {lo}..{hi}"
    if type_name == "String" and isinstance(value, str) and "\0" in value:
        return f"{value!r} holds a NUL character, which an FMI String cannot carry"
    return None


def coerce(type_name: str, value: object) -> float | int | bool | str:
    """``value`` (a string from ``--set`` or an SSV, or a number) as an FMI scalar of
    ``type_name`` (Real, Integer, Enumeration, Boolean, String); ``ValueError`` if it is not,
    or if the FMI type cannot carry it (:func:`fmi_type_error`)."""
    if type_name == "String":
        text = str(value)
        error = fmi_type_error(type_name, text)
        if error:
            raise ValueError(error)
        return text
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
    error = fmi_type_error(type_name, int(x))
    if error:
        raise ValueError(error)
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


#: The translational DOFs, which a water current acts on (yaw has none).
CURRENT_DOF: tuple[str, ...] = ("x", "y", "z")


def _current(causality: str, what: str) -> list[Variable]:
    return [Variable(f"vc_{d}", causality, start=0.0, unit="m/s", description=f"{what} {d}")
            for d in CURRENT_DOF]


def _bounds(what: str) -> list[Variable]:
    """``<p>_min <p>_max`` for every parameter ``p`` (Tables 1 and 2); ``what`` names the
    bounded quantity, with ``{p}`` for the parameter."""
    return [
        Variable(f"{p}_{end}", "parameter", start=BOUNDS[p][i], unit=UNITS[p],
                 description=f"{end} bound of {what.format(p=p)}")
        for p in PARAMETER_ORDER
        for i, end in enumerate(("min", "max"))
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
        + _current("input", "water current (inertial frame; damping acts on eta_d - v_c) along")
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
        + [
            Variable(f"T_max_{d}", "parameter", start=0.0, unit=_FORCE_UNIT[d],
                     description=f"thruster limit along {d}: the plant applies T{d} clipped "
                                 f"to [-T_max_{d}, T_max_{d}] (0: unlimited)")
            for d in DOF
        ]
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
        + _current("input", "water current known to the supervisor (e.g. measured by an "
                            "ADCP; 0: unknown), used in the damping term along")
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
        + _bounds("candidate {p}")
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


def _supervisor_dependencies(itf: Interface) -> dict[str, tuple[str, ...]]:
    """Every output of the supervisor depends on the measured ``eta, eta_d, eta_dd``, the
    applied force ``T<dof>_applied`` and the known current (through its pending update: costs,
    switching); its force ``T<dof>`` in addition on that DOF's reference ``<dof>_des``,
    ``<dof>_des_dot``, ``<dof>_des_ddot`` (computed torque, eq. 13), and on no other one."""
    measured = tuple(n for n in itf.input_names if "_des" not in n)
    deps = {}
    for name in itf.output_names:
        extra: tuple[str, ...] = ()
        if name in {f"T{d}" for d in DOF}:
            d = name[1:]
            extra = (f"{d}_des", f"{d}_des_dot", f"{d}_des_ddot")
        deps[name] = measured + extra
    return deps


SUPERVISOR = replace(SUPERVISOR, dependencies=_supervisor_dependencies(SUPERVISOR))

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


# ------------------------------------------------------------------ scenario and baseline FMUs

#: The channels a Sensor measures (the plant's eta, eta_d, eta_dd), by group.
SENSOR_GROUPS: dict[str, tuple[str, ...]] = {
    "position": tuple(DOF),
    "velocity": tuple(f"{d}_dot" for d in DOF),
    "acceleration": tuple(f"{d}_ddot" for d in DOF),
}
_CHANNEL_UNIT = {**_POS_UNIT, **{f"{d}_dot": _VEL_UNIT[d] for d in DOF},
                 **{f"{d}_ddot": _ACC_UNIT[d] for d in DOF}}

ENVIRONMENT = Interface(
    model="Environment",
    description="Sea state: a constant or first-order Gauss-Markov current, and first-order "
                "wave forces of a small body (long-wave approximation) from a JONSWAP spectrum "
                "sampled as a sum of sinusoids",
    variables=tuple(
        [Variable(d, "input", start=0.0, unit="m",
                  description=f"vehicle position {d} (inertial, z down) where the wave "
                              "kinematics are evaluated")
         for d in CURRENT_DOF]
        + _current("output", "water current (inertial frame) along")
        + _forces("output", "TE", "first-order wave force/moment along")
        + [Variable("zeta", "output", start=0.0, unit="m",
                    description="wave elevation at the vehicle's horizontal position")]
        + [
            Variable(f"vc_{d}_mean", "parameter", start=0.0, unit="m/s",
                     description=f"mean current along {d}")
            for d in CURRENT_DOF
        ]
        + [
            Variable("current_sigma", "parameter", start=0.0, unit="m/s",
                     description="stationary standard deviation of each current component "
                                 "(0: a constant current)"),
            Variable("current_tau", "parameter", start=30.0, unit="s",
                     description="correlation time of the Gauss-Markov current"),
            Variable("Hs", "parameter", start=0.0, unit="m",
                     description="significant wave height (0: no waves)"),
            Variable("Tp", "parameter", start=8.0, unit="s", description="peak period"),
            Variable("gamma", "parameter", start=3.3, description="JONSWAP peak enhancement"),
            Variable("wave_direction", "parameter", start=0.0, unit="rad",
                     description="direction the waves travel towards (0: along +x)"),
            Variable("n_waves", "parameter", type="Integer", start=100,
                     description="number of sinusoids"),
            Variable("wave_band_min", "parameter", start=0.5,
                     description="lowest frequency sampled, in units of the peak frequency"),
            Variable("wave_band_max", "parameter", start=5.0,
                     description="highest frequency sampled, in units of the peak frequency"),
        ]
        + [
            Variable(f"Mw{i}{i}", "parameter", start=NOMINAL[f"M{i}{i}"], unit="kg",
                     description=f"mass coefficient rho V + A{i}{i} of the wave force along "
                                 f"{d} (neutral buoyancy: the plant's M{i}{i})")
            for i, d in enumerate(CURRENT_DOF, start=1)
        ]
        + [Variable("seed", "parameter", type="Integer", start=1,
                    description="random seed of the current and of the wave phases and "
                                "frequencies")]
    ),
    feedthrough=True,
)
ENVIRONMENT = replace(ENVIRONMENT, dependencies={
    n: tuple(CURRENT_DOF) if n in ("TEx", "TEy", "TEz") else ("x", "y") if n == "zeta" else ()
    for n in ENVIRONMENT.output_names})

SENSOR = Interface(
    model="Sensor",
    description="Measurement of eta, eta_d, eta_dd: Gaussian noise, quantisation, a delay in "
                "samples and dropouts that hold the last value; T*_applied delayed with the "
                "acceleration. Inputs <name>_true from the plant, outputs <name> as the plant's",
    variables=tuple(
        [replace(v, name=f"{v.name}_true") for v in
         _measured("input", "true ")
         + _forces("input", "T", "force applied at the plant over the last step along",
                   suffix="_applied")]
        + _measured("output", "measured ")
        + _forces("output", "T", "force applied at the plant over the last step, delayed like "
                                 "the acceleration, along", suffix="_applied")
        + [
            Variable(f"sigma_{c}", "parameter", start=0.0, unit=_CHANNEL_UNIT[c],
                     description=f"standard deviation of the Gaussian noise on {c}")
            for chans in SENSOR_GROUPS.values() for c in chans
        ]
        + [
            Variable(f"quantum_{c}", "parameter", start=0.0, unit=_CHANNEL_UNIT[c],
                     description=f"quantisation step of {c} (0: none)")
            for chans in SENSOR_GROUPS.values() for c in chans
        ]
        + [
            Variable(f"delay_{g}", "parameter", type="Integer", start=0,
                     description=f"delay of the {g} channels, in samples")
            for g in SENSOR_GROUPS
        ]
        + [
            Variable(f"dropout_{g}", "parameter", start=0.0,
                     description=f"probability that a {g} sample is lost (the last value is "
                                 "held)")
            for g in SENSOR_GROUPS
        ]
        + [Variable("seed", "parameter", type="Integer", start=1,
                    description="random seed of the noise and the dropouts")]
    ),
    feedthrough=True,
)
SENSOR = replace(SENSOR, dependencies={n: (f"{n}_true",) for n in SENSOR.output_names})


def _midpoint(name: str) -> float:
    lo, hi = BOUNDS[name]
    return 0.5 * (lo + hi)


#: Defaults of the baseline's gains (see :mod:`auvcosim.model.adaptive` for their source).
ADAPTIVE_DEFAULTS: dict[str, float] = {
    "Lambda": 25.0,
    **{f"Kd_{d}": 25.0 * _midpoint(f"M{i}{i}") for i, d in enumerate(DOF, start=1)},
    **{f"Gamma_{p}": 100.0 for p in PARAMETER_ORDER},
}

ADAPTIVE_CONTROLLER = Interface(
    model="AdaptiveController",
    description="Classical adaptive computed torque (Slotine and Li 1987) per DOF: "
                "s = e_d + Lambda e, T = Y theta_hat - Kd s, theta_hat_dot = -Gamma Y^T s "
                "projected onto the bounds",
    variables=tuple(
        _signals("input", "", _POS_UNIT, "measured position")
        + _signals("input", "_dot", _VEL_UNIT, "measured velocity")
        + _reference("input")
        + _current("input", "water current known to the controller (0: unknown) along")
        + _forces("output", "T", "commanded force/torque along")
        + [
            Variable(f"{p}_hat", "output", start=_midpoint(p), unit=UNITS[p],
                     description=f"estimate of {p}")
            for p in PARAMETER_ORDER
        ]
        + [
            Variable(f"s_{d}", "output", start=0.0, unit=_VEL_UNIT[d],
                     description=f"sliding variable along {d}: e_d + Lambda e, e = eta - "
                                 "eta_des")
            for d in DOF
        ]
        + [
            Variable("Lambda", "parameter", start=ADAPTIVE_DEFAULTS["Lambda"], unit="1/s",
                     description="sliding-surface gain (pole of e on the surface s = 0)"),
        ]
        + [
            Variable(f"Kd_{d}", "parameter", start=ADAPTIVE_DEFAULTS[f"Kd_{d}"],
                     unit={"psi": "N.m.s"}.get(d, "N.s/m"),
                     description=f"feedback gain on s_{d} (with the true M: s_dot = -Kd/M s)")
            for d in DOF
        ]
        + [
            Variable(f"Gamma_{p}", "parameter", start=ADAPTIVE_DEFAULTS[f"Gamma_{p}"],
                     description=f"adaptation gain of {p}_hat")
            for p in PARAMETER_ORDER
        ]
        + _bounds("{p}_hat (projection)")
        + [
            Variable(f"{p}_hat0", "parameter", start=_midpoint(p), unit=UNITS[p],
                     description=f"initial estimate of {p} (the middle of its bounds)")
            for p in PARAMETER_ORDER
        ]
    ),
    feedthrough=True,
)


def _adaptive_dependencies(itf: Interface) -> dict[str, tuple[str, ...]]:
    """``T<dof>`` depends on that DOF's measurement, reference and current; ``s_<dof>`` on its
    measurement and reference (no acceleration); the estimates are the committed state."""
    deps: dict[str, tuple[str, ...]] = {}
    for d in DOF:
        sliding = (d, f"{d}_dot", f"{d}_des", f"{d}_des_dot")
        current = (f"vc_{d}",) if d in CURRENT_DOF else ()
        deps[f"T{d}"] = sliding + (f"{d}_des_ddot",) + current
        deps[f"s_{d}"] = sliding
    deps.update({f"{p}_hat": () for p in PARAMETER_ORDER})
    return {n: deps[n] for n in itf.output_names}


ADAPTIVE_CONTROLLER = replace(ADAPTIVE_CONTROLLER,
                              dependencies=_adaptive_dependencies(ADAPTIVE_CONTROLLER))

INTERFACES: dict[str, Interface] = {i.model: i for i in (
    PLANT, SUPERVISOR, TRAJECTORY, ENVIRONMENT, SENSOR, ADAPTIVE_CONTROLLER)}

#: Component name in the SSD -> FMU model name (the interface contract).
COMPONENT_MODELS: dict[str, str] = {
    "plant": PLANT.model,
    "supervisor": SUPERVISOR.model,
    "trajectory": TRAJECTORY.model,
}

#: Role -> the FMU models that can play it, in order of preference. Tools find the plant, the
#: controller and the trajectory of a closed loop by model, never by the component's name
#: (the controller is the unfalsified supervisor or the adaptive baseline).
ROLE_MODELS: dict[str, tuple[str, ...]] = {
    "plant": (PLANT.model,),
    "controller": (SUPERVISOR.model, ADAPTIVE_CONTROLLER.model),
    "trajectory": (TRAJECTORY.model,),
}
