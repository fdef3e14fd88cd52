"""The native engine: the cores stepped in process, through the same algorithm as the FMUs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .core import Core
from .errors import InputError
from .plant import Plant
from .supervisor import Supervisor
from .trajectory import Trajectory

__all__ = ["CORES", "CoreUnit"]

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

    def enter_initialization(self, t0: float) -> None:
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
    units = {}
    for name, comp in spec.components.items():
        cls = CORES[comp.model]
        params = {k: v for k, v in settings[name].items() if k in cls.interface.defaults()}
        try:
            core = cls(params)
        except InputError as exc:
            raise type(exc)(f"component {name}: {exc}") from None
        for var, value in settings[name].items():
            if var in core.interface.input_names:
                core._input_start[core.interface.input_names.index(var)] = float(value)
        core.reset()
        units[name] = CoreUnit(name, core)
    return units
