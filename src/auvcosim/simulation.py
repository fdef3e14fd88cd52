"""Scripted runs: load a system, apply settings, pick an engine, co-simulate.

>>> from auvcosim.simulation import simulate
>>> res = simulate("ssp", engine="native", stop_time=1.0, settings=["plant.TEx=50"])
>>> res["plant.x"][-1]  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from . import cosim
from .cosim import CosimResult
from .errors import InputError
from .ssp import SystemDescriptionError, SystemSpec, load_system, read_ssv
from .variables import INTERFACES, coerce

__all__ = ["SettingError", "parse_assignments", "split_settings", "simulate", "ENGINES"]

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


def split_settings(spec: SystemSpec, overrides: Mapping[str, Mapping[str, object]]) -> dict:
    """Merge ParameterBindings and overrides into ``{component: {name: typed value}}``.

    Every name must be a parameter or an unconnected input of its component (checked against the
    variable table of the component's model).
    """
    connected = {(c.dst, c.dst_var) for c in spec.connections}
    settings: dict[str, dict[str, object]] = {}
    for comp in overrides:
        if comp not in spec.components:
            raise SettingError(f"--set {comp}.*: unknown component {comp!r} "
                               f"(have {', '.join(spec.components)})")
    for name, comp in spec.components.items():
        itf = INTERFACES.get(comp.model)
        if itf is None:
            raise SystemDescriptionError(f"{spec.path}: component {name}: unknown model "
                                         f"{comp.model!r} (source {comp.source})")
        merged = {}
        for origin, values in (("parameter set", comp.parameters),
                               ("--set", overrides.get(name, {}))):
            for var_name, raw in values.items():
                where = f"{origin} {name}.{var_name}"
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
                    merged[var_name] = coerce(var.type, raw)
                except ValueError as exc:
                    raise SettingError(f"{where}: {exc}") from None
        settings[name] = merged
    return settings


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
    spec = system if isinstance(system, SystemSpec) else load_system(system)
    for comp, ssv in (parameter_sets or {}).items():
        if comp not in spec.components:
            raise SettingError(f"--parameter-set {comp}: unknown component")
        spec.components[comp].parameters.update(read_ssv(Path(ssv)))
    overrides = parse_assignments(settings) if not isinstance(settings, Mapping) else settings
    typed = split_settings(spec, overrides)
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
    units = _engine(engine)(spec, typed)
    result = cosim.run(units, spec.connections, start=spec.start_time, stop=stop, base_step=base,
                       steps=all_steps, algorithm=algorithm, observer=observer, progress=progress)
    result.extra["engine"] = engine
    return result
