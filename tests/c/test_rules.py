"""The parameter rules (``auvcosim.model.rules``), walked one by one through both kinds.

Every check of every declared rule is driven with a value that violates it (under the
conditions that make the rule apply, every rule before it satisfied): the numpy core must refuse
the parameters with that rule's message, and the C FMU (under fmpy, generated ``checks.c``)
with the same message, word for word, as its only fmi2Error. What only a Python core can be
given (a non-integral or 33-bit Integer, a String with a NUL character) is walked through the
core and through the host that refuses it before it reaches any FMU, on every engine.
"""

from __future__ import annotations

import ctypes
import math
import shutil

import pytest
from conftest import REPO, assert_bad_input
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy
from test_c_style import MAX_FUNCTION_LINES, function_lengths

from auvcosim.cli import main
from auvcosim.export.checks import checks_c
from auvcosim.model.adaptive import AdaptiveController
from auvcosim.model.environment import Environment
from auvcosim.model.errors import ParameterError
from auvcosim.model.plant import Plant
from auvcosim.model.rules import (
    RULES,
    AllOf,
    AnyOf,
    AtLeast,
    Check,
    Cond,
    Finite,
    Greater,
    InRange,
    Needs,
    OneOf,
    Ordered,
    Text,
    Whole,
    Within,
    check_parameters,
    holds,
    render,
    walk,
)
from auvcosim.model.sensor import Sensor
from auvcosim.model.supervisor import Supervisor
from auvcosim.model.trajectory import Trajectory
from auvcosim.model.variables import FMI_INTEGER, INTERFACES, coerce

CORES = {c.interface.model: c for c in (Plant, Supervisor, Trajectory, Environment, Sensor,
                                         AdaptiveController)}


# --------------------------------------------------------------------- the violating values


def _witness(cond, base: dict) -> dict:
    """Values (on top of ``base``) under which ``cond`` holds."""
    if holds(cond, base):
        return {}
    if isinstance(cond, Cond):
        typ = type(base[cond.name])
        step = {"==": 0, "!=": 1, ">": 1, ">=": 0, "<": -1, "<=": 0}[cond.op]
        return {cond.name: typ(cond.value) + typ(step)}
    if isinstance(cond, AnyOf):
        return _witness(cond.conds[0], base)
    if isinstance(cond, AllOf):
        out: dict = {}
        for c in cond.conds:
            out.update(_witness(c, {**base, **out}))
        return out
    raise AssertionError(f"no witness for {cond}")


def _context(model: str, conditions, defaults: dict) -> dict:
    """Values under which every condition of ``conditions`` holds and every rule between
    parameters (``Needs``) they trigger is satisfied."""
    ctx: dict = {}
    for cond in conditions:
        ctx.update(_witness(cond, {**defaults, **ctx}))
    for rule, _ in walk(RULES[model]):
        if isinstance(rule, Needs) and holds(rule.when, {**defaults, **ctx}):
            ctx.update(_witness(rule.needs, {**defaults, **ctx}))
    assert all(holds(c, {**defaults, **ctx}) for c in conditions)
    return ctx


def _violations(rule, defaults: dict) -> list[tuple[dict, Check]]:
    """(values, the check they violate) for each check of ``rule``."""
    checks = rule.checks()
    if isinstance(rule, Finite):
        return [({rule.name: math.inf}, checks[0]), ({rule.name: math.nan}, checks[0])]
    if isinstance(rule, (Greater, AtLeast)):
        return [({rule.name: -math.inf}, checks[0]), ({rule.name: rule.bound - 0.5}, checks[1])]
    if isinstance(rule, InRange):
        return [({rule.name: math.nan}, checks[0]), ({rule.name: rule.hi}, checks[1]),
                ({rule.name: rule.lo - 0.25}, checks[1])]
    if isinstance(rule, Whole):
        below = [({rule.name: rule.lo - 1}, checks[0])]
        return below + ([({rule.name: rule.hi + 1}, checks[0])] if rule.hi is not None else [])
    if isinstance(rule, OneOf):
        return [({rule.name: max(rule.values) + 1}, checks[0])]
    if isinstance(rule, Ordered):
        hi = defaults[rule.hi]
        return [({rule.lo: hi if rule.strict else hi * 1.5}, checks[0])]
    if isinstance(rule, Within):
        return [({rule.name: math.inf}, checks[0]),
                ({rule.name: defaults[rule.hi] * 1.5}, checks[1]),
                ({rule.name: defaults[rule.lo] * 0.5}, checks[1])]
    if isinstance(rule, Needs):
        return [(_witness(rule.when, defaults), checks[0])]
    if isinstance(rule, Text):
        return []  # nothing to check but the type (below: the Python-only values)
    raise AssertionError(f"the walk does not know the rule {rule}")


def cases(model: str) -> list[tuple[str, dict, str]]:
    """(label, parameters, the expected message) for every check of every rule of ``model``."""
    itf = INTERFACES[model]
    defaults = check_parameters(itf, itf.defaults())
    out = []
    for i, (rule, conditions) in enumerate(walk(RULES[model])):
        ctx = _context(model, conditions, defaults)
        for values, check in _violations(rule, {**defaults, **ctx}):
            params = {**ctx, **values}
            converted = {**defaults, **params}
            assert holds(check.violated, converted), (rule, params)
            out.append((f"{i}:{type(rule).__name__}:{','.join(params)}", params,
                        render(check.message, converted)))
    return out


# ----------------------------------------------------------------------------- the tables


@pytest.mark.parametrize("model", sorted(RULES))
def test_every_parameter_has_a_rule_of_its_type(model):
    itf = INTERFACES[model]
    ruled = {}
    for rule, _ in walk(RULES[model]):
        name = getattr(rule, "name", None)
        if name is not None and not isinstance(rule, Needs):
            ruled.setdefault(name, set()).add(type(rule))
    assert set(ruled) == {v.name for v in itf.parameters}, set(itf.parameters) ^ set(ruled)
    kinds = {"Real": {Finite, Greater, AtLeast, InRange, Within}, "Integer": {Whole, OneOf},
             "String": {Text}}
    for v in itf.parameters:
        assert ruled[v.name] <= kinds[v.type], (v.name, ruled[v.name])


@pytest.mark.parametrize("model", sorted(RULES))
def test_the_defaults_pass_and_every_rule_reads_only_parameters_checked_before_it(model):
    """Checking the defaults runs every rule that applies to them (a rule between parameters
    reading one no rule before it converted would fail with a KeyError); every parameter comes
    out as its type."""
    itf = INTERFACES[model]
    checked = check_parameters(itf, itf.defaults())
    types = {"Real": float, "Integer": int, "String": str}
    assert all(type(checked[v.name]) is types[v.type] for v in itf.parameters), checked


# ------------------------------------------------------------------ the walk, both kinds


class CSlave:
    """The C FMU of ``model`` under fmpy; :meth:`refusal` gives its fmi2Error messages at
    exitInitializationMode with some parameters set."""

    def __init__(self, path, folder):
        md = read_model_description(str(path))
        self.vars = {v.name: v for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def log(env, instance, status, category, message):
            self.messages.append((status, message.decode()))

        self.callbacks = callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        self.unzipped = extract(str(path), unzipdir=folder)
        self.md = md

    def refusal(self, params: dict) -> list[str] | None:
        self.messages.clear()
        # a new slave each time: fmpy's freeInstance unloads the library
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipped,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="r")
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=False)
        try:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            for k, v in params.items():
                vr, typ = [self.vars[k].valueReference], self.vars[k].type
                if typ == "Integer":
                    self.fmu.setInteger(vr, [int(v)])
                elif typ == "String":
                    self.fmu.setString(vr, [str(v)])
                else:
                    self.fmu.setReal(vr, [float(v)])
            try:
                self.fmu.exitInitializationMode()
            except FMICallException as exc:
                assert exc.status == 3, exc  # fmi2Error, not fmi2Fatal
                return [m for s, m in self.messages if s == 3]
            return None
        finally:
            self.fmu.freeInstance()


@pytest.mark.parametrize("model", sorted(RULES))
def test_every_rule_refuses_its_violation_with_one_message_in_both_kinds(model, c_fmus,
                                                                         tmp_path):
    c = CSlave(c_fmus[model], str(tmp_path))
    wrong = []
    for label, params, message in cases(model):
        with pytest.raises(ParameterError) as core:
            CORES[model](params)
        if str(core.value) != message:
            wrong.append((label, "core", str(core.value), message))
        got = c.refusal(params)
        if got != [str(core.value)]:
            wrong.append((label, "C", got, str(core.value)))
    assert not wrong, wrong
    assert c.refusal({}) is None  # the defaults are accepted by both
    CORES[model]({})


# --------------------------------------------------- what only Python can be given, and the host


def _integers(model):
    return [r for r, _ in walk(RULES[model]) if isinstance(r, (Whole, OneOf))]


@pytest.mark.parametrize("model", sorted(RULES))
def test_every_integer_is_refused_beyond_the_fmi_integer_range_by_core_and_host(model):
    itf = INTERFACES[model]
    lo, hi = FMI_INTEGER
    for rule in _integers(model):
        ctx = _context(model, [c for r, c in walk(RULES[model]) if r is rule][0],
                       check_parameters(itf, itf.defaults()))
        for value in (hi + 1, lo - 1, 2**32 + 1):
            with pytest.raises(ValueError) as host:
                coerce("Integer", str(value))
            assert str(host.value) == (f"{value} is outside the FMI Integer range "
                                       "-2147483648..2147483647")
            with pytest.raises(ParameterError) as core:
                CORES[model]({**ctx, rule.name: value})
            assert str(core.value) == f"parameter {rule.name}: {host.value}"
        if isinstance(rule, Whole):  # a Python core takes 3.0, not 2.5
            with pytest.raises(ParameterError) as core:
                CORES[model]({**ctx, rule.name: rule.lo - 0.5})
            span = f"in {rule.lo}..{rule.hi}" if rule.hi is not None else f">= {rule.lo}"
            assert str(core.value) == (f"parameter {rule.name} must be an integer {span}, "
                                       f"got {rule.lo - 0.5}")


def test_a_file_name_with_a_nul_character_is_refused_by_core_and_host():
    with pytest.raises(ValueError) as host:
        coerce("String", "bank\0.csv")
    assert str(host.value) == ("'bank\\x00.csv' holds a NUL character, which an FMI String "
                               "cannot carry")
    with pytest.raises(ParameterError) as core:
        Supervisor({"bank_file": "bank\0.csv"})
    assert str(core.value) == f"parameter bank_file: {host.value}"
    with pytest.raises(ParameterError, match="must be a string .the name of a file"):
        Supervisor({"bank_file": 5})


@pytest.fixture(scope="module")
def c_system(c_fmus, tmp_path_factory):
    """A copy of ``ssp/`` with the C FMUs in ``resources/``."""
    folder = tmp_path_factory.mktemp("c_system")
    shutil.copytree(REPO / "ssp", folder, dirs_exist_ok=True)
    for fmu in c_fmus.values():
        shutil.copy(fmu, folder / "resources" / fmu.name)
    return folder


@pytest.mark.parametrize("kind", ["native", "pythonfmu", "C"])
@pytest.mark.parametrize("setting", ["supervisor.seed=4294967297", "supervisor.seed=-2147483649",
                                     "supervisor.bank_file=a\0b.csv"])
def test_a_value_the_fmi_type_cannot_carry_is_refused_on_every_engine(kind, setting, c_system,
                                                                      system_with_fmus, capsys):
    """``seed = 2^32 + 1`` would run as seed 1 through a 32-bit Integer (and as itself in the
    native engine); a NUL would cut the file name short in a C FMU: refused, exit 2."""
    system = c_system if kind == "C" else system_with_fmus
    engine = "native" if kind == "native" else "fmi"
    out = system / "never.csv"
    rc = main(["simulate", str(system), "--engine", engine, "--quiet", "--stop-time", "0.01",
               "--set", setting, "--output-file", str(out)])
    value = setting.split("=", 1)[1]
    body = (f"{value} is outside the FMI Integer range" if "seed" in setting
            else "holds a NUL character, which an FMI String cannot carry")
    err = assert_bad_input(rc, capsys, body)
    assert "supervisor.seed" in err or "supervisor.bank_file" in err
    assert not out.exists()


@pytest.mark.parametrize("model", sorted(RULES))
def test_generated_checks_log_each_message_once_in_functions_of_at_most_80_lines(model):
    """checks.c holds each check's message as one format literal (the walk above runs them),
    in functions no longer than the C sources' own (tests/c/test_c_style.py)."""
    text = checks_c(INTERFACES[model])
    n_checks = sum(len(rule.checks()) for rule, _ in walk(RULES[model]))
    assert text.count("fmu_log(c, fmi2Error,") == n_checks
    lengths = dict(function_lengths(text))
    assert "model_check_parameters" in lengths
    assert max(lengths.values()) <= MAX_FUNCTION_LINES, lengths
