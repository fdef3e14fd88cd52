"""Scripted runs: load a system, apply settings, pick an engine, co-simulate.

>>> from auvcosim.simulation import simulate
>>> res = simulate("ssp", engine="native", stop_time=1.0, settings=["plant.TEx=50"])
>>> res["plant.x"][-1]  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import SimpleNamespace

from .cosim import algorithm as master
from .cosim.algorithm import CosimResult, Unit
from .errors import RunFailure, SettingError, SystemDescriptionError
from .model.variables import INTERFACES, coerce
from .ssp.read import load_system, locate_fmu, read_ssv
from .ssp.system import SystemSpec

__all__ = ["SettingError", "parse_pairs", "parse_assignments", "apply_parameter_sets",
           "split_settings", "make_units", "prepare", "simulate", "ENGINES"]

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
                                         parameter_origin=dict(c.parameter_origin))
                  for n, c in spec.components.items()}
    for comp, ssv in (parameter_sets or {}).items():
        if comp not in components:
            raise SettingError(f"--parameter-set {comp}: unknown component "
                               f"(have {', '.join(components)})")
        components[comp].set_parameters(read_ssv(Path(ssv)), str(ssv))
    return dataclasses.replace(spec, components=components)


def _resolve_bank_file(spec: SystemSpec, value: str) -> str:
    """A relative ``bank_file`` is looked up next to the SSD first, then in the working
    directory, so an archive or a system folder can carry its own bank."""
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
                try:
                    value = coerce(var.type, raw)
                except ValueError as exc:
                    raise SettingError(f"{where}: {exc}") from None
                if var_name == "bank_file":
                    value = _resolve_bank_file(spec, str(value))
                merged[var_name] = value
        settings[name] = merged
    return settings


def _check_feedthrough_loops(spec: SystemSpec) -> None:
    """Refuse an algebraic loop among our feedthrough models before any unit is made."""
    stand_ins = {n: SimpleNamespace(feedthrough=INTERFACES[c.model].feedthrough)
                 for n, c in spec.components.items() if c.model in INTERFACES}
    if len(stand_ins) == len(spec.components):
        try:
            master.dependency_order(stand_ins, spec.connections)
        except ValueError as exc:
            raise SystemDescriptionError(f"{spec.origin}: {exc}") from None


def _native_units(spec: SystemSpec, settings: dict[str, dict[str, object]]) -> dict[str, Unit]:
    from .cosim.native import CoreUnit, build_core

    return {name: CoreUnit(name, build_core(comp.model, name, settings[name]))
            for name, comp in spec.components.items()}


def _fmi_units(spec: SystemSpec, settings: dict[str, dict[str, object]]) -> dict[str, Unit]:
    """Every FMU located, read and checked (and our models' parameters checked by building
    their cores: the native engine's one-line messages), before any is loaded."""
    from .cosim.fmi import FmuUnit
    from .cosim.native import CORES, build_core
    from .fmu import check_connectors, read_model_description

    paths = {name: locate_fmu(spec, name) for name in spec.components}
    descriptions = {}
    for name, comp in spec.components.items():
        md = read_model_description(paths[name], name)
        check_connectors(name, comp.connectors, md, paths[name])
        descriptions[name] = md
        if comp.model in CORES:
            build_core(comp.model, name, settings.get(name, {}))
    units: dict[str, Unit] = {}
    try:
        for name, comp in spec.components.items():
            units[name] = FmuUnit(name, paths[name], descriptions[name], settings.get(name, {}),
                                  interface=INTERFACES.get(comp.model))
    except BaseException:
        for unit in units.values():
            unit.terminate()
        raise
    return units


def make_units(spec: SystemSpec, settings: dict[str, dict[str, object]],
               engine: str) -> dict[str, Unit]:
    """One unit per component of ``spec``: a core in process (``native``) or an FMU
    (``fmi``); ``settings`` are typed by :func:`split_settings`."""
    if engine == "native":
        return _native_units(spec, settings)
    if engine == "fmi":
        return _fmi_units(spec, settings)
    raise SettingError(f"unknown engine {engine!r} (choose {', '.join(ENGINES)})")


def simulate(
    system: str | Path | SystemSpec,
    *,
    engine: str = "fmi",
    algorithm: str = "gauss-seidel",
    stop_time: float | None = None,
    base_step: float | None = None,
    steps: Mapping[str, float] | None = None,
    settings: Iterable[str] | Mapping[str, Mapping[str, object]] = (),
    parameter_sets: Mapping[str, str | Path] | None = None,
    observer: Callable[[int, float, dict[str, Unit]], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
    variant: str | None = None,
) -> CosimResult:
    """Run the system and return its result (raises :class:`auvcosim.errors.RunFailure` with
    the partial result if a unit fails mid-run, :class:`auvcosim.errors.InputError` on bad
    input). ``variant`` picks one of the archive's or folder's SSDs
    (:mod:`auvcosim.ssp.variants`; default ``SystemStructure.ssd``). ``result.extra`` holds
    the ``engine``, the ``variant`` and the components' ``models``."""
    prepared = prepare(system, engine=engine, algorithm=algorithm, stop_time=stop_time,
                       base_step=base_step, steps=steps, settings=settings,
                       parameter_sets=parameter_sets, variant=variant)
    units = make_units(prepared.spec, prepared.settings, engine)
    extra = dict(engine=engine, variant=prepared.spec.variant,
                 models={n: c.model for n, c in prepared.spec.components.items()})
    try:
        result = _run(prepared, units, observer, progress)
    except RunFailure as exc:
        exc.result.extra.update(extra)
        raise
    result.extra.update(extra)
    return result


def _run(prepared: Prepared, units: dict[str, Unit],
         observer: Callable[[int, float, dict[str, Unit]], None] | None,
         progress: Callable[[int, int], None] | None) -> CosimResult:
    return master.run(units, prepared.spec.connections, algorithm=prepared.algorithm,
                         observer=observer, progress=progress, start=prepared.start,
                         stop=prepared.stop, base_step=prepared.base_step,
                         steps=prepared.steps)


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


def prepare(system: str | Path | SystemSpec, *, engine: str = "fmi",
            algorithm: str = "gauss-seidel", stop_time: float | None = None,
            base_step: float | None = None, steps: Mapping[str, float] | None = None,
            settings: Iterable[str] | Mapping[str, Mapping[str, object]] = (),
            parameter_sets: Mapping[str, str | Path] | None = None,
            variant: str | None = None, source: str = "--set") -> Prepared:
    """Everything :func:`simulate` checks before a unit is made (``variant``: one of the
    archive's SSDs; ``source`` names where the settings came from in messages, see
    :func:`split_settings`)."""
    if engine not in ENGINES:
        raise SettingError(f"unknown engine {engine!r} (choose {', '.join(ENGINES)})")
    if algorithm not in master.ALGORITHMS:
        raise SettingError(f"unknown algorithm {algorithm!r} (choose "
                           f"{', '.join(master.ALGORITHMS)})")
    if isinstance(system, SystemSpec):
        if variant not in (None, system.variant):
            raise SettingError(f"--variant {variant}: the system given is already loaded as "
                               f"variant {system.variant}")
        spec = system
    else:
        spec = load_system(system, variant)
    spec = apply_parameter_sets(spec, parameter_sets)
    _check_feedthrough_loops(spec)
    overrides = settings if isinstance(settings, Mapping) else parse_assignments(settings)
    typed = split_settings(spec, overrides, engine, source)
    base = spec.base_step if base_step is None else float(base_step)
    all_steps = {n: (c.step if c.step is not None else base) for n, c in spec.components.items()}
    for comp, h in (steps or {}).items():
        if comp not in spec.components:
            raise SettingError(f"--step {comp}: unknown component (have "
                               f"{', '.join(spec.components)})")
        all_steps[comp] = float(h)
    stop = spec.stop_time if stop_time is None else float(stop_time)
    try:
        master.check_steps(all_steps, base, spec.start_time, stop)
    except ValueError as exc:
        raise SettingError(str(exc)) from None
    for comp, h in all_steps.items():
        n = (stop - spec.start_time) / h
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise SettingError(f"--stop-time {stop:g}: not a whole number of {comp}'s steps "
                               f"({h:g} s); a step would run past the stop time")
    return Prepared(spec=spec, settings=typed, overrides=overrides, algorithm=algorithm,
                    start=spec.start_time, stop=stop, base_step=base, steps=all_steps)
