"""Generate a C FMU's parameter checks (``checks.c``) from :data:`auvcosim.model.rules.RULES`.

The numpy core and the C FMU of a model check their parameters by the same rules, in the same
order, with the same messages: this module translates each rule's
:class:`~auvcosim.model.rules.Check` s (a condition under which the rule is violated and its
message) into C, and the rules' :class:`~auvcosim.model.rules.Only` groups into ``if`` blocks.
The generated function is::

    int model_check_parameters(Instance *c, const double *r, const int *in, char *const *s);

It reads the parameters from ``r`` (Reals), ``in`` (Integers) and ``s`` (Strings), indexed by
value reference (``c->real``, ``c->integer``, ``c->string``, or the copies an FMU state keeps);
on the first violated rule it logs the core's message as ``fmi2Error`` and returns 0, else 1.
A value is written as the core writes it: a Real through ``fmu_repr`` (Python's ``repr``), an
Integer with ``%d``. What only a Python core can be given (a value that is not a number, an
Integer beyond 32 bits, a String with a NUL character) cannot reach C through the FMI types;
the host refuses it (:func:`auvcosim.model.variables.coerce`).
"""

from __future__ import annotations

from ..errors import BuildError
from ..model import __version__
from ..model.rules import (
    RULES,
    AllOf,
    AnyOf,
    Compare,
    Cond,
    Condition,
    Message,
    NotFinite,
    Only,
    Rule,
    Val,
)
from ..model.variables import FMI_INTEGER, Interface

__all__ = ["checks_c", "CHECKS_FILE"]

#: The generated file's name in ``sources/``.
CHECKS_FILE = "checks.c"
#: Buffers for the Reals of one message (``fmu_repr``).
_BUFFERS = 3


def _access(itf: Interface, name: str) -> str:
    var = itf[name]
    if var.causality != "parameter":
        raise BuildError(f"{itf.model}: a rule reads {name}, which is not a parameter")
    array = {"Real": "r", "Integer": "in", "String": "s"}[var.type]
    return f"{array}[VR_{name}]"


def _constant(itf: Interface, name: str, value: float | int | str) -> str:
    typ = itf[name].type
    if typ == "Real":
        text = repr(float(value))
        if text in ("inf", "-inf", "nan"):
            raise BuildError(f"{itf.model}: rule on {name} with the constant {text}")
        return text
    if typ == "Integer":
        return str(int(value))
    raise BuildError(f"{itf.model}: rule compares the String {name} with a constant")


def condition_c(itf: Interface, cond: Condition) -> str:
    """``cond`` as a C expression on ``r``, ``in``, ``s``."""
    if isinstance(cond, Cond):
        if itf[cond.name].type == "String":
            if cond.value != "" or cond.op not in ("==", "!="):
                raise BuildError(f"{itf.model}: only == '' and != '' are rules on the String "
                                 f"{cond.name}")
            a = _access(itf, cond.name)
            empty = f"({a} == NULL || {a}[0] == '\\0')"
            return empty if cond.op == "==" else f"!{empty}"
        return f"{_access(itf, cond.name)} {cond.op} {_constant(itf, cond.name, cond.value)}"
    if isinstance(cond, Compare):
        return f"{_access(itf, cond.left)} {cond.op} {_access(itf, cond.right)}"
    if isinstance(cond, NotFinite):
        return f"!isfinite({_access(itf, cond.name)})"
    if isinstance(cond, AnyOf):
        return "(" + " || ".join(condition_c(itf, c) for c in cond.conds) + ")"
    if isinstance(cond, AllOf):
        return "(" + " && ".join(condition_c(itf, c) for c in cond.conds) + ")"
    return f"!({condition_c(itf, cond.cond)})"


def _c_literal(text: str) -> str:
    out = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{out}"'


def message_c(itf: Interface, message: Message) -> str:
    """The arguments of ``fmu_log`` after the status: the format and the values."""
    fmt, args = [], []
    buffers = 0
    for part in message:
        if not isinstance(part, Val):
            fmt.append(part.replace("%", "%%"))
            continue
        typ = itf[part.name].type
        if typ == "Real":
            if buffers == _BUFFERS:
                raise BuildError(f"{itf.model}: a message with more than {_BUFFERS} Reals")
            fmt.append("%s")
            args.append(f"fmu_repr(b{buffers}, {_access(itf, part.name)})")
            buffers += 1
        elif typ == "Integer":
            fmt.append("%d")
            args.append(_access(itf, part.name))
        else:
            raise BuildError(f"{itf.model}: a message shows the String {part.name}")
    return ", ".join([_c_literal("".join(fmt)), *args])


#: At most this many checks or groups in one generated function (each is at most 4 lines, so a
#: function stays within the 80 lines of the C sources' rule).
_PER_FUNCTION = 16
_SIGNATURE = "(Instance *c, const double *r, const int *in, char *const *s)"


class _Functions:
    """The generated functions of one model, in the order of definition (callees first)."""

    def __init__(self, itf: Interface) -> None:
        self.itf = itf
        self.defined: list[list[str]] = []

    def _statements(self, rules: tuple[Rule, ...]) -> list[list[str]]:
        """Each check (and each :class:`Only` group, a call of its own function) as lines."""
        out: list[list[str]] = []
        for rule in rules:
            if isinstance(rule, Only):
                inner = self.function(rule.rules)
                out.append([f"    if ({condition_c(self.itf, rule.when)} && !{inner}(c, r, in, s))",
                            "        return 0;"])
                continue
            for check in rule.checks():
                out.append([f"    if ({condition_c(self.itf, check.violated)}) {{",
                            f"        fmu_log(c, fmi2Error, {message_c(self.itf, check.message)});",
                            "        return 0;",
                            "    }"])
        return out

    def function(self, rules: tuple[Rule, ...], name: str | None = None) -> str:
        """Define a function checking ``rules`` in order (split in parts of at most
        :data:`_PER_FUNCTION` statements); returns its name."""
        statements = self._statements(rules)
        parts = [statements[i:i + _PER_FUNCTION]
                 for i in range(0, len(statements), _PER_FUNCTION)] or [[]]
        names = []
        for part in parts:
            names.append(f"checks_{len(self.defined)}")
            buffers = ", ".join(f"b{i}[32]" for i in range(_BUFFERS))
            unused = " ".join(f"(void)b{i};" for i in range(_BUFFERS))
            self.defined.append([f"static int {names[-1]}{_SIGNATURE}", "{",
                                 f"    char {buffers};",
                                 f"    (void)r; (void)in; (void)s; {unused}",
                                 *(line for st in part for line in st),
                                 "    return 1;", "}", ""])
        if name is None and len(names) == 1:
            return names[0]
        calls = " && ".join(f"{n}(c, r, in, s)" for n in names)
        head = f"int {name}{_SIGNATURE}" if name else f"static int checks_{len(self.defined)}" \
            f"{_SIGNATURE}"
        self.defined.append([head, "{", f"    return {calls};", "}", ""])
        return name or f"checks_{len(self.defined) - 1}"


def checks_c(itf: Interface) -> str:
    """The text of ``checks.c`` for ``itf`` (see the module docstring)."""
    lo, hi = FMI_INTEGER
    functions = _Functions(itf)
    functions.function(RULES[itf.model], name="model_check_parameters")
    return "\n".join([
        f"/* Generated by auvcosim {__version__} (auvcosim.export.checks) from "
        "auvcosim/model/rules.py: do not edit.",
        f" * The parameter checks of {itf.model}, in the order and with the messages of its "
        "numpy core",
        " * (model_check_parameters, at the end, calls the parts in order). */",
        "#include <limits.h>",
        "#include <math.h>",
        "#include <stddef.h>",
        "",
        '#include "fmu.h"',
        "",
        "/* an FMI Integer is the range the rules assume (auvcosim.model.variables.FMI_INTEGER) "
        "*/",
        f"typedef char fmi_integer_range[(INT_MIN == {lo + 1} - 1 && INT_MAX == {hi}) ? 1 : -1];",
        "",
        *(line for f in functions.defined for line in f),
    ])
