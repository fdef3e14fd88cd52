"""A core as an FMI 2.0 co-simulation slave: the FMI twin of the native engine's unit
(``auvcosim.cosim.native.CoreUnit``).

``fmu_src/<Model>.py`` holds one small :class:`CoreSlave` subclass per FMU that names its core
class; everything else is here, generated from the core's
:class:`~auvcosim.model.variables.Interface` (the one declaration of every variable), so the FMU
surface cannot drift from the native engine.

Life cycle (FMI 2.0 co-simulation)
----------------------------------
* *instantiated*: parameters and inputs take their start values from ``variables.py``; the
  master may set them.
* ``enter_initialization_mode``: the core is built from the parameters set so far, at the start
  time of ``setup_experiment``, so outputs are available while the master propagates values in
  initialization mode. If a parameter is still bad, building waits (the master may fix it).
* ``exit_initialization_mode``: the core is rebuilt if a parameter changed since; a bad parameter
  is logged (status error, message naming the variable) and raised. pythonfmu 0.7 turns every
  Python exception into ``fmi2Fatal`` (there is no path to ``fmi2Error`` from Python).
* ``do_step(t, h)``: rejected with ``fmi2Discard`` and a log message (the state stays at ``t``)
  when ``h <= 0``, ``t`` is not the FMU's current time, an input is not finite, or the state the
  step would commit is not finite.
* ``fmi2Reset``: pythonfmu builds a fresh instance, so every value is back at its start value.
* FMU state: :meth:`_get_fmu_state` / :meth:`_set_fmu_state` wrap the core's ``get_state`` /
  ``set_state`` (plus parameters and mode); serialisation is JSON with exact float round trip.

pythonfmu 0.7 quirks handled here
---------------------------------
* It only passes log messages on when the instance was created with ``loggingOn``.
* Its binary mishandles reference counts in two places, both fatal for the host process:
  see :func:`keep_module_alive` (second ``fmi2Instantiate``) and :func:`_fatal_safe`
  (``fmi2FreeInstance`` after an ``fmi2Fatal``).
"""

from __future__ import annotations

import ctypes
import functools
import json
import math
from collections.abc import Callable, Sequence
from typing import Any, NoReturn, TypeVar, cast

import numpy as np
from pythonfmu import Fmi2Slave, Integer, Real, String
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

from . import __version__
from .core import Core, all_finite
from .errors import InputError, StepError

__all__ = ["CoreSlave", "keep_module_alive", "state_to_bytes", "state_from_bytes"]

_VARIABLE_TYPES = {"Real": Real, "Integer": Integer, "String": String}
_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "discrete": Fmi2Variability.discrete,
                "continuous": Fmi2Variability.continuous}

# Instance modes (FMI 2.0 co-simulation state machine, as far as the wrapper cares).
INSTANTIATED, INITIALIZATION, STEPPING = "instantiated", "initialization", "stepping"

# Relative tolerance on the communication point: the master's t_k = t0 + k*h and the FMU's
# accumulated t + h agree to rounding, not bit for bit.
_TIME_TOL = 1e-9


def keep_module_alive(namespace: dict[str, Any]) -> None:
    """Work around a reference-count bug of pythonfmu 0.7's FMU binary; call it at module level
    of every FMU script as ``keep_module_alive(globals())``.

    On each ``fmi2Instantiate`` the binary re-executes the script's source in the module's
    namespace (to find the Fmi2Slave class) and then releases one reference to that namespace
    that it never took (``Py_DECREF`` of the borrowed ``PyModule_GetDict``). A script whose
    namespace holds few references (one that only imports its class) is freed after one or two
    instances and the next ``fmi2Instantiate`` crashes. This call runs again at each of those
    re-executions and takes one reference that nothing owns, which exactly balances the
    binary's extra release (the one taken at the first, ordinary import keeps the namespace of
    a loaded FMU script alive for the life of the process).
    """
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))


_Method = TypeVar("_Method", bound=Callable[..., Any])
#: Where a value reference's value lives: indices into the outputs or inputs, or a slice.
_Plan = np.ndarray | slice


def _fatal_safe(method: _Method) -> _Method:
    """Let an exception out of an FMI entry point without corrupting the host's memory.

    pythonfmu 0.7's binary turns an exception into ``fmi2Fatal`` and on the way releases its
    references to the slave class, the instance and its log queue; ``fmi2FreeInstance`` later
    releases them a second time (use after free: the host crashes soon after). Inside an FMU
    (``self._in_fmu``) this takes one extra reference to each of the three before the exception
    leaves, so the two releases end exactly at zero and the instance is freed cleanly.
    """

    @functools.wraps(method)
    def wrapper(self: CoreSlave, *args: Any) -> Any:
        try:
            return method(self, *args)
        except BaseException:
            self._keep_references()
            raise

    return cast(_Method, wrapper)


def _evaluate(core: Core) -> np.ndarray:
    """``core.outputs()``, also in a host that turns numpy's floating-point warnings into errors
    (pytest with ``filterwarnings = error``): non-finite values are handled by explicit checks."""
    try:
        return core.outputs()
    except RuntimeWarning:
        with np.errstate(all="ignore"):
            return core.outputs()


# ------------------------------------------------------------------------------ state codec


def _encode(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": value.dtype.str, "shape": value.shape}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v) for v in value]}
    if isinstance(value, dict):
        return {str(k): _encode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_encode(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _decode(obj: dict[str, Any]) -> Any:
    if "__ndarray__" in obj:
        return np.array(obj["__ndarray__"], dtype=obj["dtype"]).reshape(obj["shape"])
    if "__tuple__" in obj:
        return tuple(obj["__tuple__"])
    return obj


def state_to_bytes(state: dict[str, Any]) -> bytes:
    """JSON bytes of an FMU state; floats round-trip exactly (``repr``), arrays keep dtype/shape."""
    return json.dumps(_encode(state), separators=(",", ":")).encode("utf-8")


def state_from_bytes(data: bytes) -> dict[str, Any]:
    """Inverse of :func:`state_to_bytes`; bytes it cannot read give ``{"invalid": reason}``
    (rejected by :meth:`CoreSlave._set_fmu_state`: the class-level hook must not raise)."""
    try:
        state: dict[str, Any] = json.loads(bytes(data).decode("utf-8"), object_hook=_decode)
        return state
    except (ValueError, TypeError, KeyError) as exc:
        return {"invalid": f"{type(exc).__name__}: {exc}"}


# ------------------------------------------------------------------------------ the slave


class CoreSlave(Fmi2Slave):
    """Base of the FMU classes; a subclass sets ``core_class`` (and is named like its model)."""

    core_class: type[Core]

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        itf = self.core_class.interface
        if type(self).__name__ != itf.model:
            raise TypeError(f"FMU class {type(self).__name__} must be named like its model "
                            f"{itf.model} (the model identifier)")
        self.interface = itf
        self._in_fmu = "logger" in kwargs  # the FMU binary passes its logger; the builder does not
        self.description = itf.description
        self.version = __version__
        self.author = "auvcosim"

        self._params: dict[str, Any] = itf.defaults()
        self._u0 = np.array([v.start for v in itf.inputs], dtype=float)
        self._core: Core | None = None
        self._built: dict[str, Any] | None = None  # parameters the core was built from
        self._mode = INSTANTIATED
        self._t0 = 0.0
        self._t_stop: float | None = None  # stop time of setupExperiment, if any

        # value reference -> (kind, key); kind p: parameter name, u: input index, y: output index
        self._where: dict[int, tuple[str, Any]] = {}
        inputs, outputs = itf.input_names, itf.output_names
        for v in itf.variables:
            fmi_var = _VARIABLE_TYPES[v.type](
                v.name,
                causality=_CAUSALITY[v.causality],
                variability=_VARIABILITY[v.variability],
                initial=Fmi2Initial.calculated if v.causality == "output" else None,
                description=v.description or None,
                getter=_no_getter, setter=_no_setter,  # get_*/set_* below do the work
            )
            self.register_variable(fmi_var)
            vr = fmi_var.value_reference
            if v.causality == "parameter":
                self._where[vr] = ("p", v.name)
            elif v.causality == "input":
                self._where[vr] = ("u", inputs.index(v.name))
            else:
                self._where[vr] = ("y", outputs.index(v.name))
        self._types = {vr: itf[var.name].type for vr, var in self.vars.items()}
        self._plans: dict[tuple[tuple[int, ...], str, str], np.ndarray | None] = {}
        self._hot: dict[str, tuple[list[int], _Plan | None]] = {}

    # -- life cycle -----------------------------------------------------------------------
    @_fatal_safe
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._t0 = float(start_time)
        self._t_stop = None if stop_time is None else float(stop_time)

    @_fatal_safe
    def enter_initialization_mode(self) -> None:
        self._mode = INITIALIZATION
        try:
            self._build()
        except InputError:
            self._core = None  # maybe fixed in initialization mode; checked at exit

    @_fatal_safe
    def exit_initialization_mode(self) -> None:
        if self._core is None or self._params != self._built:
            try:
                self._build()
            except InputError as exc:
                self._fail(str(exc))
        self._mode = STEPPING

    @_fatal_safe
    def do_step(self, current_time: float, step_size: float) -> bool:
        core = self._core
        model = self.interface.model
        if self._mode != STEPPING or core is None:
            self.log(f"{model}: do_step called before initialization was completed",
                     Fmi2Status.error)
            return False
        t, h = float(current_time), float(step_size)
        if abs(t - core.time) > _TIME_TOL * max(1.0, abs(t)):
            self.log(f"{model}: step from t = {t!r} rejected: the FMU is at t = "
                     f"{core.time!r}", Fmi2Status.discard)
            return False
        stop = self._t_stop
        if stop is not None and t + h > stop + _TIME_TOL * max(1.0, abs(stop)):
            self.log(f"{model}: step from t = {t!r} by h = {h!r} rejected: it ends past "
                     f"the stop time {stop!r} of setupExperiment", Fmi2Status.discard)
            return False
        try:
            core.check_step(t, h)  # step size and inputs
            y = _evaluate(core)  # what the step commits (cached: the master has read it)
            if not all_finite(y):
                bad = [n for n, v in zip(self.interface.output_names, y, strict=True)
                       if not math.isfinite(v)]
                raise StepError(f"{model}: non-finite {', '.join(bad)} at t = {t}; the "
                                "step would commit a non-finite state")
            core.advance(t, h)
        except StepError as exc:
            self.log(f"{exc} (step rejected, state kept at t = {t})", Fmi2Status.discard)
            return False
        return True

    # -- helpers --------------------------------------------------------------------------
    def _keep_references(self) -> None:
        """Before an exception leaves an FMI entry point: see :func:`_fatal_safe`."""
        if self._in_fmu:
            for obj in (type(self), self, self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))

    def _build(self) -> None:
        """(Re)build the core from the current parameters, keeping the inputs set so far."""
        core = self.core_class(dict(self._params))
        u = self._core.u if self._core is not None else self._u0
        core.set_inputs(slice(None), u)
        core.time = self._t0
        self._core = core
        self._built = dict(self._params)

    def _fail(self, message: str) -> NoReturn:
        self.log(message, Fmi2Status.error)
        raise InputError(message)

    def _outputs(self) -> np.ndarray:
        if self._mode != STEPPING and (self._core is None or self._params != self._built):
            try:
                self._build()
            except InputError as exc:
                self._fail(str(exc))
        assert self._core is not None
        return _evaluate(self._core)

    def _check_type(self, vr: int, expected: str) -> tuple[str, Any]:
        where = self._where.get(vr)
        if where is None or self._types[vr] != expected:
            name = self.vars[vr].name if vr in self.vars else f"valueReference {vr}"
            self._fail(f"{self.interface.model}: {name} is not a {expected} variable")
        return where

    def _hot_plan(self, call: str, vrs: Sequence[int], typ: str, kind: str) -> _Plan | None:
        """:meth:`_plan` for the per-step calls of a master, which repeat one list per call:
        the last list and its plan are kept, so a repeat costs one list comparison. The plan is
        a slice where the indices are a contiguous run."""
        hot = self._hot.get(call)
        if hot is not None and hot[0] == vrs:
            return hot[1]
        index = self._plan(vrs, typ, kind)
        plan: _Plan | None = index
        if index is not None and len(index) and np.array_equal(
                index, np.arange(index[0], index[0] + len(index))):
            plan = slice(int(index[0]), int(index[0]) + len(index))
        self._hot[call] = (list(vrs), plan)
        return plan

    def _plan(self, vrs: Sequence[int], typ: str, kind: str) -> np.ndarray | None:
        """Indices (into the outputs or the inputs) if every vr is a ``typ`` of ``kind``, else
        None; cached per value-reference list, as a master repeats the same few lists."""
        key = (tuple(vrs), typ, kind)
        if key in self._plans:
            return self._plans[key]
        where = [self._check_type(vr, typ) for vr in key[0]]
        plan = None
        if where and all(k == kind for k, _ in where):
            plan = np.array([i for _, i in where], dtype=np.intp)
        if len(self._plans) > 256:
            self._plans.clear()
        self._plans[key] = plan
        return plan

    def _set_parameter(self, name: str, value: object) -> None:
        if self._mode == STEPPING:
            self._fail(f"{self.interface.model}: parameter {name} is fixed and cannot be set "
                       "after initialization")
        self._params[name] = value

    # -- getters and setters (what pythonfmu's C layer calls) -----------------------------
    # The per-step calls of a master repeat the last list of the same call: that case is
    # served first (see _hot_plan); any other goes the general way.
    @_fatal_safe
    def get_real(self, vrs: Sequence[int]) -> list[float]:
        hot = self._hot.get("get_real")
        if hot is not None and hot[1] is not None and hot[0] == vrs:
            values: list[float] = self._outputs()[hot[1]].tolist()
            return values
        return self._get_real_any(vrs)

    @_fatal_safe
    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        hot = self._hot.get("set_real")
        if hot is not None and hot[1] is not None and self._core is not None and hot[0] == vrs:
            self._core.set_inputs(hot[1], values)
            return
        self._set_real_any(vrs, values)

    @_fatal_safe
    def get_integer(self, vrs: Sequence[int]) -> list[int]:
        hot = self._hot.get("get_integer")
        if hot is not None and hot[1] is not None and hot[0] == vrs:
            return [round(v) for v in self._outputs()[hot[1]].tolist()]
        return self._get_integer_any(vrs)

    def _get_real_any(self, vrs: Sequence[int]) -> list[float]:
        outputs = self._hot_plan("get_real", vrs, "Real", "y")
        if outputs is not None:  # the per-step call of a master: outputs only
            values: list[float] = self._outputs()[outputs].tolist()
            return values
        out = []
        y = None
        for vr in vrs:
            kind, key = self._check_type(vr, "Real")
            if kind == "y":
                if y is None:
                    y = self._outputs().tolist()
                out.append(y[key])
            elif kind == "u":
                out.append(float((self._core.u if self._core is not None else self._u0)[key]))
            else:
                out.append(float(self._params[key]))
        return out

    def _set_real_any(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        inputs = self._hot_plan("set_real", vrs, "Real", "u")
        if inputs is not None and self._core is not None:  # the per-step call: inputs only
            self._core.set_inputs(inputs, values)
            return
        idx, vals = [], []
        for vr, value in zip(vrs, values, strict=True):
            kind, key = self._check_type(vr, "Real")
            if kind == "u":
                idx.append(key)
                vals.append(value)
            elif kind == "p":
                self._set_parameter(key, float(value))
            else:
                self._fail(f"{self.interface.model}: {self.vars[vr].name} is an output")
        if idx:
            if self._core is not None:
                self._core.set_inputs(idx, vals)
            else:
                self._u0[idx] = vals

    def _get_integer_any(self, vrs: Sequence[int]) -> list[int]:
        outputs = self._hot_plan("get_integer", vrs, "Integer", "y")
        if outputs is not None:  # the per-step call of a master: outputs only
            return [round(v) for v in self._outputs()[outputs].tolist()]
        out = []
        for vr in vrs:
            kind, key = self._check_type(vr, "Integer")
            if kind == "y":
                out.append(int(round(self._outputs()[key])))
            else:
                out.append(int(self._params[key]))
        return out

    @_fatal_safe
    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        for vr, value in zip(vrs, values, strict=True):
            kind, key = self._check_type(vr, "Integer")
            if kind != "p":
                self._fail(f"{self.interface.model}: {self.vars[vr].name} is an output")
            self._set_parameter(key, int(value))

    @_fatal_safe
    def get_string(self, vrs: Sequence[int]) -> list[str]:
        return [str(self._params[self._check_type(vr, "String")[1]]) for vr in vrs]

    @_fatal_safe
    def set_string(self, vrs: Sequence[int], values: Sequence[str]) -> None:
        for vr, value in zip(vrs, values, strict=True):
            self._set_parameter(self._check_type(vr, "String")[1], str(value))

    @_fatal_safe
    def get_boolean(self, vrs: Sequence[int]) -> list[bool]:
        self._fail(f"{self.interface.model} has no Boolean variables")

    @_fatal_safe
    def set_boolean(self, vrs: Sequence[int], values: Sequence[bool]) -> None:
        self._fail(f"{self.interface.model} has no Boolean variables")

    # -- FMU state ------------------------------------------------------------------------
    @_fatal_safe
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "model": self.interface.model,
            "mode": self._mode,
            "t0": self._t0,
            "parameters": dict(self._params),
            "u0": self._u0.copy(),
            "core": self._core.get_state() if self._core is not None else None,
        }

    @_fatal_safe
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if "invalid" in state:
            self._fail(f"{self.interface.model}: unreadable serialized FMU state "
                       f"({state['invalid']})")
        if state.get("model") != self.interface.model:
            self._fail(f"{self.interface.model}: FMU state of {state.get('model')!r} rejected")
        self._mode = state["mode"]
        self._t0 = state["t0"]
        self._u0 = np.array(state["u0"], dtype=float)
        params = dict(state["parameters"])
        if state["core"] is None:
            self._params, self._core, self._built = params, None, None
            return
        if self._core is None or params != self._built:
            self._params = params
            try:
                self._build()
            except InputError as exc:
                self._fail(str(exc))
        self._params = params
        assert self._core is not None  # built above
        self._core.set_state(state["core"])

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        return state_from_bytes(data)


def _no_getter() -> NoReturn:  # pragma: no cover - CoreSlave.get_* never calls it
    raise AssertionError("unreachable")


def _no_setter(value: object) -> NoReturn:  # pragma: no cover - CoreSlave.set_* never calls it
    raise AssertionError("unreachable")
