"""The native engine: the cores stepped in process, through the same algorithm as the FMUs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .core import Core
from .errors import InputError
from .plant import Plant
from .supervisor import Supervisor
from .trajectory import Trajectory

__all__ = ["CORES", "CoreUnit", "build_core", "make_units"]

#: FMU model name -> core class.
CORES: dict[str, type[Core]] = {c.interface.model: c for c in (Plant, Supervisor, Trajectory)}


class CoreUnit:
    """A core presented as a co-simulation unit (the interface of :mod:`auvcosim.cosim`)."""

    def __init__(self, name: str, core: Core):
        self.name = name
        self.core = core
        self.input_names = core.interface.input_names
        self.output_names = core.interface.output_names
        self.feedthrough = core.interface.feedthrough
        # the per-step calls go straight to the core (no extra call per step)
        self.set_inputs: Callable[[np.ndarray, np.ndarray], None] = core.set_inputs
        self.get_outputs: Callable[[], np.ndarray] = core.outputs
        self.do_step: Callable[[float, float], None] = core.do_step

    def enter_initialization(self, t0: float, stop: float | None = None) -> None:
        self.core.time = t0

    def exit_initialization(self) -> None:
        pass

    def terminate(self) -> None:
        pass


def make_units(spec, settings: dict[str, dict[str, object]]) -> dict[str, CoreUnit]:
    """Units for every component of ``spec`` (a :class:`~auvcosim.ssp.SystemSpec`).

    ``settings`` maps component -> {name: value} for parameters and start values of unconnected
    inputs, already checked by :func:`auvcosim.simulation.split_settings`.
    """
    return {name: CoreUnit(name, build_core(comp.model, name, settings[name]))
            for name, comp in spec.components.items()}


def build_core(model: str, component: str, values: dict) -> Core:
    """The core of ``model`` with these parameters and input start values; a bad value raises
    the core's :class:`~auvcosim.errors.InputError` prefixed with the component's name."""
    cls = CORES[model]
    params = {k: v for k, v in values.items() if k in cls.interface.defaults()}
    try:
        core = cls(params)
    except InputError as exc:
        raise type(exc)(f"component {component}: {exc}") from None
    inputs = core.interface.input_names
    for var, value in values.items():
        if var in inputs:
            core._input_start[inputs.index(var)] = float(value)
    core.reset()
    return core
