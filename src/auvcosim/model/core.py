"""The common shape of the three cores: parameters in, inputs set, outputs read, steps taken.

A core is the numerical model of one FMU with no FMI in it. The FMU wrappers in ``fmu_src/`` and
the native engine drive the same core objects through this interface, so the two engines differ
only in how the calls are transported.

Semantics (FMI 2.0 co-simulation):

* ``outputs()`` are the outputs at the core's current time, for the inputs currently set. For a
  core without direct feedthrough they do not depend on the inputs at all.
* ``do_step(t, h)`` advances from ``t`` to ``t + h`` with the inputs held over the step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import ParameterError, StepError
from .rules import check_parameters
from .variables import Interface

__all__ = ["Core", "Seeded", "StepError", "all_finite"]

def all_finite(a: np.ndarray) -> bool:
    """True if every element of the 1-d float array ``a`` is finite.

    A sum of floats is finite only if every term is (an inf or nan term makes it inf or nan),
    so one Python sum decides the common case; only a non-finite sum, which may also be an
    overflow of finite terms, looks at each element. No numpy warning is raised (a host may turn
    them into errors), and it is three times cheaper than ``np.isfinite(a).all()`` on the short
    vectors of a step.
    """
    values = a.tolist()
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


class Core:
    """Base class: parameter handling, input vector, cached outputs, state round trip."""

    interface: Interface
    _y: np.ndarray | None
    u: np.ndarray
    time: float

    def __init__(self, parameters: Mapping[str, object] | None = None):
        values = self.interface.defaults()
        for name, value in (parameters or {}).items():
            if name not in values:
                raise ParameterError(f"{self.interface.model}: unknown parameter {name!r}")
            values[name] = value
        self.parameters = values
        self._configure(check_parameters(self.interface, values))
        self._input_start = np.array([v.start for v in self.interface.inputs], dtype=float)
        self.reset()

    # -- to implement -------------------------------------------------------------------------
    def _configure(self, p: dict[str, Any]) -> None:
        """Precompute from the parameters ``p``, already checked by the model's rules
        (:mod:`~auvcosim.model.rules`; the checked ones converted to float, int, str)."""
        raise NotImplementedError

    def _reset_state(self) -> None:
        raise NotImplementedError

    def _evaluate(self) -> np.ndarray:
        raise NotImplementedError

    def _step(self, t: float, h: float) -> np.ndarray | None:
        """Commit the step; may return the outputs at ``t + h`` if it has them at hand."""
        raise NotImplementedError

    _state_fields: tuple[str, ...] = ()

    # -- shared -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start values of inputs and state."""
        self.u = self._input_start.copy()
        self.time = 0.0
        self._reset_state()
        self._y = None

    def set_inputs(self, index: Any, values: Any) -> None:
        """``u[index] = values`` (index: int, slice or index array)."""
        self.u[index] = values
        if self.interface.feedthrough:
            self._y = None

    def outputs(self) -> np.ndarray:
        """Outputs at the current time in ``interface.outputs`` order (cached; do not mutate)."""
        y = self._y
        if y is None:
            y = self._y = self._evaluate()
        return y

    def check_step(self, t: float, h: float) -> None:
        """Raise :class:`StepError` if a step ``h`` from ``t`` cannot be taken with these inputs."""
        if not h > 0.0 or not math.isfinite(h):
            raise StepError(f"{self.interface.model}: step size h = {h} must be > 0")
        if not all_finite(self.u):
            names = self.interface.input_names
            bad = [n for n, v in zip(names, self.u, strict=True) if not math.isfinite(v)]
            raise StepError(f"{self.interface.model}: non-finite input {', '.join(bad)} at t = {t}")

    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h``; raises :class:`StepError` on a bad step."""
        self.check_step(t, h)
        self.advance(t, h)

    def advance(self, t: float, h: float) -> None:
        """:meth:`do_step` without :meth:`check_step` (for a caller that has just made it)."""
        y = self._step(t, h)
        self.time = t + h
        self._y = y

    def get_state(self) -> dict[str, Any]:
        """A deep copy of everything that changes while stepping."""
        state: dict[str, Any] = {"u": self.u.copy(), "time": self.time}
        for f in self._state_fields:
            v = getattr(self, f)
            state[f] = v.copy() if isinstance(v, np.ndarray) else v
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`get_state` (the state is copied, not shared)."""
        self.u = state["u"].copy()
        self.time = state["time"]
        for f in self._state_fields:
            v = state[f]
            setattr(self, f, v.copy() if isinstance(v, np.ndarray) else v)
        self._y = None


class Seeded:
    """A core's random stream (a numpy ``Generator``, ``self._rng``): list ``"rng_state"`` in
    ``_state_fields`` and the stream's state goes with the FMU state (a JSON-able dict)."""

    _rng: np.random.Generator

    @property
    def rng_state(self) -> dict[str, Any]:
        return dict(self._rng.bit_generator.state)

    @rng_state.setter
    def rng_state(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state
