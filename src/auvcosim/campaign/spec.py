"""A campaign spec (TOML): what to run, read, checked against the system and expanded into runs.

::

    title = "How many candidates?"        # optional, the report's title
    system = "../build/AUVUnfalsified.ssp" # relative to the spec file
    engine = "native"                      # "fmi" (default) or "native"
    algorithm = "gauss-seidel"             # or "jacobi"
    base_step = 0.001                      # optional, default the SSD's
    stop_time = 10.0                       # optional, default the SSD's
    steps = { supervisor = 0.002 }         # optional, fixed communication steps
    interfaces = { plant = "me" }          # optional, "cs" or "me" per component (FMI engine)
    me_solver = "rk4"                      # optional, "rk4" (default) or "cvode"
    me_rtol = 1e-8                         # optional, CVode's relative tolerance
    [set]                                  # fixed for every run
    "supervisor.alpha" = 1e-14
    [grid]                                 # every combination (first key varies slowest)
    "supervisor.seed" = [1, 2, 3, 4]
    "steps.supervisor" = [0.001, 0.002]
    "parameter_set.supervisor" = ["", "../ssp/resources/supervisor_paper_cost.ssv"]
    [random]                               # n seeded samples, crossed with the grid
    n = 50
    seed = 7
    "plant.TEx" = { uniform = [-50.0, 50.0] }

``analyses = ["study"]`` (top level, optional) also computes, on the worker, each named
analysis of :data:`auvcosim.analysis.run_metrics.ANALYSES` of every completed run into its
summary (``runs/<id>/summary.json``, under the analysis's name; ``study``: settle time to 1 mm,
control energy, applied peak force, estimate error against the plant at the end, an error
envelope for figures).

A key is a ``--set`` target exactly as on the command line (``component.name``), or
``steps.component`` (a communication step, as ``--step``), or ``parameter_set.component`` (an
SSV file relative to the spec file, as ``--parameter-set``; ``""`` keeps the system's own
bindings). Dotted keys may be written unquoted (TOML nests them; they are joined again).

Distributions of ``[random]`` (each an inline table with one key):

* ``uniform = [lo, hi]``: uniform in ``[lo, hi)``;
* ``loguniform = [lo, hi]``: ``exp`` of uniform in ``[ln lo, ln hi)``, ``0 < lo < hi``;
* ``normal = [mean, std]``: Gaussian, ``std >= 0``;
* ``integers = [lo, hi]``: uniform integers in ``[lo, hi]`` (both included);
* ``choice = [v1, v2, ...]``: one of the values, each equally likely.

Each key draws its ``n`` samples from its own generator,
``numpy.random.default_rng(SeedSequence([seed, crc32(key)]))``, so adding or removing a key
leaves the other keys' samples unchanged.

Every name is checked against the system before any run starts (through
:func:`auvcosim.simulation.prepare`, the FMUs' model descriptions as the FMI engine reads them,
and by building our models' cores, which check values and read bank files): a bad spec raises
:class:`~auvcosim.errors.SettingError` naming the spec file, its table and the key. The
number of runs is counted by arithmetic first (at most ``max_runs``,
:data:`DEFAULT_MAX_RUNS`); each distinct value is checked once (see :func:`parse_spec`), so
the check's cost does not grow with the number of runs. Integers of ``Integer`` and
``Enumeration`` variables must fit FMI 2.0's 32 bits (:data:`INT32`). A bank file that the
system archive does not carry (one beside the SSD) travels in the payload, so the runs read
the bytes the check read. Each run gets a stable id: a hash of everything that determines its
result (the system archive's bytes, engine, algorithm, steps, stop time, every setting, the
parameter sets' and shipped banks' bytes), so the same spec gives the same ids on any machine
and a resumed campaign knows which runs it already has.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import sys
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, SettingError, one_line
from ..model.variables import INTERFACES
from ..simulation import ENGINES, MeOptions, RunOptions, prepare
from ..ssp.read import load_system
from ..ssp.system import SystemSpec
from .payload import Payload, system_payload

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["CampaignSpec", "RunTask", "load_spec", "parse_spec", "DISTRIBUTIONS", "TOP_KEYS",
           "DEFAULT_MAX_RUNS", "INT32"]

#: Keys allowed at the top of a spec.
TOP_KEYS = ("title", "system", "engine", "algorithm", "base_step", "stop_time", "steps", "set",
            "grid", "random", "analyses", "interfaces", "me_solver", "me_rtol")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integers", "choice")
_SCALAR = (bool, int, float, str)
#: FMI 2.0's Integer (and Enumeration): a 32-bit signed integer.
INT32 = (-2**31, 2**31 - 1)
#: The most runs a spec may expand to unless ``max_runs`` (``--max-runs``) says otherwise.
DEFAULT_MAX_RUNS = 100_000
#: The largest spec file read (a spec is a page of TOML; a grid of 10^5 values fits).
MAX_SPEC_BYTES = 16 * 2**20


@dataclass(frozen=True)
class RunTask:
    """One run, everything a worker needs (small: the system travels once, in the payload).

    ``settings`` is ``{component: {name: value}}`` (fixed and factors merged),
    ``parameter_sets`` ``{component: payload file name}``, ``factors`` the values of the
    campaign's factors for this run (key -> value, in spec order), ``analyses`` the names of
    the run analyses its summary gets (:data:`auvcosim.analysis.run_metrics.ANALYSES`).
    ``timeout`` and ``step_timeout`` are the watchdogs of the contained run (seconds, None:
    none) and ``archive_limits`` the ``(max_total, max_ratio)`` to load the payload's archive
    within (None: the default); how a run is guarded, not what it computes, so not in its id.
    """

    run_id: str
    index: int
    digest: str
    engine: str
    algorithm: str
    stop_time: float | None
    base_step: float | None
    steps: dict[str, float]
    settings: dict[str, dict[str, Any]]
    parameter_sets: dict[str, str]
    factors: dict[str, Any]
    keep_traces: bool = False
    analyses: tuple[str, ...] = ()
    timeout: float | None = None
    step_timeout: float | None = None
    archive_limits: tuple[int | None, float | None] = (None, None)
    #: ``interfaces``, ``me_solver`` and ``me_rtol`` of the spec (Model Exchange components).
    model_exchange: dict[str, Any] = field(default_factory=dict)
    #: component -> payload name of the bank file it reads, where the system archive does
    #: not carry it (a bank beside the SSD, or in the working folder).
    bank_files: dict[str, str] = field(default_factory=dict)


@dataclass
class CampaignSpec:
    """A checked spec: its runs in order, and the payload every worker receives once."""

    path: Path
    title: str
    engine: str
    algorithm: str
    stop_time: float | None
    base_step: float | None
    factors: list[str]
    runs: list[RunTask]
    payload: Payload
    fingerprint: str
    raw: dict[str, Any] = field(default_factory=dict)
    #: Every file the campaign reads (the spec, the system, the parameter sets): what its
    #: output folder must not overwrite or delete.
    inputs: list[Path] = field(default_factory=list)


def load_spec(path: str | Path, max_runs: int = DEFAULT_MAX_RUNS) -> CampaignSpec:
    """Read and check the TOML spec at ``path`` (see the module docstring); a spec of more
    than ``max_runs`` runs is refused before any is made."""
    p = Path(path)
    try:
        if p.exists() and not p.is_file():
            raise SettingError(f"{p}: the campaign spec is not a regular file")
        if p.stat().st_size > MAX_SPEC_BYTES:
            raise SettingError(f"{p}: the campaign spec is over {MAX_SPEC_BYTES} bytes")
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise SettingError(f"{p}: cannot read the campaign spec ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise SettingError(f"{p}: the campaign spec is not UTF-8 text") from None
    try:
        raw = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of over 4300 digits
        raise SettingError(f"{p}: not valid TOML ({one_line(str(exc))})") from None
    return parse_spec(raw, p, max_runs)


# ----------------------------------------------------------------------------- reading


def _flatten(table: Mapping[str, Any], where: str, leaf: Any = None) -> dict[str, Any]:
    """``{"supervisor": {"seed": 1}}`` -> ``{"supervisor.seed": 1}``; ``leaf(value)`` says
    whether a table is a value (a distribution) rather than a namespace."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, Mapping) and not (leaf and leaf(value)):
            for sub, v in _flatten(value, where, leaf).items():
                out[f"{key}.{sub}"] = v
        else:
            out[key] = value
    return out


def _number(where: str, value: Any, positive: bool = False) -> float:
    try:
        ok = (not isinstance(value, bool) and isinstance(value, (int, float))
              and math.isfinite(value) and not (positive and value <= 0))
    except OverflowError:  # an integer too large for a float (TOML integers are unbounded)
        ok = False
    if not ok:
        raise SettingError(f"{where}: expected a finite number{' > 0' if positive else ''}, "
                           f"got {_short(value)}")
    return float(value)


def _short(value: Any, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters (a 400-digit integer stays one short
    line); Python refuses ``repr`` of integers of more than 4300 digits, hence the count."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        digits = str(len(str(abs(value)))) if value.bit_length() < 14000 else "over 4000"
        return f"an integer of {digits} digits"
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _choice(where: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise SettingError(f"{where}: expected one of {', '.join(choices)}, got {value!r}")
    return str(value)


def _table(raw: Mapping[str, Any], name: str, label: str) -> Mapping[str, Any]:
    value = raw.get(name, {})
    if not isinstance(value, Mapping):
        raise SettingError(f"{label}: {name} must be a table ([{name}])")
    return value


def _top(raw: Mapping[str, Any], label: str) -> dict[str, Any]:
    unknown = [k for k in raw if k not in TOP_KEYS]
    if unknown:
        raise SettingError(f"{label}: unknown key {unknown[0]!r} (allowed: {', '.join(TOP_KEYS)})")
    if "system" not in raw:
        raise SettingError(f"{label}: system is missing (the .ssp, .ssd or folder to run)")
    if not isinstance(raw["system"], str) or not raw["system"]:
        raise SettingError(f"{label}: system must be a path (a string)")
    title = raw.get("title", "")
    if not isinstance(title, str):
        raise SettingError(f"{label}: title must be a string")
    return {
        "title": title,
        **_model_exchange(raw, label),
        "engine": _choice(f"{label}: engine", raw.get("engine", "fmi"), ENGINES),
        "algorithm": _choice(f"{label}: algorithm", raw.get("algorithm", "gauss-seidel"),
                             ("gauss-seidel", "jacobi")),
        "stop_time": (None if "stop_time" not in raw
                      else _number(f"{label}: stop_time", raw["stop_time"], positive=True)),
        "base_step": (None if "base_step" not in raw
                      else _number(f"{label}: base_step", raw["base_step"], positive=True)),
    }


#: The top-level keys of Model Exchange (only those given enter the runs' ids).
ME_KEYS = ("interfaces", "me_solver", "me_rtol")


def _model_exchange(raw: Mapping[str, Any], label: str) -> dict[str, Any]:
    """``interfaces`` (a table component -> "cs" | "me"), ``me_solver``, ``me_rtol``: those
    given (checked against the system by ``prepare``)."""
    out: dict[str, Any] = {}
    if "interfaces" in raw:
        table = raw["interfaces"]
        if not isinstance(table, Mapping) or not all(isinstance(v, str) for v in table.values()):
            raise SettingError(f'{label}: interfaces must be a table of "cs" or "me" '
                               '(interfaces = { plant = "me" })')
        out["interfaces"] = dict(table)
    if "me_solver" in raw:
        out["me_solver"] = _choice(f"{label}: me_solver", raw["me_solver"], ("rk4", "cvode"))
    if "me_rtol" in raw:
        out["me_rtol"] = _number(f"{label}: me_rtol", raw["me_rtol"], positive=True)
    return out


def _analyses(raw: Mapping[str, Any], label: str) -> tuple[str, ...]:
    """The spec's ``analyses``: a list of names of :data:`ANALYSES` (default none)."""
    from ..analysis.run_metrics import ANALYSES

    names = raw.get("analyses", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise SettingError(f"{label}: analyses must be a list of names ({', '.join(ANALYSES)})")
    for name in names:
        if name not in ANALYSES:
            raise SettingError(f"{label}: analyses: unknown analysis {name!r} (have "
                               f"{', '.join(ANALYSES)})")
    return tuple(dict.fromkeys(names))


def _is_distribution(value: Mapping[str, Any]) -> bool:
    return len(value) == 1 and next(iter(value)) in DISTRIBUTIONS


def _is_leaf(value: Mapping[str, Any]) -> bool:
    """A table of ``[random]`` that is a value (``{ uniform = [lo, hi] }``, or a misspelt
    distribution), not a namespace of further keys."""
    return not any(isinstance(v, Mapping) for v in value.values())


# ----------------------------------------------------------------------------- checking


class _Checker:
    """Checks keys and values against the loaded system; makes the run settings."""

    def __init__(self, label: str, spec_dir: Path, system: SystemSpec, top: dict[str, Any]):
        self.label, self.spec_dir, self.system, self.top = label, spec_dir, system, top
        self.ssv_files: dict[str, Path] = {}  # payload name -> file
        self.bank_files: dict[str, tuple[Path, bytes]] = {}  # payload name -> (file, bytes)
        self.read: set[Path] = set()  # every file a checked run reads
        self._ssv_names: dict[Path, str] = {}
        self._pset_cache: dict[str, dict[str, Any]] = {}
        self._bank_names: dict[str, str | None] = {}

    def kind(self, where: str, key: str) -> tuple[str, str, str]:
        """``(kind, component, name)`` of a key: kind is ``set``, ``steps`` or
        ``parameter_set``."""
        head, dot, rest = key.partition(".")
        if not dot or not head or not rest:
            raise SettingError(f"{where}: expected component.name, steps.component or "
                               "parameter_set.component")
        if head in ("steps", "parameter_set"):
            if rest not in self.system.components:
                raise SettingError(f"{where}: unknown component {rest!r} (have "
                                   f"{', '.join(self.system.components)})")
            return head, rest, ""
        if head not in self.system.components:
            raise SettingError(f"{where}: unknown component {head!r} (have "
                               f"{', '.join(self.system.components)})")
        return "set", head, rest

    def value(self, where: str, key: str, value: Any) -> Any:
        """``value`` checked for the TOML type the key takes (a Real finite, an Integer within
        FMI's 32 bits); returns it as given."""
        kind, comp, name = self.kind(where, key)
        if not isinstance(value, _SCALAR):
            raise SettingError(f"{where}: expected a number, boolean or string, got "
                               f"{type(value).__name__}")
        if kind == "steps":
            return _number(where, value, positive=True)
        if kind == "parameter_set":
            if not isinstance(value, str):
                raise SettingError(f"{where}: expected a path to an .ssv file (a string)")
            if value:
                self.ssv(where, value)
            return value
        var = self.variable(comp, name)
        if var is None:
            return value  # an unknown name: prepare() names it; a foreign model's: passed on
        expected = {"Real": (int, float), "Integer": (int,), "Enumeration": (int,),
                    "Boolean": (bool,), "String": (str,)}.get(var.type, _SCALAR)
        if isinstance(value, bool) is not (var.type == "Boolean") \
                or not isinstance(value, expected):
            raise SettingError(f"{where}: {comp}.{name} is {var.type}, got "
                               f"{type(value).__name__} {_short(value)}")
        if var.type == "Real" and isinstance(value, int) and abs(value) >= 2**1024:
            _number(where, value)  # beyond any float (NaN and Inf: prepare() says so)
        elif var.type in ("Integer", "Enumeration") and not INT32[0] <= int(value) <= INT32[1]:
            raise SettingError(f"{where}: {comp}.{name} is a 32-bit {var.type} (FMI 2.0: "
                               f"{INT32[0]} to {INT32[1]}), got {_short(value)}")
        return value

    def variable(self, comp: str, name: str) -> Any:
        """The variable ``name`` of our model ``comp`` runs (None: not ours, or no such
        name)."""
        itf = INTERFACES.get(self.system.components[comp].model)
        return next((v for v in itf.variables if v.name == name), None) if itf else None

    def ssv(self, where: str, value: str) -> str:
        """The payload name of a parameter-set file (relative to the spec file), read once."""
        path = Path(value) if Path(value).is_absolute() else self.spec_dir / value
        if path in self._ssv_names:
            return self._ssv_names[path]
        if not path.is_file():
            raise SettingError(f"{where}: parameter set {value} not found (looked at {path})")
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        name = f"ssv/{digest}/{path.name}"
        self.ssv_files[name] = path
        self._ssv_names[path] = name
        return name

    def task_args(self, where: str, values: Mapping[str, Any]) -> dict[str, Any]:
        """Settings, steps and parameter sets of one run from its keys -> values."""
        settings: dict[str, dict[str, Any]] = {}
        steps: dict[str, float] = {}
        psets: dict[str, str] = {}
        for key, value in values.items():
            kind, comp, name = self.kind(where, key)
            if kind == "steps":
                steps[comp] = float(value)
            elif kind == "parameter_set":
                if value:
                    psets[comp] = self.ssv(f"{where} {key}", value)
            else:
                settings.setdefault(comp, {})[name] = value
        return {"settings": settings, "steps": steps, "parameter_sets": psets}

    def check_run(self, where: str, args: Mapping[str, Any]) -> None:
        """``prepare`` the run (names, types, steps, interfaces), check its FMUs as the FMI
        engine does (:func:`auvcosim.simulation.check_fmus`), and build our models' cores
        (values, bank files): what a run checks before its first step."""
        from ..cosim.native import CORES, build_core
        from ..simulation import check_fmus, input_files

        top = self.top
        try:
            me = {"interfaces": top["interfaces"]} if "interfaces" in top else {}
            if "me_solver" in top or "me_rtol" in top:
                me["me"] = MeOptions(top.get("me_solver", "rk4"), top.get("me_rtol"))
            prepared = prepare(self.system, RunOptions(
                engine=top["engine"], algorithm=top["algorithm"], stop_time=top["stop_time"],
                base_step=top["base_step"], steps=args["steps"], settings=args["settings"],
                parameter_sets={c: self.ssv_files[n] for c, n in args["parameter_sets"].items()},
                **me), source=where)
            if top["engine"] == "fmi":
                check_fmus(prepared.spec, prepared.settings, prepared.interfaces)
            for name, comp in prepared.spec.components.items():
                if comp.model in CORES:
                    build_core(comp.model, name, prepared.settings.get(name, {}))
        except InputError as exc:
            msg = str(exc)
            raise SettingError(msg if msg.startswith(where) else f"{where}: {msg}") from None
        if not self.read:  # the system's own files, once (banks: see _bank_name)
            self.read.update(input_files(prepared))

    def banks(self, args: Mapping[str, Any]) -> dict[str, str]:
        """Component -> payload name of each bank file a run reads that the system archive
        does not carry (a bank beside the SSD or in the working folder): the payload ships
        it, so a worker reads the file the check read."""
        out: dict[str, str] = {}
        for comp in self.bank_components:
            raw = args["settings"].get(comp, {}).get("bank_file")
            if raw is None and comp in args["parameter_sets"]:
                raw = self._pset_values(args["parameter_sets"][comp]).get("bank_file")
            if raw is None:
                raw = self.system.components[comp].parameters.get("bank_file")
            name = self._bank_name(str(raw)) if raw else None
            if name is not None:
                out[comp] = name
        return out

    @property
    def bank_components(self) -> list[str]:
        return [n for n, c in self.system.components.items()
                if c.model in INTERFACES and self.variable(n, "bank_file") is not None]

    def _pset_values(self, name: str) -> dict[str, Any]:
        if name not in self._pset_cache:
            from ..ssp.read import read_ssv_typed

            self._pset_cache[name] = {k: v for k, (_, v) in
                                      read_ssv_typed(self.ssv_files[name]).items()}
        return self._pset_cache[name]

    def _bank_name(self, raw: str) -> str | None:
        if raw in self._bank_names:
            return self._bank_names[raw]
        from ..model.supervisor import MAX_BANK_BYTES
        from ..simulation import resolve_file

        path = Path(resolve_file(self.system, raw)).absolute()
        root = self.system.root.absolute()
        carried = root if self.system.is_archive else root / "resources"
        name = None
        if path.exists():
            self.read.add(path)
        if path.is_file() and carried not in path.parents:
            with path.open("rb") as f:  # checked by the core already; bounded all the same
                data = f.read(MAX_BANK_BYTES + 1)
            name = f"bank/{hashlib.sha256(data).hexdigest()[:16]}/{path.name}"
            self.bank_files[name] = (path, data)
        self._bank_names[raw] = name
        return name


# ----------------------------------------------------------------------------- expansion


def _grid(label: str, checker: _Checker, raw: Mapping[str, Any]) -> dict[str, list[Any]]:
    grid: dict[str, list[Any]] = {}
    for key, values in _flatten(_table(raw, "grid", label), "grid").items():
        where = f"{label}: [grid] {key}"
        if not isinstance(values, list):
            raise SettingError(f"{where}: expected a list of values")
        if not values:
            raise SettingError(f"{where}: empty list (the grid would have no runs)")
        grid[key] = [checker.value(f"{where}[{i}]", key, v) for i, v in enumerate(values)]
    return grid


def _integer_args(where: str, args: list[Any]) -> tuple[int, int]:
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in args) \
            or not -2**63 <= args[0] <= args[1] <= 2**63 - 1:
        raise SettingError(f"{where}: integers takes [lo, hi], 64-bit integers with lo <= hi")
    return int(args[0]), int(args[1])


def _draw(where: str, dist: str, args: Any, n: int, rng: np.random.Generator) -> list[Any]:
    if not isinstance(args, list) or not args:
        raise SettingError(f"{where}: {dist} takes a list of values, got {_short(args)}")
    if dist == "choice":
        return [args[int(i)] for i in rng.integers(0, len(args), size=n)]
    if len(args) != 2:
        raise SettingError(f"{where}: {dist} takes [a, b], got {_short(args)}")
    if dist == "integers":
        lo, hi = _integer_args(where, args)
        return [int(v) for v in rng.integers(lo, hi, size=n, endpoint=True)]
    a, b = (_number(where, v) for v in args)
    if dist == "normal":
        if b < 0:
            raise SettingError(f"{where}: normal takes [mean, std] with std >= 0")
        return [float(v) for v in rng.normal(a, b, size=n)]
    if not a < b or (dist == "loguniform" and a <= 0):
        raise SettingError(f"{where}: {dist} takes [lo, hi] with "
                           f"{'0 < ' if dist == 'loguniform' else ''}lo < hi")
    if dist == "loguniform":
        return [float(v) for v in np.exp(rng.uniform(math.log(a), math.log(b), size=n))]
    return [float(v) for v in rng.uniform(a, b, size=n)]


def _random_size(label: str, raw: Mapping[str, Any]) -> int:
    """``n`` of ``[random]`` (1 without it), checked."""
    table = _table(raw, "random", label)
    if not table:
        return 1
    n = table.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SettingError(f"{label}: [random] n: expected the number of samples (an integer "
                           f">= 1), got {_short(n)}")
    return n


def _random(label: str, checker: _Checker, raw: Mapping[str, Any]
            ) -> tuple[list[dict[str, Any]], dict[str, list[Any]]]:
    """The ``n`` samples of ``[random]`` (key -> value each), or ``[{}]`` without it, and
    the values of each key that the spec check runs: a numeric distribution's smallest and
    largest sample (a parameter's own rules are ranges, so those two stand for every sample
    between them), every value of ``choice``."""
    table = dict(_table(raw, "random", label))
    if not table:
        return [{}], {}
    n = _random_size(label, raw)
    table.pop("n")
    seed = table.pop("seed", 0)
    where = f"{label}: [random]"
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**128:
        raise SettingError(f"{where} seed: expected an integer >= 0 (and < 2^128), got "
                           f"{_short(seed)}")
    keys = _flatten(table, "random", _is_leaf)
    if not keys:
        raise SettingError(f"{where}: no key to sample (give component.name = "
                           "{ uniform = [lo, hi] })")
    samples: list[dict[str, Any]] = [{} for _ in range(n)]
    checks: dict[str, list[Any]] = {}
    for key, spec in keys.items():
        kwhere = f"{where} {key}"
        if not isinstance(spec, Mapping) or not _is_distribution(spec):
            raise SettingError(f"{kwhere}: expected a distribution, one of "
                               f"{{ {' | '.join(f'{d} = [...]' for d in DISTRIBUTIONS)} }}")
        dist, args = next(iter(spec.items()))
        if dist == "integers" and isinstance(args, list) and len(args) == 2:
            for v in _integer_args(kwhere, args):  # the range itself, before any draw
                checker.value(kwhere, key, v)
        rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(key.encode())]))
        drawn = _draw(kwhere, dist, args, n, rng)
        for sample, v in zip(samples, drawn, strict=True):
            sample[key] = checker.value(kwhere, key, v)
        checks[key] = (list(_distinct(drawn).values()) if dist == "choice"
                       else [min(drawn), max(drawn)])
    return samples, checks


def _distinct(values: list[Any]) -> dict[str, Any]:
    """repr -> value, first occurrence kept, in order (``1`` and ``1.0`` stay apart)."""
    out: dict[str, Any] = {}
    for v in values:
        out.setdefault(f"{type(v).__name__}:{v!r}", v)
    return out


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _count(label: str, raw: Mapping[str, Any], grid: Mapping[str, list[Any]],
           max_runs: int) -> int:
    """The number of runs, by arithmetic (nothing drawn or built); refused beyond
    ``max_runs``."""
    n = _random_size(label, raw)
    count = math.prod(len(v) for v in grid.values()) * n
    if count > max_runs:
        shape = " x ".join([*(str(len(v)) for v in grid.values()),
                            *([f"[random] n = {_short(n)}"] if "random" in raw else [])])
        raise SettingError(f"{label}: {_short(count)} runs ({shape}), more than --max-runs "
                           f"{max_runs}; split the campaign or raise --max-runs")
    return count


def _desc(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {_short(v)}" for k, v in values.items())


def parse_spec(raw: Mapping[str, Any], path: str | Path,
               max_runs: int = DEFAULT_MAX_RUNS) -> CampaignSpec:
    """Check a spec already read from TOML (``path`` names it in messages and anchors
    relative paths) and expand it into runs (at most ``max_runs``, counted before any is
    made).

    The check runs what the runs run (:meth:`_Checker.check_run`) on the fixed settings, on
    each distinct value of each factor alone (for a numeric ``[random]`` key its extremes),
    and on the first and the last run whole; so its cost grows with the number of distinct
    values, not of runs. A rule between two factors (e.g. ``M11_min < M11_max`` with both
    varied) that only some combinations break fails those runs (a row with the message)."""
    path = Path(path)
    label = str(path)
    top = _top(raw, label)
    analyses = _analyses(raw, label)
    system_path = Path(raw["system"])
    if not system_path.is_absolute():
        system_path = path.parent / system_path
    try:
        system = load_system(system_path)
    except InputError as exc:
        raise SettingError(f"{label}: system: {exc}") from None
    try:
        return _expand(raw, path, label, top, analyses, system, system_path, max_runs)
    finally:
        system.close()


def _expand(raw: Mapping[str, Any], path: Path, label: str, top: dict[str, Any],
            analyses: tuple[str, ...], system: SystemSpec, system_path: Path,
            max_runs: int) -> CampaignSpec:
    checker = _Checker(label, path.parent, system, top)
    fixed = dict(_flatten(_table(raw, "set", label), "set"))
    steps_table = _table(raw, "steps", label)
    fixed.update({f"steps.{k}": v for k, v in steps_table.items()})
    for key, value in fixed.items():
        fixed[key] = checker.value(f"{label}: [set] {key}", key, value)
    grid = _grid(label, checker, raw)
    _count(label, raw, grid, max_runs)
    samples, random_checks = _random(label, checker, raw)
    factors = list(grid) + [k for k in samples[0] if k not in grid]
    clash = [k for k in factors if k in fixed]
    if clash:
        raise SettingError(f"{label}: {clash[0]} is both fixed ([set]) and a factor")
    checker.check_run(f"{label}: [set]", checker.task_args(f"{label}: [set]", fixed))
    checks = [("grid", k, list(_distinct(v).values())) for k, v in grid.items()]
    checks += [("random", k, v) for k, v in random_checks.items()]
    for table, key, distinct in checks:  # each value alone first, so a bad value names its key
        for value in distinct:
            where = f"{label}: [{table}] {key} = {_short(value)}"
            checker.check_run(where, checker.task_args(where, {**fixed, key: value}))
    combos = itertools.product(*grid.values())
    expanded = ({**dict(zip(grid, c, strict=True)), **s} for c in combos for s in samples)
    made = []
    for i, values in enumerate(expanded):
        where = f"{label}: run {i} ({_desc(values)})"
        args = checker.task_args(where, {**fixed, **values})
        made.append((values, args, checker.banks(args)))
    for i in sorted({0, len(made) - 1}):  # two whole runs: rules between factors
        values, args, _ = made[i]
        checker.check_run(f"{label}: run {i} ({_desc(values)})", args)
    payload = system_payload(system, system_path, top["engine"], checker.ssv_files,
                             {n: data for n, (_, data) in checker.bank_files.items()})
    base = {"system": payload.digest, **top, "title": None, "fixed": fixed,
            **({"analyses": list(analyses)} if analyses else {})}
    fingerprint = _digest(base)
    model_exchange = {k: top[k] for k in ME_KEYS if k in top}
    runs = [RunTask(run_id=_digest({**base, "factors": values})[:12], index=i,
                    digest=payload.digest, engine=top["engine"], algorithm=top["algorithm"],
                    stop_time=top["stop_time"], base_step=top["base_step"], **args,
                    factors=values, analyses=analyses, model_exchange=model_exchange,
                    bank_files=banks)
            for i, (values, args, banks) in enumerate(made)]
    if len({r.run_id for r in runs}) != len(runs):
        raise SettingError(f"{label}: two runs are the same (a factor repeats a value)")
    inputs = [path, system_path, *checker.ssv_files.values(),
              *(p for p, _ in checker.bank_files.values()), *checker.read]
    return CampaignSpec(path=path, title=top["title"] or path.stem, engine=top["engine"],
                        algorithm=top["algorithm"], stop_time=top["stop_time"],
                        base_step=top["base_step"], factors=factors, runs=runs,
                        payload=payload, fingerprint=fingerprint, raw=dict(raw),
                        inputs=list(dict.fromkeys(inputs)))
