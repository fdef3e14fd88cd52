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

from . import cosim
from .cosim import CosimResult
from .errors import InputError
from .ssp import SystemDescriptionError, SystemSpec, load_system, read_ssv
from .variables import INTERFACES, coerce

__all__ = ["SettingError", "parse_assignments", "apply_parameter_sets", "split_settings",
           "prepare", "simulate", "ENGINES"]

ENGINES = ("fmi", "native")


class SettingError(InputError):
    """A ``--set``, ``--step`` or parameter-set entry that does not fit the system."""


def parse_assignments(items: Iterable[str], what: str = "--set") -> dict[str, dict[str, str]]:
    """``["plant.M11=100", ...]`` -> ``{"plant": {"M11": "100"}}``."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        comp, dot, name = key.strip().partition(".")
        if not sep or not dot or not comp or not name:
            raise SettingError(f"{what} {item!r}: expected COMPONENT.NAME=VALUE")
        out.setdefault(comp, {})[name] = value.strip()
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
                   engine: str = "native") -> dict:
    """Merge ParameterBindings and overrides into ``{component: {name: typed value}}``.

    For our models every name must be a parameter or an unconnected input (checked against the
    variable table). A model that is not ours can only run on the FMI engine, which checks its
    settings against the FMU's model description; its values pass through untyped.
    """
    connected = {(c.dst, c.dst_var) for c in spec.connections}
    settings: dict[str, dict[str, object]] = {}
    for comp in overrides:
        if comp not in spec.components:
            raise SettingError(f"--set {comp}.*: unknown component {comp!r} "
                               f"(have {', '.join(spec.components)})")
    for name, comp in spec.components.items():
        itf = INTERFACES.get(comp.model)
        sets = (("parameter set", comp.parameters), ("--set", overrides.get(name, {})))
        if itf is None:
            if engine != "fmi":
                raise SystemDescriptionError(
                    f"{spec.origin}: component {name}: model {comp.model!r} (source "
                    f"{comp.source}) has no native core; use --engine fmi")
            settings[name] = {k: v for _, values in sets for k, v in values.items()}
            continue
        merged = {}
        for origin, values in sets:
            for var_name, raw in values.items():
                if origin == "parameter set":
                    origin = f"parameter set {comp.parameter_origin.get(var_name, '')}".rstrip()
                where = f"{origin}: {name}.{var_name}"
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
                    value = _resolve_bank_file(spec, value)
                merged[var_name] = value
        settings[name] = merged
    return settings


def _check_feedthrough_loops(spec: SystemSpec) -> None:
    """Refuse an algebraic loop among our feedthrough models before any unit is made."""
    stand_ins = {n: SimpleNamespace(feedthrough=INTERFACES[c.model].feedthrough)
                 for n, c in spec.components.items() if c.model in INTERFACES}
    if len(stand_ins) == len(spec.components):
        try:
            cosim.dependency_order(stand_ins, spec.connections)
        except ValueError as exc:
            raise SystemDescriptionError(f"{spec.origin}: {exc}") from None


def _engine(engine: str) -> Callable:
    if engine == "native":
        from .native import make_units
    elif engine == "fmi":
        from .master import make_units
    else:
        raise SettingError(f"unknown engine {engine!r} (choose {', '.join(ENGINES)})")
    return make_units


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
    observer: Callable | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CosimResult:
    """Run the system and return its result (raises :class:`auvcosim.cosim.RunFailure` with the
    partial result if a unit fails mid-run)."""
    spec, typed, run_args = prepare(system, engine=engine, algorithm=algorithm,
                                    stop_time=stop_time, base_step=base_step, steps=steps,
                                    settings=settings, parameter_sets=parameter_sets)
    units = _engine(engine)(spec, typed)
    result = cosim.run(units, spec.connections, algorithm=algorithm, observer=observer,
                       progress=progress, **run_args)
    result.extra["engine"] = engine
    return result


def prepare(system, *, engine="fmi", algorithm="gauss-seidel", stop_time=None, base_step=None,
            steps=None, settings=(), parameter_sets=None):
    """Everything :func:`simulate` checks before a unit is made: returns the system (with the
    parameter sets applied), the typed settings per component and the arguments of
    :func:`auvcosim.cosim.run` (start, stop, base_step, steps)."""
    if engine not in ENGINES:
        raise SettingError(f"unknown engine {engine!r} (choose {', '.join(ENGINES)})")
    if algorithm not in cosim.ALGORITHMS:
        raise SettingError(f"unknown algorithm {algorithm!r} (choose "
                           f"{', '.join(cosim.ALGORITHMS)})")
    spec = system if isinstance(system, SystemSpec) else load_system(system)
    spec = apply_parameter_sets(spec, parameter_sets)
    _check_feedthrough_loops(spec)
    overrides = parse_assignments(settings) if not isinstance(settings, Mapping) else settings
    typed = split_settings(spec, overrides, engine)
    base = spec.base_step if base_step is None else float(base_step)
    all_steps = {n: (c.step if c.step is not None else base) for n, c in spec.components.items()}
    for comp, h in (steps or {}).items():
        if comp not in spec.components:
            raise SettingError(f"--step {comp}: unknown component (have "
                               f"{', '.join(spec.components)})")
        all_steps[comp] = float(h)
    stop = spec.stop_time if stop_time is None else float(stop_time)
    try:
        cosim.check_steps(all_steps, base, spec.start_time, stop)
    except ValueError as exc:
        raise SettingError(str(exc)) from None
    for comp, h in all_steps.items():
        n = (stop - spec.start_time) / h
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise SettingError(f"--stop-time {stop:g}: not a whole number of {comp}'s steps "
                               f"({h:g} s); a step would run past the stop time")
    return spec, typed, {"start": spec.start_time, "stop": stop, "base_step": base,
                         "steps": all_steps}
