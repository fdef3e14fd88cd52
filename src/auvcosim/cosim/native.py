"""The native engine: the cores stepped in process, through the same algorithm as the FMUs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import InputError
from ..model.adaptive import AdaptiveController
from ..model.core import Core
from ..model.environment import Environment
from ..model.plant import Plant
from ..model.sensor import Sensor
from ..model.supervisor import Supervisor
from ..model.trajectory import Trajectory

__all__ = ["CORES", "CoreUnit", "build_core"]

#: FMU model name -> core class.
CORES: dict[str, type[Core]] = {c.interface.model: c for c in (
    Plant, Supervisor, Trajectory, Environment, Sensor, AdaptiveController)}


class CoreUnit:
    """A core presented as a co-simulation unit (the interface of
    :mod:`auvcosim.cosim.algorithm`)."""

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


def build_core(model: str, component: str, values: dict[str, object]) -> Core:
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
            core._input_start[inputs.index(var)] = float(value)  # type: ignore[arg-type]
    core.reset()
    return core
