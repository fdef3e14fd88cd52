"""Scripted runs: load a system, apply settings, pick an engine, co-simulate.

>>> from auvcosim.simulation import RunOptions, simulate
>>> res = simulate("ssp", RunOptions(engine="native", stop_time=1.0, settings=["plant.TEx=50"]))
>>> res["plant.x"][-1]  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from .cosim import algorithm as master
from .cosim.algorithm import CosimResult, Unit
from .cosim.sink import Beacon, BufferedSink, Recorder, RowConsumer
from .errors import InputError, RunFailure, RunInterrupted, SettingError, SystemDescriptionError
from .model.rules import file_parameters
from .model.variables import INTERFACES, coerce
from .ssp.read import fmu_candidates, load_system, locate_fmu, read_ssv_typed
from .ssp.system import SystemSpec

__all__ = ["SettingError", "parse_pairs", "parse_assignments", "apply_parameter_sets",
           "split_settings", "make_units", "prepare", "run_prepared", "simulate", "ENGINES",
           "input_files", "Prepared", "MeOptions", "parse_interfaces", "me_options",
           "RunOptions", "output_selection", "column_types", "known_columns"]

ENGINES = ("fmi", "native")


def parse_pairs(items: Iterable[str], flag: str, form: str = "COMPONENT=VALUE",
                allow_empty: bool = False) -> dict[str, str]:
    """``["plant=0.01", ...]`` -> ``{"plant": "0.01"}``: the one parser of ``KEY=VALUE``
    options. A missing ``=``, an empty key, an empty value (unless ``allow_empty``) or a key
    given twice raises :class:`SettingError` naming ``flag`` and the expected ``form``."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not (value or allow_empty):
            raise SettingError(f"{flag} {item!r}: expected {form}")
        if key in out:
            raise SettingError(f"{flag} {item!r}: {key} is given twice "
                               f"({out[key]!r} and {value!r}); give it once")
        out[key] = value
    return out


def parse_assignments(items: Iterable[str], flag: str = "--set"
                      ) -> dict[str, dict[str, str]]:
    """``["plant.M11=100", ...]`` -> ``{"plant": {"M11": "100"}}``."""
    out: dict[str, dict[str, str]] = {}
    form = "COMPONENT.NAME=VALUE"
    for key, value in parse_pairs(items, flag, form, allow_empty=True).items():
        comp, dot, name = key.partition(".")
        if not dot or not comp or not name:
            raise SettingError(f"{flag} {key}={value!r}: expected {form}")
        out.setdefault(comp, {})[name] = value
    return out


def apply_parameter_sets(spec: SystemSpec, parameter_sets: Mapping[str, str | Path] | None
                         ) -> SystemSpec:
    """A copy of ``spec`` with SSV files applied on top of its ParameterBindings (``spec`` itself
    is not changed)."""
    components = {n: dataclasses.replace(c, parameters=dict(c.parameters),
                                         parameter_origin=dict(c.parameter_origin),
                                         parameter_types=dict(c.parameter_types))
                  for n, c in spec.components.items()}
    for comp, ssv in (parameter_sets or {}).items():
        if comp not in components:
            raise SettingError(f"--parameter-set {comp}: unknown component "
                               f"(have {', '.join(components)})")
        components[comp].set_typed_parameters(read_ssv_typed(Path(ssv)), str(ssv))
    return dataclasses.replace(spec, components=components)


def resolve_file(spec: SystemSpec, value: str) -> str:
    """A relative file name (a String parameter of kind ``"file"``, such as ``bank_file``) is
    looked up next to the SSD first, then in the working directory, so an archive or a system
    folder can carry its own files."""
    if not value or Path(value).is_absolute():
        return value
    beside = spec.root / value
    return str(beside) if beside.exists() else value


def split_settings(spec: SystemSpec, overrides: Mapping[str, Mapping[str, object]],
                   engine: str = "native", source: str = "--set"
                   ) -> dict[str, dict[str, object]]:
    """Merge ParameterBindings and overrides into ``{component: {name: typed value}}``.

    For our models every name must be a parameter or an unconnected input (checked against the
    variable table). A model that is not ours can only run on the FMI engine, which checks its
    settings against the FMU's model description; its values pass through untyped. ``source``
    names where the overrides came from in messages (``--set``, a campaign spec's table).
    """
    connected = {(c.dst, c.dst_var) for c in spec.connections}
    settings: dict[str, dict[str, object]] = {}
    for comp_name in overrides:
        if comp_name not in spec.components:
            raise SettingError(f"{source} {comp_name}.*: unknown component {comp_name!r} "
                               f"(have {', '.join(spec.components)})")
    for name, comp in spec.components.items():
        itf = INTERFACES.get(comp.model)
        sets = (("parameter set", comp.parameters), (source, overrides.get(name, {})))
        if itf is None:
            if engine != "fmi":
                raise SystemDescriptionError(
                    f"{spec.origin}: component {name}: model {comp.model!r} (source "
                    f"{comp.source}) has no native core; use --engine fmi")
            settings[name] = {k: v for _, values in sets for k, v in values.items()}
            continue
        merged: dict[str, object] = {}
        for origin, values in sets:
            for var_name, raw in values.items():
                label = origin
                if origin == "parameter set":
                    label = f"parameter set {comp.parameter_origin.get(var_name, '')}".rstrip()
                where = f"{label}: {name}.{var_name}"
                try:
                    var = itf[var_name]
                except KeyError:
                    raise SettingError(f"{where}: {itf.model} has no parameter or input "
                                       f"{var_name!r}") from None
                if var.causality == "output":
                    raise SettingError(f"{where}: {var_name} is an output")
                if var.causality == "input" and (name, var_name) in connected:
                    raise SettingError(f"{where}: input {var_name} is connected; only "
                                       "unconnected inputs take a start value")
                if origin == "parameter set":
                    check_value_type(where, var_name, comp.parameter_types.get(var_name),
                                     var.type)
                try:
                    value = coerce(var.type, raw)
                except ValueError as exc:
                    raise SettingError(f"{where}: {exc}") from None
                if var_name in file_parameters(itf):
                    value = resolve_file(spec, str(value))
                merged[var_name] = value
        settings[name] = merged
    return settings


def check_value_type(where: str, name: str, given: str | None, declared: str) -> None:
    """An SSV value (or SSD connector) of type ``given`` for a variable of type ``declared``:
    they must be the same (an Enumeration takes an Integer); ``given`` None is untyped."""
    if given is None or given == declared or (declared, given) == ("Enumeration", "Integer"):
        return
    raise SettingError(f"{where}: an {given} value for the {declared} {name}; "
                       f"the types must match (write <ssv:{declared} .../>)")


def _check_connector_types(spec: SystemSpec) -> None:
    """Every typed SSD connector of one of our models has the variable's type."""
    for name, comp in spec.components.items():
        itf = INTERFACES.get(comp.model)
        if itf is None:
            continue
        for conn, given in comp.connector_types.items():
            try:
                declared = itf[conn].type
            except KeyError:
                continue  # an unknown connector is reported where connections are checked
            check_value_type(f"{spec.origin or spec.path}: component {name}: connector",
                             conn, given, declared)


def _check_feedthrough_loops(spec: SystemSpec) -> None:
    """Refuse an algebraic loop among our feedthrough models before any unit is made."""
    stand_ins = {n: SimpleNamespace(feedthrough=INTERFACES[c.model].feedthrough)
                 for n, c in spec.components.items() if c.model in INTERFACES}
    if len(stand_ins) == len(spec.components):
        try:
            master.dependency_order(stand_ins, spec.connections)
        except ValueError as exc:
            raise SystemDescriptionError(f"{spec.origin}: {exc}") from None


def _native_units(spec: SystemSpec, settings: dict[str, dict[str, object]],
                  beacon: Beacon | None = None) -> dict[str, Unit]:
    from .cosim.native import CoreUnit, build_core

    return {name: CoreUnit(name, _core(build_core, comp, settings[name]))
            for name, comp in spec.components.items()}


def _core(build: Callable[..., Any], comp: Any, values: dict[str, object]) -> Any:
    """``build(model, name, values)``; a bad parameter that came from a parameter set names
    that file (the core's message names the parameter)."""
    import re

    try:
        return build(comp.model, comp.name, values)
    except InputError as exc:
        text = str(exc)
        for var in re.findall(r"parameter (\w+)", text):
            origin = comp.parameter_origin.get(var)
            if origin and var in comp.parameters and values.get(var) == comp.parameters[var]:
                raise type(exc)(f"{text} (set in {origin})") from None
        raise


@dataclasses.dataclass(frozen=True)
class MeOptions:
    """How Model Exchange units are integrated (:class:`auvcosim.cosim.me.MeUnit`):
    ``solver`` ``rk4`` or ``cvode``, CVode's relative tolerance ``rtol`` (None: the default),
    the RK4 step ``h_int`` (None: the FMU's own ``h_int`` parameter, else the step)."""

    solver: str = "rk4"
    rtol: float | None = None
    h_int: float | None = None


def _fmi_units(spec: SystemSpec, settings: dict[str, dict[str, object]],
               beacon: Beacon | None = None, interfaces: Mapping[str, str] | None = None,
               me: MeOptions | None = None) -> dict[str, Unit]:
    """Every FMU located, read and checked (and our models' parameters checked by building
    their cores: the native engine's one-line messages), before any is loaded. A component
    runs as Co-Simulation unless ``interfaces`` asks for ``me`` or its FMU offers only Model
    Exchange (:func:`auvcosim.fmu.pick_interface`)."""
    from .cosim.native import CORES, build_core

    paths, descriptions, kinds = check_fmus(spec, settings, interfaces)
    for comp in spec.components.values():
        if comp.model in CORES:
            _core(build_core, comp, settings.get(comp.name, {}))
    me = me or MeOptions()
    units: dict[str, Unit] = {}
    try:
        for uid, (name, comp) in enumerate(spec.components.items()):
            args = (name, paths[name], descriptions[name], settings.get(name, {}),
                    INTERFACES.get(comp.model), 20, beacon, uid)
            units[name] = _fmu_unit(descriptions[name], kinds[name], args, me)
    except BaseException:
        for unit in units.values():
            unit.terminate()
        raise
    return units


def check_fmus(spec: SystemSpec, settings: Mapping[str, Mapping[str, object]],
               interfaces: Mapping[str, str] | None = None
               ) -> tuple[dict[str, Path], dict[str, Any], dict[str, str]]:
    """Every component's FMU located and its model description read and checked against the
    system (the interface asked for, connectors, parameter-set types) without loading it:
    ``(paths, descriptions, interfaces)`` by component. What the FMI engine checks before a
    run, and what a campaign's spec check runs once for all its runs."""
    from .fmu import base_type, check_connectors, pick_interface, read_model_description

    paths = {name: locate_fmu(spec, name) for name in spec.components}
    descriptions, kinds = {}, {}
    for name, comp in spec.components.items():
        md = read_model_description(paths[name], name)
        label = Path(f"{spec.origin}!/{comp.source}") if spec.is_archive else paths[name]
        kinds[name] = pick_interface(md, name, label, (interfaces or {}).get(name))
        check_connectors(name, comp.connectors, md, paths[name], comp.connector_types)
        variables = {v.name: v for v in md.modelVariables}
        for var, given in comp.parameter_types.items():
            if var in variables and var in settings.get(name, {}):
                origin = comp.parameter_origin.get(var, "")
                check_value_type(f"parameter set {origin}: {name}.{var}".replace("  ", " "),
                                 var, given, base_type(variables[var].type))
        descriptions[name] = md
    return paths, descriptions, kinds


def _fmu_unit(md: Any, kind: str, args: tuple[Any, ...], me: MeOptions) -> Unit:
    """The unit of one FMU: FMI 2.0 or 3.0, Co-Simulation or Model Exchange (``kind``)."""
    if md.fmiVersion == "3.0":
        from .cosim.fmi3 import Fmu3Unit, Me3Unit

        if kind == "cs":
            return Fmu3Unit(*args)
        return Me3Unit(*args, solver=me.solver, rtol=me.rtol, h_int=me.h_int)
    if kind == "cs":
        from .cosim.fmi import FmuUnit

        return FmuUnit(*args)
    from .cosim.me import MeUnit

    return MeUnit(*args, solver=me.solver, rtol=me.rtol, h_int=me.h_int)


def make_units(spec: SystemSpec, settings: dict[str, dict[str, object]],
               engine: str, beacon: Beacon | None = None,
               interfaces: Mapping[str, str] | None = None,
               me: MeOptions | None = None) -> dict[str, Unit]:
    """One unit per component of ``spec``: a core in process (``native``) or an FMU
    (``fmi``, announcing its calls on ``beacon``; as Model Exchange where ``interfaces`` says
    ``me``, integrated as ``me`` says); ``settings`` are typed by :func:`split_settings`."""
    if engine == "native":
        return _native_units(spec, settings, beacon)
    if engine == "fmi":
        return _fmi_units(spec, settings, beacon, interfaces, me)
    raise SettingError(f"unknown engine {engine!r} (choose {', '.join(ENGINES)})")


def input_files(prepared: Prepared) -> list[Path]:
    """Every file a prepared run reads: the system (``.ssp``, ``.ssd``), its parameter sets,
    the files its parameters name (bank files) and FMUs (outside an archive). Outputs must be
    none of them."""
    spec = prepared.spec
    found: list[Path] = [p for p in (spec.origin, spec.path) if p is not None]
    for name, comp in spec.components.items():
        found += [Path(o) for o in comp.parameter_origin.values()]
        itf = INTERFACES.get(comp.model)
        for var_name in file_parameters(itf) if itf is not None else ():
            named = prepared.settings.get(name, {}).get(var_name)
            if named:
                found.append(Path(str(named)))
        if not spec.is_archive:
            found += [p for p in fmu_candidates(spec, name) if p.is_file()][:1]
    return [p for p in dict.fromkeys(found) if p.exists()]


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How to run a system: what :func:`prepare` checks and :func:`simulate` runs with.

    One field per option of ``auvcosim simulate`` (``--engine``, ``--algorithm``,
    ``--stop-time``, ``--base-step``, ``--step`` as ``steps``, ``--set`` as ``settings``,
    ``--parameter-set``, ``--variant``, ``--interface`` as ``interfaces``, ``--me-solver``,
    ``--me-rtol`` and ``--me-h-int`` as ``me``, ``--timeout``, ``--step-timeout``,
    ``--output-interval``, ``--output-variables``, ``--runner``); ``contained`` is what the CLI
    always does.

    ``settings`` are ``["plant.TEx=50"]`` or ``{"plant": {"TEx": 50}}``; ``steps``
    ``{"supervisor": 0.01}``; ``interfaces`` ``{"plant": "me"}`` or ``["plant=me"]`` (the FMI
    interface of components whose FMU offers both; default Co-Simulation), Model Exchange units
    integrated as ``me`` says (:class:`MeOptions`). ``contained=True`` runs the units in a
    supervised child process (:mod:`auvcosim.cosim.contained`) with the watchdogs
    ``timeout`` (the run) and ``step_timeout`` (one FMI call), in seconds. ``output_interval``
    (seconds, a multiple of the base step) and ``output_variables`` (shell patterns on
    ``component.variable``, as fmpy's ``output``) select the rows and columns of the result
    (:func:`auvcosim.results.select.OutputSelection`); the run itself is the same.
    """

    engine: str = "fmi"
    algorithm: str = "gauss-seidel"
    stop_time: float | None = None
    base_step: float | None = None
    steps: Mapping[str, float] | None = None
    settings: Iterable[str] | Mapping[str, Mapping[str, object]] = ()
    parameter_sets: Mapping[str, str | Path] | None = None
    variant: str | None = None
    interfaces: Iterable[str] | Mapping[str, str] | None = None
    me: MeOptions = MeOptions()
    contained: bool = False
    timeout: float | None = None
    step_timeout: float | None = None
    output_interval: float | None = None
    output_variables: tuple[str, ...] = ()
    #: ``python`` (the reference loop), ``c`` (the compiled plan runner: the same rows bit for
    #: bit, :mod:`auvcosim.cosim.runner`) or ``auto`` (C when every unit can run there).
    runner: str = "auto"


def simulate(system: str | Path | SystemSpec, options: RunOptions | None = None, *,
             observer: Callable[[int, float, dict[str, Unit]], None] | None = None,
             progress: Callable[[int, int], None] | None = None,
             consumer: RowConsumer | None = None) -> CosimResult:
    """Run the system as ``options`` say (:class:`RunOptions`; default: the FMI engine,
    Gauss-Seidel, the SSD's times) and return its result (raises
    :class:`auvcosim.errors.RunFailure` with the partial result if a unit fails mid-run,
    :class:`auvcosim.errors.InputError` on bad input). ``options.variant`` picks one of the
    archive's or folder's SSDs (:mod:`auvcosim.scenarios.catalogue`; default
    ``SystemStructure.ssd``). ``result.extra`` holds the ``engine``, the ``variant`` and the
    components' ``models``.

    ``consumer`` (a :class:`~auvcosim.cosim.sink.RowConsumer`, e.g. a file writer of
    :mod:`auvcosim.results.writers`) gets every row in bounded chunks as the run goes, and the
    result's ``data`` is then empty; by default the rows are kept in memory and returned
    (those that ``output_interval`` and ``output_variables`` select). A contained run that
    fails (an FMU that crashes or hangs) ends with a ``RunFailure`` that names the component,
    the time and the signal, with the rows up to the last complete point; SIGINT and SIGTERM
    raise :class:`~auvcosim.errors.RunInterrupted`. ``observer`` needs the units in this
    process (``contained=False``).
    """
    options = options or RunOptions()
    if not options.contained:
        if options.timeout is not None or options.step_timeout is not None:
            raise SettingError("timeout and step_timeout need contained=True")
        return run_prepared(prepare(system, options), observer=observer, progress=progress,
                            consumer=consumer)
    if observer is not None:
        raise SettingError("an observer needs the units in this process: contained=False")
    from .cosim.contained import scratch

    with scratch():
        return run_prepared(prepare(system, options), progress=progress, consumer=consumer)


def run_prepared(prepared: Prepared, *,
                 observer: Callable[[int, float, dict[str, Unit]], None] | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 consumer: RowConsumer | None = None, cleanup: Iterable[Path] = (),
                 tmp_dir: Path | None = None) -> CosimResult:
    """Make the units of a :func:`prepare`-d run and run them with its options (see
    :func:`simulate`; a contained run belongs inside
    :func:`auvcosim.cosim.contained.scratch`, which holds what it extracts, or gets such a
    folder as ``tmp_dir``, for the child alone). ``cleanup`` lists files the child removes if
    this process dies first.
    """
    engine = prepared.options.engine
    recorder = Recorder() if consumer is None else None
    rows: RowConsumer = recorder if recorder is not None else consumer  # type: ignore[assignment]
    runner = prepared.options.runner
    if engine != "fmi" and runner == "auto":
        runner = "python"
    if runner != "python":  # built (once) and loaded here, before a contained child forks
        from .cosim.runner import library

        try:
            library()
        except OSError as exc:
            if runner == "c":
                raise SettingError(f"--runner c: {exc}") from None
    if recorder is not None:
        rows = output_selection(prepared, recorder)

    def job(sink: Any, beacon: Beacon | None) -> CosimResult:
        units = make_units(prepared.spec, prepared.settings, engine, beacon,
                           prepared.interfaces, prepared.me)
        return master.run(units, prepared.spec.connections, algorithm=prepared.algorithm,
                          observer=observer, progress=progress, start=prepared.start,
                          stop=prepared.stop, base_step=prepared.base_step,
                          steps=prepared.steps, sink=sink, beacon=beacon, runner=runner)

    def with_data(result: CosimResult) -> CosimResult:
        result.data = recorder.data() if recorder is not None else np.zeros(0, [("time", float)])
        result.extra.update(engine=engine, variant=prepared.spec.variant,
                            models={n: c.model for n, c in prepared.spec.components.items()})
        return result

    if not prepared.options.contained:
        try:
            return with_data(job(BufferedSink(rows), None))
        except RunFailure as exc:
            with_data(exc.result)
            raise
    _preload(engine)
    return with_data(_contained(prepared, (job, rows, with_data), progress, cleanup, tmp_dir))


def _preload(engine: str) -> None:
    """Import here what the child of a contained run makes its units with, so that it
    inherits the modules instead of importing them after the fork (in a campaign worker:
    once per process, not once per run)."""
    import importlib

    names = ["auvcosim.cosim.native"]
    if engine == "fmi":
        names += ["auvcosim.cosim.fmi", "auvcosim.cosim.me", "auvcosim.fmu", "fmpy.fmi2"]
    for name in names:
        importlib.import_module(name)


def _contained(prepared: Prepared,
               parts: tuple[Callable[..., CosimResult], RowConsumer,
                            Callable[[CosimResult], CosimResult]],
               progress: Callable[[int, int], None] | None, cleanup: Iterable[Path],
               tmp_dir: Path | None = None) -> CosimResult:
    """:func:`run_prepared` in a supervised child (``parts``: the job, where its rows go, and
    what completes a result); the outcome as a result or an error."""
    from .cosim.contained import run_contained

    job, rows, with_data = parts
    timeout, step_timeout = prepared.options.timeout, prepared.options.step_timeout
    for name, value in (("timeout", timeout), ("step_timeout", step_timeout)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SettingError(f"{name} {value}: must be a finite number of seconds > 0")
    out = run_contained(job, rows, names=list(prepared.spec.components),
                        clock=(prepared.start, prepared.base_step),
                        limits=(timeout, step_timeout), cleanup=list(cleanup),
                        progress=progress, tmp_dir=tmp_dir)
    if out.input_error is not None:
        raise out.input_error
    result = out.result or CosimResult(
        data=np.zeros(0), algorithm=prepared.algorithm, steps=prepared.steps,
        base_step=prepared.base_step, complete=False)
    result.extra["rows"] = out.rows
    if out.signal is not None:
        import signal as _signal

        t = prepared.start + max(out.rows - 1, 0) * prepared.base_step
        msg = f"interrupted by {_signal.Signals(out.signal).name} at t = {t:g} s"
        result.complete, result.failure = False, msg
        raise RunInterrupted(msg, out.signal, with_data(result))
    if out.failure is not None:
        result.complete, result.failure = False, out.failure
        raise RunFailure(out.failure, out.unit or "system",
                         out.time if out.time is not None else math.nan, with_data(result))
    return result


@dataclasses.dataclass
class Prepared:
    """A run checked and ready: the system (parameter sets applied), the typed settings per
    component, and the arguments of :func:`auvcosim.cosim.algorithm.run`."""

    spec: SystemSpec
    settings: dict[str, dict[str, object]]
    overrides: Mapping[str, Mapping[str, object]]
    algorithm: str
    start: float
    stop: float
    base_step: float
    steps: dict[str, float]
    #: Component -> ``cs`` or ``me`` as asked (the others: Co-Simulation if offered).
    interfaces: dict[str, str] = dataclasses.field(default_factory=dict)
    me: MeOptions = dataclasses.field(default_factory=MeOptions)
    #: The options it was prepared with (engine, containment, output selection).
    options: RunOptions = dataclasses.field(default_factory=RunOptions)


def parse_interfaces(spec: SystemSpec, interfaces: Iterable[str] | Mapping[str, str] | None,
                     engine: str, flag: str = "--interface") -> dict[str, str]:
    """``["plant=me"]`` or ``{"plant": "me"}`` checked against the system: known components,
    ``cs`` or ``me``, and Model Exchange only on the FMI engine."""
    if interfaces is None:
        return {}
    if isinstance(interfaces, str):
        interfaces = [interfaces]
    pairs = dict(interfaces) if isinstance(interfaces, Mapping) else parse_pairs(
        interfaces, flag, "COMPONENT=cs|me")
    out: dict[str, str] = {}
    for comp, kind in pairs.items():
        kind = str(kind).strip().lower()
        if comp not in spec.components:
            raise SettingError(f"{flag} {comp}={kind}: unknown component (have "
                               f"{', '.join(spec.components)})")
        if kind not in ("cs", "me"):
            raise SettingError(f"{flag} {comp}={kind}: expected cs (Co-Simulation) or me "
                               "(Model Exchange)")
        if kind == "me" and engine != "fmi":
            raise SettingError(f"{flag} {comp}=me: Model Exchange runs FMUs, the {engine} "
                               "engine runs the cores; use --engine fmi")
        out[comp] = kind
    return out


def me_options(solver: str = "rk4", rtol: float | None = None,
               h_int: float | None = None) -> MeOptions:
    """:class:`MeOptions` checked (one-line :class:`SettingError` naming the option)."""
    from .cosim.me import ME_SOLVERS

    if solver not in ME_SOLVERS:
        raise SettingError(f"--me-solver {solver}: choose {', '.join(ME_SOLVERS)}")
    for flag, value in (("--me-rtol", rtol), ("--me-h-int", h_int)):
        if value is not None and not (isinstance(value, (int, float))
                                      and math.isfinite(value) and value > 0):
            raise SettingError(f"{flag} {value}: must be a finite number > 0")
    return MeOptions(solver, None if rtol is None else float(rtol),
                     None if h_int is None else float(h_int))


def prepare(system: str | Path | SystemSpec, options: RunOptions | None = None, *,
            source: str = "--set") -> Prepared:
    """Everything :func:`simulate` checks before a unit is made (:class:`RunOptions`;
    ``source`` names where the settings came from in messages, see :func:`split_settings`)."""
    o = options or RunOptions()
    engine, algorithm, variant, runner = o.engine, o.algorithm, o.variant, o.runner
    if engine not in ENGINES:
        raise SettingError(f"unknown engine {engine!r} (choose {', '.join(ENGINES)})")
    if algorithm not in master.ALGORITHMS:
        raise SettingError(f"unknown algorithm {algorithm!r} (choose "
                           f"{', '.join(master.ALGORITHMS)})")
    from .cosim.runner import check_runner

    check_runner(runner)
    if runner == "c" and engine != "fmi":
        raise SettingError(f"--runner c: the {engine} engine runs the cores in Python; the "
                           "compiled runner replays FMUs (use --engine fmi)")
    if isinstance(system, SystemSpec):
        if variant not in (None, system.variant):
            raise SettingError(f"--variant {variant}: the system given is already loaded as "
                               f"variant {system.variant}")
        spec = system
    else:
        spec = load_system(system, variant)
    spec = apply_parameter_sets(spec, o.parameter_sets)
    _check_connector_types(spec)
    _check_feedthrough_loops(spec)
    overrides = o.settings if isinstance(o.settings, Mapping) else parse_assignments(o.settings)
    typed = split_settings(spec, overrides, engine, source)
    kinds = parse_interfaces(spec, o.interfaces, engine,
                             "--interface" if source == "--set" else "interfaces:")
    me = me_options(o.me.solver, o.me.rtol, o.me.h_int)
    base = spec.base_step if o.base_step is None else float(o.base_step)
    all_steps = {n: (c.step if c.step is not None else base) for n, c in spec.components.items()}
    for comp, h in (o.steps or {}).items():
        if comp not in spec.components:
            raise SettingError(f"--step {comp}: unknown component (have "
                               f"{', '.join(spec.components)})")
        all_steps[comp] = float(h)
    stop = spec.stop_time if o.stop_time is None else float(o.stop_time)
    try:
        master.check_steps(all_steps, base, spec.start_time, stop)
    except ValueError as exc:
        raise SettingError(str(exc)) from None
    for comp, h in all_steps.items():
        n = (stop - spec.start_time) / h
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise SettingError(f"--stop-time {stop:g}: not a whole number of {comp}'s steps "
                               f"({h:g} s); a step would run past the stop time")
    _check_work(spec, typed, all_steps, overrides)
    prepared = Prepared(spec=spec, settings=typed, overrides=overrides, algorithm=algorithm,
                        start=spec.start_time, stop=stop, base_step=base, steps=all_steps,
                        interfaces=kinds, me=me, options=o)
    check_output_selection(prepared)
    return prepared


def output_every(prepared: Prepared) -> int:
    """Rows of the run per row of the result: ``output_interval`` over the base step
    (1 without an interval)."""
    interval = prepared.options.output_interval
    if interval is None:
        return 1
    return max(1, round(float(interval) / prepared.base_step))


def known_columns(prepared: Prepared) -> list[str] | None:
    """The result's columns before the run (``time``, then every output), if every component
    is one of our models (None otherwise: an FMU's outputs are known once it is loaded)."""
    cols = ["time"]
    for name, comp in prepared.spec.components.items():
        itf = INTERFACES.get(comp.model)
        if itf is None:
            return None
        cols += [f"{name}.{v}" for v in itf.output_names]
    return cols


def check_output_selection(prepared: Prepared) -> None:
    """``output_interval`` a whole multiple of the base step, within the run; every pattern of
    ``output_variables`` matching an output (when the outputs are known before the run)."""
    from .results.select import unmatched

    o = prepared.options
    interval = o.output_interval
    if interval is not None:
        n = float(interval) / prepared.base_step if math.isfinite(interval) else math.nan
        if not (interval > 0 and abs(n - round(n)) <= 1e-9 * max(1.0, n)):
            raise SettingError(f"--output-interval {interval:g}: must be a whole multiple "
                               f"> 0 of the base step ({prepared.base_step:g} s)")
    if isinstance(o.output_variables, str):
        raise SettingError("output_variables: a list of patterns, not one string")
    cols = known_columns(prepared)
    missing = unmatched(cols, o.output_variables) if cols is not None else []
    if missing:
        raise SettingError(f"--output-variables {missing[0]}: matches no output of the system "
                           "(component.variable, e.g. plant.x or 'supervisor.*')")


def output_selection(prepared: Prepared, consumer: RowConsumer) -> RowConsumer:
    """``consumer`` behind the rows and columns the options select (itself if all)."""
    from .results.select import OutputSelection

    o = prepared.options
    every = output_every(prepared)
    if every == 1 and not o.output_variables:
        return consumer
    return OutputSelection(consumer, o.output_variables, every)


def column_types(prepared: Prepared) -> dict[str, str]:
    """``component.variable`` -> FMI type of the outputs that are not Real (Integer,
    Enumeration, Boolean): from the variable table for our models, else from the FMU's model
    description (the FMI engine)."""
    out: dict[str, str] = {}
    for name, comp in prepared.spec.components.items():
        itf = INTERFACES.get(comp.model)
        if itf is not None:
            out.update({f"{name}.{v}": itf[v].type for v in itf.output_names
                        if itf[v].type != "Real"})
            continue
        if prepared.options.engine != "fmi":
            continue
        from .fmu import base_type, read_model_description

        md = read_model_description(locate_fmu(prepared.spec, name), name)
        out.update({f"{name}.{v.name}": base_type(v.type) for v in md.modelVariables
                    if v.causality == "output" and base_type(v.type) != "Real"})
    return out


def _check_work(spec: SystemSpec, typed: dict[str, dict[str, object]],
                steps: dict[str, float], overrides: Mapping[str, Mapping[str, object]]) -> None:
    """Refuse a plant whose step needs more RK4 steps than the core allows
    (:data:`auvcosim.model.plant.MAX_SUBSTEPS`), before any unit is made."""
    from .errors import ParameterError
    from .model.plant import substeps
    from .model.variables import PLANT

    for name, comp in spec.components.items():
        if comp.model != PLANT.model:
            continue
        h_int = typed.get(name, {}).get("h_int", PLANT["h_int"].start)
        try:
            substeps(steps[name], float(h_int))  # type: ignore[arg-type]
        except (ParameterError, ZeroDivisionError):
            where = _origin_of(comp, "h_int", overrides.get(name, {}))
            raise ParameterError(f"component {name}{where}: h_int = {h_int} makes "
                                 f"{steps[name]:g} s steps of more than the limit of "
                                 f"{_max_substeps()} RK4 steps; use a larger h_int") from None


def _max_substeps() -> int:
    from .model.plant import MAX_SUBSTEPS

    return MAX_SUBSTEPS


def _origin_of(comp: Any, var: str, overrides: Mapping[str, object]) -> str:
    """Where a parameter's value came from: `` (--set)``, `` (from <file>)`` for an SSV
    file, or ``""`` (the default)."""
    if var in overrides:
        return " (--set)"
    origin = comp.parameter_origin.get(var)
    return f" (from {origin})" if origin and var in comp.parameters else ""
