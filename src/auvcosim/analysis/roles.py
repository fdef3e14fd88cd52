"""Report runs addressed by role: the reports name the shipped components, systems need not.

The reports (:mod:`auvcosim.analysis.reproduce`, :mod:`auvcosim.analysis.beyond`) are written
against the shipped loop's names: settings such as ``supervisor.alpha=0`` and columns such as
``plant.x``. A user's system may call its components anything (``hull``, ``brain``); the
components are found by their FMU model (:meth:`auvcosim.ssp.system.SystemSpec.roles`), the
settings are renamed to the system's components before the run and the result's columns back
to the shipped names after it, so one report code serves every naming.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from ..errors import SystemDescriptionError
from ..model.variables import ROLE_MODELS, SUPERVISOR
from ..results.summary import with_role_names
from ..simulation import RunOptions, simulate
from ..ssp.read import load_system
from ..ssp.system import SystemSpec

__all__ = ["SHIPPED_NAMES", "loop_names", "simulate_by_role"]

#: Role -> the shipped component that plays it (the names the reports use).
SHIPPED_NAMES = {"plant": "plant", "controller": "supervisor", "trajectory": "trajectory"}


def loop_names(system: str | Any) -> dict[str, str]:
    """Shipped name -> the system's component, for a closed loop of the unfalsified
    supervisor (what the reports study); :class:`SystemDescriptionError` naming the system if
    a role is missing or the controller is another model."""
    spec = system if isinstance(system, SystemSpec) else load_system(system)
    try:
        roles = spec.roles()
        where = spec.origin or spec.path
        missing = [r for r in SHIPPED_NAMES if r not in roles]
        if missing:
            models = ", ".join(" or ".join(ROLE_MODELS[r]) for r in missing)
            raise SystemDescriptionError(f"{where}: the report needs a {', '.join(missing)} "
                                         f"(models {models})")
        controller = spec.components[roles["controller"]]
        if controller.model != SUPERVISOR.model:
            raise SystemDescriptionError(f"{where}: the report studies the {SUPERVISOR.model}; "
                                         f"its controller {controller.name} is a "
                                         f"{controller.model}")
        return {SHIPPED_NAMES[r]: roles[r] for r in SHIPPED_NAMES}
    finally:
        if spec is not system:
            spec.close()


def _renamed(key: str, names: Mapping[str, str]) -> str:
    comp, dot, rest = key.partition(".")
    return f"{names.get(comp, comp)}{dot}{rest}"


def simulate_by_role(system: Any, settings: Iterable[str] = (),
                     steps: Mapping[str, float] | None = None,
                     names: Mapping[str, str] | None = None, stop_time: float | None = None,
                     observer: Any = None) -> Any:
    """:func:`auvcosim.simulation.simulate` on the native engine with ``settings`` and
    ``steps`` in shipped names (``supervisor.seed=2``); the result's columns are named the
    shipped way too. ``names`` is :func:`loop_names` of the system (looked up if None);
    ``observer`` sees the system's own unit names."""
    names = dict(names) if names is not None else loop_names(system)
    options = RunOptions(engine="native", settings=[_renamed(s, names) for s in settings],
                         steps={_renamed(k, names): v for k, v in (steps or {}).items()},
                         stop_time=stop_time)
    res = simulate(system, options, observer=observer)
    res.data = with_role_names(res.data, {shipped: comp for shipped, comp in names.items()})
    return res
