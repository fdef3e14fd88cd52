"""The one declaration of every parameter rule, beside the variable table.

:data:`RULES` gives each model an ordered tuple of rules. The numpy core checks its parameters
through :func:`check_parameters` when it is configured; the C FMU runs the checks that
``auvcosim.export.checks`` generates from the same rules into ``checks.c``, with the same
messages, word for word. The order of a model's tuple is the order of its checks: the first
violated rule is the one reported (one message).

A rule is one of

* :class:`Finite`, :class:`Greater` (``> 0``: positive), :class:`AtLeast` (``>= 0``:
  non-negative), :class:`InRange` (half-open ``[lo, hi)``) on a Real parameter;
* :class:`Whole` (an integer in ``lo..hi``) and :class:`OneOf` on an Integer parameter, which
  also refuse a value outside the FMI Integer range (32 bits, :data:`~.variables.FMI_INTEGER`);
* :class:`Text` on a String parameter, with its kind (``"file"``: the name of a file, empty
  for none; the host resolves a relative one next to the system);
* rules between parameters: :class:`Ordered` (``lo <= hi`` or ``lo < hi``), :class:`Within`
  (``lo <= v <= hi``), :class:`Needs` (``continuous`` needs ``cost_form = 1``);
* :class:`Only`: rules that apply only when a condition on parameters checked before holds
  (the supervisor checks ``seed`` and the bounds only when it draws candidates).

Each rule reduces to :class:`Check` s: a :data:`Condition` under which it is violated and the
:data:`Message` it gives then, both data, which Python evaluates here and the C generator
translates. What only Python can be given (a value that is not a number, a non-integral or
over-wide Integer, a String with a NUL character) is refused while a value is converted, before
its checks; the FMI types cannot carry such values to a C FMU, and the host refuses them
(:func:`~.variables.coerce`) with the same words.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from .errors import ParameterError
from .parameters import PARAMETER_ORDER
from .variables import (
    ADAPTIVE_CONTROLLER,
    CURRENT_DOF,
    DOF,
    ENVIRONMENT,
    PLANT,
    SENSOR,
    SENSOR_GROUPS,
    SUPERVISOR,
    TRAJECTORY,
    Interface,
    fmi_type_error,
)

__all__ = [
    "MAX_CANDIDATES", "MAX_WAVES", "MAX_DELAY", "STRING_KINDS",
    "Val", "Message", "Cond", "Compare", "NotFinite", "AnyOf", "AllOf", "Not", "Condition",
    "Check", "Finite", "Greater", "AtLeast", "InRange", "Whole", "OneOf", "Text", "Ordered",
    "Within", "Needs", "Only", "Rule", "RULES", "BOUNDS_RULES", "render", "holds",
    "check_parameters", "check_bounds", "walk", "file_parameters",
]

#: Largest bank drawn from the bounds, and read from a file (about 0.5 GB of working arrays).
MAX_CANDIDATES = 1_000_000
#: Largest number of sinusoids of the Environment's waves.
MAX_WAVES = 100_000
#: Longest delay of a Sensor channel [samples].
MAX_DELAY = 100_000

#: Kinds of String parameter -> what a value is, in words.
STRING_KINDS: dict[str, str] = {"file": "the name of a file, empty for none"}


# ------------------------------------------------------------------------------ messages


@dataclass(frozen=True)
class Val:
    """The value of parameter ``name`` inside a message (Python: its ``repr``; C: ``fmu_repr``
    of a Real, ``%d`` of an Integer, ``%s`` of a String)."""

    name: str


#: A message: literal text and parameter values, joined.
Message = tuple[str | Val, ...]


def render(message: Message, values: Mapping[str, object]) -> str:
    """``message`` with the values of ``values`` (what the core raises)."""
    return "".join(p if isinstance(p, str) else repr(values[p.name]) for p in message)


def _num(x: float) -> str:
    """A bound as a message writes it: ``0``, ``1``, ``0.5``."""
    return f"{x:g}"


# ---------------------------------------------------------------------------- conditions


@dataclass(frozen=True)
class Cond:
    """Parameter ``name`` compared with a constant (``op``: ``== != > >= < <=``)."""

    name: str
    op: str
    value: float | int | str

    def text(self) -> str:
        """As a message writes it: ``cost_form = 1``."""
        return f"{self.name} {'=' if self.op == '==' else self.op} {self.value}"


@dataclass(frozen=True)
class Compare:
    """Parameter ``left`` compared with parameter ``right``."""

    left: str
    op: str
    right: str


@dataclass(frozen=True)
class NotFinite:
    """Parameter ``name`` is infinite or NaN."""

    name: str


@dataclass(frozen=True)
class AnyOf:
    conds: tuple[Condition, ...]


@dataclass(frozen=True)
class AllOf:
    conds: tuple[Condition, ...]


@dataclass(frozen=True)
class Not:
    cond: Condition


Condition = Cond | Compare | NotFinite | AnyOf | AllOf | Not

_OPS: dict[str, Callable[[Any, Any], Any]] = {
    "==": operator.eq, "!=": operator.ne, ">": operator.gt, ">=": operator.ge, "<": operator.lt,
    "<=": operator.le,
}


def holds(cond: Condition, v: Mapping[str, Any]) -> bool:
    """Whether ``cond`` holds for the (converted) parameter values ``v``."""
    return _predicate(cond)(v)


@functools.cache
def _predicate(cond: Condition) -> Callable[[Mapping[str, Any]], bool]:
    """``cond`` as a function of the values, made once per condition (checking a model's
    parameters then costs what the hand-written checks did)."""
    if isinstance(cond, Cond):
        op, name, value = _OPS[cond.op], cond.name, cond.value
        return lambda v: bool(op(v[name], value))
    if isinstance(cond, Compare):
        op, left, right = _OPS[cond.op], cond.left, cond.right
        return lambda v: bool(op(v[left], v[right]))
    if isinstance(cond, NotFinite):
        name = cond.name
        return lambda v: not math.isfinite(v[name])
    if isinstance(cond, (AnyOf, AllOf)):
        parts = tuple(_predicate(c) for c in cond.conds)
        if isinstance(cond, AnyOf):
            return lambda v: any(p(v) for p in parts)
        return lambda v: all(p(v) for p in parts)
    inner = _predicate(cond.cond)
    return lambda v: not inner(v)


@dataclass(frozen=True)
class Check:
    """One check: when ``violated`` holds, the parameters are refused with ``message``."""

    violated: Condition
    message: Message


# --------------------------------------------------------------------------------- rules


class _Rule:
    """What every rule has: the checks it makes and the conversion that precedes them."""

    def checks(self) -> tuple[Check, ...]:
        raise NotImplementedError

    def convert(self, raw: Mapping[str, object], out: dict[str, Any]) -> None:
        """Put the rule's own parameter into ``out`` as its type (Python only)."""


def _finite_check(name: str) -> Check:
    return Check(NotFinite(name), ("parameter ", name, ": ", Val(name), " is not finite"))


@dataclass(frozen=True)
class _Real(_Rule):
    name: str

    def convert(self, raw: Mapping[str, object], out: dict[str, Any]) -> None:
        value = raw[self.name]
        try:
            out[self.name] = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ParameterError(f"parameter {self.name}: {value!r} is not a number") from None


@dataclass(frozen=True)
class Finite(_Real):
    """A finite Real."""

    def checks(self) -> tuple[Check, ...]:
        return (_finite_check(self.name),)


@dataclass(frozen=True)
class Greater(_Real):
    """A finite Real ``> bound`` (positive: ``bound`` 0)."""

    bound: float = 0.0

    def checks(self) -> tuple[Check, ...]:
        return (_finite_check(self.name),
                Check(Cond(self.name, "<=", self.bound),
                      ("parameter ", self.name, f" must be > {_num(self.bound)}, got ",
                       Val(self.name))))


@dataclass(frozen=True)
class AtLeast(_Real):
    """A finite Real ``>= bound`` (non-negative: ``bound`` 0)."""

    bound: float = 0.0

    def checks(self) -> tuple[Check, ...]:
        return (_finite_check(self.name),
                Check(Cond(self.name, "<", self.bound),
                      ("parameter ", self.name, f" must be >= {_num(self.bound)}, got ",
                       Val(self.name))))


@dataclass(frozen=True)
class InRange(_Real):
    """A finite Real in ``[lo, hi)``."""

    lo: float = 0.0
    hi: float = 1.0

    def checks(self) -> tuple[Check, ...]:
        inside = AllOf((Cond(self.name, ">=", self.lo), Cond(self.name, "<", self.hi)))
        return (_finite_check(self.name),
                Check(Not(inside), ("parameter ", self.name,
                                    f" must be in [{_num(self.lo)}, {_num(self.hi)}), got ",
                                    Val(self.name))))


def _fmi_integer(name: str, value: object) -> None:
    error = fmi_type_error("Integer", value)
    if error:
        raise ParameterError(f"parameter {name}: {error}")


@dataclass(frozen=True)
class Whole(_Rule):
    """An Integer in ``lo..hi`` (``hi`` None: no upper bound but the FMI Integer's); Python
    takes a float with an integral value, not a bool."""

    name: str
    lo: int
    hi: int | None = None

    def _message(self) -> Message:
        span = f"in {self.lo}..{self.hi}" if self.hi is not None else f">= {self.lo}"
        return ("parameter ", self.name, f" must be an integer {span}, got ", Val(self.name))

    def convert(self, raw: Mapping[str, object], out: dict[str, Any]) -> None:
        value = raw[self.name]
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise ParameterError(render(self._message(), {self.name: value}))
        _fmi_integer(self.name, value)
        out[self.name] = value

    def checks(self) -> tuple[Check, ...]:
        below = Cond(self.name, "<", self.lo)
        outside: Condition = below if self.hi is None else AnyOf(
            (below, Cond(self.name, ">", self.hi)))
        return (Check(outside, self._message()),)


@dataclass(frozen=True)
class OneOf(_Rule):
    """An Integer that is one of ``values``."""

    name: str
    values: tuple[int, ...] = (0, 1)

    def convert(self, raw: Mapping[str, object], out: dict[str, Any]) -> None:
        _fmi_integer(self.name, raw[self.name])
        out[self.name] = raw[self.name]

    def checks(self) -> tuple[Check, ...]:
        any_of = AnyOf(tuple(Cond(self.name, "==", v) for v in self.values))
        words = " or ".join(str(v) for v in self.values)
        return (Check(Not(any_of), ("parameter ", self.name, f" must be {words}, got ",
                                    Val(self.name))),)


@dataclass(frozen=True)
class Text(_Rule):
    """A String of kind ``kind`` (:data:`STRING_KINDS`); None reads as empty."""

    name: str
    kind: str = "file"

    def convert(self, raw: Mapping[str, object], out: dict[str, Any]) -> None:
        value = raw[self.name]
        value = "" if value is None else value
        if not isinstance(value, str):
            raise ParameterError(f"parameter {self.name} must be a string "
                                 f"({STRING_KINDS[self.kind]}), got {value!r}")
        error = fmi_type_error("String", value)
        if error:
            raise ParameterError(f"parameter {self.name}: {error}")
        out[self.name] = value

    def checks(self) -> tuple[Check, ...]:
        return ()


@dataclass(frozen=True)
class Ordered(_Rule):
    """``lo <= hi`` (``strict``: ``lo < hi``) of two parameters checked before."""

    lo: str
    hi: str
    strict: bool
    message: Message

    def checks(self) -> tuple[Check, ...]:
        return (Check(Compare(self.lo, ">=" if self.strict else ">", self.hi), self.message),)


@dataclass(frozen=True)
class Within(_Real):
    """A finite Real in ``[lo, hi]``, two parameters checked before."""

    lo: str
    hi: str

    def checks(self) -> tuple[Check, ...]:
        n = self.name
        inside = AllOf((Compare(self.lo, "<=", n), Compare(n, "<=", self.hi)))
        return (_finite_check(n),
                Check(Not(inside), ("parameter ", n, " = ", Val(n), " is outside its bounds [",
                                    self.lo, ", ", self.hi, "] = [", Val(self.lo), ", ",
                                    Val(self.hi), "]")))


@dataclass(frozen=True)
class Needs(_Rule):
    """Parameter ``name``, when ``when`` holds, needs ``needs`` (``reason`` says why)."""

    name: str
    when: Condition
    needs: Cond
    reason: str

    def checks(self) -> tuple[Check, ...]:
        return (Check(AllOf((self.when, Not(self.needs))),
                      ("parameter ", self.name, f": needs {self.needs.text()} ({self.reason})")),)


@dataclass(frozen=True)
class Only(_Rule):
    """``rules``, checked only when ``when`` holds (for parameters checked before)."""

    when: Condition
    rules: tuple[Rule, ...]

    def checks(self) -> tuple[Check, ...]:
        return ()


Rule = (Finite | Greater | AtLeast | InRange | Whole | OneOf | Text | Ordered | Within | Needs
        | Only)


_Predicate = Callable[[Mapping[str, Any]], bool]


@dataclass(frozen=True)
class _Step:
    """A rule made ready to run: its conversion and its checks as functions of the values
    (with their messages), or for an :class:`Only` group its condition and its steps."""

    convert: Callable[[Mapping[str, object], dict[str, Any]], None] | None
    checks: tuple[tuple[_Predicate, Message], ...] = ()
    when: _Predicate | None = None
    steps: tuple[_Step, ...] = ()


def _steps(rules: tuple[Rule, ...]) -> tuple[_Step, ...]:
    return tuple(
        _Step(None, when=_predicate(r.when), steps=_steps(r.rules)) if isinstance(r, Only)
        else _Step(r.convert, tuple((_predicate(c.violated), c.message) for c in r.checks()))
        for r in rules)


@functools.cache
def _program(model: str) -> tuple[_Step, ...]:
    """The rules of ``model`` made ready to run, once."""
    return _steps(RULES[model])


def _run(steps: tuple[_Step, ...], raw: Mapping[str, object], out: dict[str, Any]) -> None:
    for step in steps:
        if step.convert is None:
            assert step.when is not None
            if step.when(out):
                _run(step.steps, raw, out)
            continue
        step.convert(raw, out)
        for violated, message in step.checks:
            if violated(out):
                raise ParameterError(render(message, {**raw, **out}))


def check_parameters(itf: Interface, values: Mapping[str, object]) -> dict[str, Any]:
    """``values`` (every parameter of ``itf``) checked by the rules of ``itf``'s model, in
    their order; :class:`ParameterError` with the first violated rule's message. Returns
    ``values`` with the parameters that were checked converted to their types (float, int,
    str)."""
    out: dict[str, Any] = {}
    _run(_program(itf.model), values, out)
    return {**values, **out}


def walk(rules: tuple[Rule, ...], when: tuple[Condition, ...] = ()
         ) -> Iterator[tuple[Rule, tuple[Condition, ...]]]:
    """Every rule (inside :class:`Only` too) with the conditions under which it applies."""
    for rule in rules:
        if isinstance(rule, Only):
            yield from walk(rule.rules, when + (rule.when,))
        else:
            yield rule, when


def file_parameters(itf: Interface) -> tuple[str, ...]:
    """The String parameters of ``itf`` that name a file (kind ``"file"``)."""
    return tuple(r.name for r, _ in walk(RULES.get(itf.model, ()))
                 if isinstance(r, Text) and r.kind == "file")


# --------------------------------------------------------------------------- the tables


def _bounds(p: str) -> tuple[Rule, ...]:
    """``<p>_min``, ``<p>_max`` positive, ``min <= max`` (the candidate bounds)."""
    lo, hi = f"{p}_min", f"{p}_max"
    return (Greater(lo), Greater(hi),
            Ordered(lo, hi, strict=False,
                    message=(f"bounds of {p}: {lo} = ", Val(lo), f" > {hi} = ", Val(hi))))


#: The bounds of every parameter of ``PARAMETER_ORDER``, in that order.
BOUNDS_RULES: tuple[Rule, ...] = tuple(r for p in PARAMETER_ORDER for r in _bounds(p))
_BOUNDS_STEPS = _steps(BOUNDS_RULES)


def check_bounds(bounds: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Candidate bounds ``{p: (min, max)}`` checked by :data:`BOUNDS_RULES` (each positive,
    ``min <= max``), as floats."""
    for name in PARAMETER_ORDER:
        if name not in bounds:
            raise ParameterError(f"bounds: missing bound for {name}")
    values: dict[str, object] = {f"{p}_{end}": bounds[p][i] for p in PARAMETER_ORDER
                                 for i, end in enumerate(("min", "max"))}
    out: dict[str, Any] = {}
    _run(_BOUNDS_STEPS, values, out)
    return {p: (out[f"{p}_min"], out[f"{p}_max"]) for p in PARAMETER_ORDER}


_GRAM = "the costs of candidates without a history come from the Gram matrices"
#: The supervisor draws candidates beyond its bank (refinement, the continuous challenger).
_DRAWS = AnyOf((Cond("refine_period", ">", 0.0), Cond("continuous", "!=", 0)))
_NO_BANK_FILE = Cond("bank_file", "==", "")
_SEED_AND_BOUNDS: tuple[Rule, ...] = (Whole("seed", 0),) + BOUNDS_RULES

_SUPERVISOR_RULES: tuple[Rule, ...] = (
    Greater("Lambda1"), Greater("Lambda2"), AtLeast("alpha"), Greater("rho"),
    AtLeast("hysteresis"), OneOf("measured_force", (0, 1)),
    # the modes beyond the paper
    Whole("selection", 0, 1), Whole("cost_form", 0, 1), Whole("continuous", 0, 1),
    Finite("forgetting"), Finite("refine_period"), Finite("refine_fraction"),
    AtLeast("forgetting"), AtLeast("refine_period"), InRange("refine_fraction", 0.0, 1.0),
    Needs("refine_period", Cond("refine_period", ">", 0.0), Cond("cost_form", "==", 1), _GRAM),
    Needs("continuous", Cond("continuous", "!=", 0), Cond("cost_form", "==", 1), _GRAM),
    Text("bank_file", "file"),
    # seed and bounds: first for the modes that draw, then, without a bank file, after
    # n_candidates (a bank file replaces the drawn bank)
    Only(_DRAWS, _SEED_AND_BOUNDS),
    Only(_NO_BANK_FILE, (Whole("n_candidates", 1, MAX_CANDIDATES),)),
    Only(AllOf((_NO_BANK_FILE, Not(_DRAWS))), _SEED_AND_BOUNDS),
)

_PLANT_RULES: tuple[Rule, ...] = (
    tuple(Greater(p) for p in PARAMETER_ORDER)
    + (Greater("h_int"),)
    + tuple(Finite(f"{d}0") for d in DOF)
    + tuple(Finite(f"{d}_dot0") for d in DOF)
    + tuple(AtLeast(f"T_max_{d}") for d in DOF)
    + (Finite("change_time"),)
    + tuple(Greater(f"{p}_after") for p in PARAMETER_ORDER)
)

_TRAJECTORY_RULES: tuple[Rule, ...] = (
    Greater("radius"), Finite("omega"), Finite("x_center"), Finite("y_center"),
    Finite("depth"), Finite("heading"),
)

_CURRENT_MEANS: tuple[Rule, ...] = tuple(Finite(f"vc_{d}_mean") for d in CURRENT_DOF)
_ENVIRONMENT_RULES: tuple[Rule, ...] = (
    _CURRENT_MEANS
    + (AtLeast("current_sigma"), Greater("current_tau"), Whole("seed", 0), AtLeast("Hs"),
       Greater("Tp"), AtLeast("gamma", 1.0), Whole("n_waves", 1, MAX_WAVES),
       Greater("wave_band_min"), Greater("wave_band_max"),
       Ordered("wave_band_min", "wave_band_max", strict=True,
               message=("parameters wave_band_min = ", Val("wave_band_min"),
                        " and wave_band_max = ", Val("wave_band_max"),
                        ": the band must have min < max")),
       Finite("wave_direction"))
    + tuple(Greater(f"Mw{i}{i}") for i in range(1, len(CURRENT_DOF) + 1))
)

_CHANNELS = tuple(c for chans in SENSOR_GROUPS.values() for c in chans)
_SENSOR_RULES: tuple[Rule, ...] = (
    tuple(AtLeast(f"sigma_{c}") for c in _CHANNELS)
    + tuple(AtLeast(f"quantum_{c}") for c in _CHANNELS)
    + tuple(Whole(f"delay_{g}", 0, MAX_DELAY) for g in SENSOR_GROUPS)
    + tuple(InRange(f"dropout_{g}", 0.0, 1.0) for g in SENSOR_GROUPS)
    + (Whole("seed", 0),)
)

_ADAPTIVE_RULES: tuple[Rule, ...] = (
    (Greater("Lambda"),)
    + tuple(Greater(f"Kd_{d}") for d in DOF)
    + tuple(AtLeast(f"Gamma_{p}") for p in PARAMETER_ORDER)
    + BOUNDS_RULES
    + tuple(Within(f"{p}_hat0", f"{p}_min", f"{p}_max") for p in PARAMETER_ORDER)
)

#: Model -> its rules, in the order of its checks.
RULES: dict[str, tuple[Rule, ...]] = {
    PLANT.model: _PLANT_RULES,
    SUPERVISOR.model: _SUPERVISOR_RULES,
    TRAJECTORY.model: _TRAJECTORY_RULES,
    ENVIRONMENT.model: _ENVIRONMENT_RULES,
    SENSOR.model: _SENSOR_RULES,
    ADAPTIVE_CONTROLLER.model: _ADAPTIVE_RULES,
}
