"""The FMI engine's unit for an FMI 3.0 co-simulation FMU, loaded with fmpy's ``fmpy.fmi3``.

:class:`Fmu3Unit` is an :class:`~auvcosim.cosim.fmi.FmuUnit` whose calls are those of FMI 3.0
(section 4, Co-Simulation): the same unit interface, the same beacon codes, the same one-line
errors, so a loop may mix FMI 2.0 and FMI 3.0 units and run under either algorithm. What
differs from FMI 2.0, and is handled here:

* typed access per FMI 3.0 type (``fmi3GetFloat64``, ``fmi3GetInt32``, ``fmi3GetBoolean``
  (one byte), ...), each call taking ``nValues`` after the buffer;
* ``fmi3EnterInitializationMode`` carries the start and stop time (there is no
  ``SetupExperiment``);
* ``fmi3DoStep`` answers ``terminateSimulation`` and ``earlyReturn``: a unit that asks to stop
  the simulation, or returns early without being allowed to, fails with a message saying so;
* the log callback is a plain C callback (no printf arguments), kept alive by the unit.

Connections carry Float64 values (the SSD's ``Real``): a connected input of another type is
refused, as for FMI 2.0.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import weakref
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FmuCallError, FmuError, SystemDescriptionError
from ..files import extract_archive
from ..fmu import base_type
from . import fmilog
from .fmi import FmuUnit, _log_tail, _raw
from .me import MeUnit
from .sink import Beacon

__all__ = ["Fmu3Unit", "Me3Unit"]

_OK_OR_WARNING = 1
_ERROR = 3
_FATAL = 4

#: FMI 3.0 scalar types the unit reads and sets, with their ctypes (fmi3Boolean is C's bool).
_CTYPES: dict[str, Any] = {
    "Float64": ctypes.c_double, "Float32": ctypes.c_float,
    "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16,
    "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Boolean": ctypes.c_bool,
    "Enumeration": ctypes.c_int64,
}


def _call_name(type_name: str, verb: str) -> str:
    """``fmi3GetFloat64`` ... (an Enumeration is read and set as Int64, FMI 3.0 2.2.6.1)."""
    return f"fmi3{verb}{'Int64' if type_name == 'Enumeration' else type_name}"


def _cleanup3(fmu: Any, folder: str, state: dict[str, bool]) -> None:
    """Free the instance and remove the extracted FMU (also run if a unit is garbage collected)."""
    if not state.get("freed"):
        state["freed"] = True
        try:
            if fmu.component is not None:
                fmu.fmi3FreeInstance(fmu.component)
                fmu.component = None
                fmu.freeLibrary()
        except Exception:  # noqa: BLE001 - freeing must not hide the error that got us here
            pass
    shutil.rmtree(folder, ignore_errors=True)


class _Outputs3:
    """Reads every output of an FMI 3.0 FMU into one float array, one call per type."""

    def __init__(self, outputs: Sequence[Any], component: ctypes.c_void_p, dll: Any,
                 fail: Callable[[str, int], None], slots: Any, code: int):
        self._cp, self._fail, self._slots, self._code = component, fail, slots, code
        self._y = np.zeros(len(outputs))
        groups: dict[str, list[int]] = {}
        for i, v in enumerate(outputs):
            if v.type not in _CTYPES:
                raise FmuError(f"output {v.name}: FMI 3.0 type {v.type} cannot be recorded")
            groups.setdefault(v.type, []).append(i)
        self._calls = []
        for type_name in sorted(groups, key=lambda t: t != "Float64"):  # Float64 first
            idx = groups[type_name]
            vr = (ctypes.c_uint32 * len(idx))(*[outputs[i].valueReference for i in idx])
            buf = (_CTYPES[type_name] * len(idx))()
            call = _call_name(type_name, "Get")
            self._calls.append((_raw(dll, call), call, vr, ctypes.c_size_t(len(idx)), buf,
                                np.ctypeslib.as_array(buf), np.array(idx, dtype=np.intp)))

    def read(self) -> np.ndarray:
        self._slots[1] = self._code  # Beacon.CODE: this unit, reading its outputs
        y = self._y
        for fn, call, vr, n, buf, view, pos in self._calls:
            status = fn(self._cp, vr, n, buf, n)
            if status > _OK_OR_WARNING:
                self._fail(call, status)
            y[pos] = view
        return y


class Fmu3Unit(FmuUnit):
    """An FMI 3.0 co-simulation FMU as a unit of :mod:`auvcosim.cosim.algorithm` (the
    parameters are :class:`~auvcosim.cosim.fmi.FmuUnit`'s)."""

    _API = "fmi3"

    # -- construction ---------------------------------------------------------------------
    def _load(self, md: Any) -> None:
        """Extract, load and instantiate the FMU (FMI 3.0 Co-Simulation, no event mode, no
        early return); bind the FMI functions the unit calls."""
        from fmpy.fmi3 import fmi3LogMessageCallback

        folder = tempfile.mkdtemp(prefix="auvcosim-fmu-")
        try:
            extract_archive(self.path, Path(folder), f"component {self.name}: {self.path}")
        except SystemDescriptionError as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise FmuError(str(exc)) from None
        try:
            self.fmu = self._open(md, folder)
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exception
            shutil.rmtree(folder, ignore_errors=True)
            raise FmuError(f"component {self.name}: cannot load {self.path}: {exc}") from None
        self._logger = fmi3LogMessageCallback(self._log_message)  # kept alive by the unit
        self._finalizer = weakref.finalize(self, _cleanup3, self.fmu, folder, {})
        try:
            self.fmu.instantiate(loggingOn=True, logMessage=self._log_message)
        except Exception:  # noqa: BLE001 - fmpy: "Failed to instantiate FMU"
            self.terminate()
            raise FmuError(f"component {self.name}: {self.path} could not be instantiated"
                           f"{_log_tail(self.log, ' (log: ', ')')}") from None
        self._c = self.fmu.component
        self._cp = ctypes.c_void_p(self._c)
        dll = self.fmu.dll
        self._set_float64 = _raw(dll, "fmi3SetFloat64")
        self._bind_calls(dll)

    def _open(self, md: Any, folder: str) -> Any:
        """The fmpy object of the extracted FMU (an FMI 3.0 co-simulation instance)."""
        from fmpy.fmi3 import FMU3Slave

        return FMU3Slave(guid=md.guid, unzipDirectory=folder,
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)

    def _bind_calls(self, dll: Any) -> None:
        """The calls of the interface's own step (here ``fmi3DoStep`` and its flags)."""
        self._do_step3 = _raw(dll, "fmi3DoStep")
        self._step_flags = [ctypes.c_bool() for _ in range(3)]
        self._last_time = ctypes.c_double()
        self._step_args = (ctypes.c_bool(True), *(ctypes.byref(f) for f in self._step_flags),
                           ctypes.byref(self._last_time))

    def _log_message(self, env: Any, status: int, category: bytes | None,
                     message: bytes | None) -> None:
        try:
            text = message.decode("utf-8", "replace") if message else ""
            cat = category.decode("utf-8", "replace") if category else ""
            cat = "" if cat.startswith("logStatus") else cat
            self.log.append(f"[{fmilog.status_label(status)}] {cat + ': ' if cat else ''}{text}")
        except Exception:  # noqa: BLE001 - an exception must not cross the C boundary
            pass

    def _make_outputs(self, outputs: Sequence[Any]) -> _Outputs3:
        return _Outputs3(outputs, self._cp, self.fmu.dll, self._fail, self._beacon_slots,
                         self._code + 3)

    def _apply_settings(self, settings: dict[str, object], variables: dict[str, Any]) -> None:
        groups: dict[str, list[tuple[str, int, Any]]] = {}
        for var_name, value in settings.items():
            v = self._settable(var_name, variables)
            kind = v.type
            if kind not in _CTYPES and kind != "String":
                raise FmuError(f"{self.name}.{var_name}: FMI 3.0 type {kind} cannot be set")
            groups.setdefault(kind, []).append(
                (var_name, v.valueReference, self._value(v, value, f"{self.name}.{var_name}")))
        for kind, items in groups.items():
            if kind == "String":
                values = (ctypes.c_char_p * len(items))(*[x.encode("utf-8") for _, _, x in items])
            else:
                values = (_CTYPES[kind] * len(items))(*[x for _, _, x in items])
            vr = (ctypes.c_uint32 * len(items))(*[r for _, r, _ in items])
            n = ctypes.c_size_t(len(items))
            call = _call_name(kind, "Set")
            status = _raw(self.fmu.dll, call)(self._cp, vr, n, values, n)
            if status > _OK_OR_WARNING:
                names = ", ".join(name for name, _, _ in items)
                raise FmuError(f"component {self.name}: {call} of {names} returned "
                               f"{fmilog.status_label(status)}"
                               f"{_log_tail(self.log, ' (log: ', ')')}")

    def _value(self, v: Any, value: object, where: str) -> Any:
        from ..model.variables import coerce

        try:
            return coerce(base_type(v.type), value)
        except ValueError as exc:
            raise FmuError(f"{where}: {exc}") from None

    def _slot(self, index: np.ndarray) -> tuple[Any, ...]:
        idx = np.asarray(index, dtype=np.intp).reshape(-1)
        variables = [self._inputs[i] for i in idx]
        bad = [v.name for v in variables if v.type != "Float64"]
        if bad:
            raise FmuCallError(f"{self.name}: only Float64 inputs can be connected "
                               f"({', '.join(bad)})")
        vr = (ctypes.c_uint32 * len(idx))(*[v.valueReference for v in variables])
        buf = (ctypes.c_double * len(idx))()
        slot = (index, vr, ctypes.c_size_t(len(idx)), buf, np.ctypeslib.as_array(buf))
        self._slots[id(index)] = slot
        return slot

    def native_calls(self, h: float) -> Any:
        """Why the compiled runner does not replay this unit: it makes FMI 2.0 calls."""
        return f"{self.name} is an FMI 3.0 FMU (the compiled runner replays FMI 2.0 calls)"

    # -- the unit interface ---------------------------------------------------------------
    def enter_initialization(self, t0: float, stop: float | None = None) -> None:
        self.time = t0
        self._beacon_slots[Beacon.CODE] = self._code + 1
        status = _raw(self.fmu.dll, "fmi3EnterInitializationMode")(
            self._cp, ctypes.c_bool(False), ctypes.c_double(0.0), ctypes.c_double(t0),
            ctypes.c_bool(stop is not None), ctypes.c_double(0.0 if stop is None else stop))
        if status > _OK_OR_WARNING:
            self._fail("fmi3EnterInitializationMode", status)
        self._state = "initialization"

    def exit_initialization(self) -> None:
        """fmi3ExitInitializationMode; fmi3Error (not Fatal) there is the FMU refusing its
        parameters: an :class:`~auvcosim.errors.FmuError` naming the component."""
        self._beacon_slots[Beacon.CODE] = self._code + 1
        status = _raw(self.fmu.dll, "fmi3ExitInitializationMode")(self._cp)
        if status == _ERROR:
            raise FmuError(f"component {self.name}: {self.path.name} refused its parameters "
                           "(fmi3ExitInitializationMode returned error)"
                           f"{_log_tail(self.log)}")
        if status > _OK_OR_WARNING:
            self._fail("fmi3ExitInitializationMode", status)
        self._state = "running"

    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None:
        slot = self._slots.get(id(index))
        if slot is None or slot[0] is not index:
            slot = self._slot(index)
        _, vr, n, buf, view = slot
        view[:] = values
        self._beacon_slots[1] = self._code + 2  # Beacon.CODE: setting inputs
        status = self._set_float64(self._cp, vr, n, buf, n)
        if status > _OK_OR_WARNING:
            self._fail("fmi3SetFloat64", status)

    def do_step(self, t: float, h: float) -> None:
        slots = self._beacon_slots
        slots[1] = self._code + 4  # Beacon.CODE: stepping, from Beacon.TIME
        slots[2] = t
        status = self._do_step3(self._cp, ctypes.c_double(t), ctypes.c_double(h),
                                *self._step_args)
        what = f"fmi3DoStep(t = {t:g} s, h = {h:g} s)"
        if status > _OK_OR_WARNING:
            self._fail(what, status)
        _, terminate, early = self._step_flags
        if terminate.value:
            raise FmuCallError(f"{self.path.name}: {what} asked to terminate the simulation"
                               f"{_log_tail(self.log)}")
        if early.value:
            raise FmuCallError(f"{self.path.name}: {what} returned early at t = "
                               f"{self._last_time.value:g} s (early return was not allowed)")
        self.time = t + h


class Me3Unit(MeUnit, Fmu3Unit):
    """An FMI 3.0 Model Exchange FMU, integrated by our master inside each communication step
    exactly as :class:`~auvcosim.cosim.me.MeUnit` integrates an FMI 2.0 one (RK4 or CVode,
    time and state events, the event iteration): only the calls are FMI 3.0's
    (``fmi3GetContinuousStateDerivatives``, ``fmi3UpdateDiscreteStates``, Boolean flags of one
    byte)."""

    _API = "fmi3"
    _GET_DERIVATIVES = "getContinuousStateDerivatives"
    _NEW_DISCRETE_STATES = "updateDiscreteStates"
    _FLAG = ctypes.c_bool

    def _open(self, md: Any, folder: str) -> Any:
        from fmpy.fmi3 import FMU3Model

        return FMU3Model(guid=md.guid, unzipDirectory=folder,
                         modelIdentifier=md.modelExchange.modelIdentifier,
                         instanceName=self.name)
