"""The FMI engine's unit: an FMI 2.0 co-simulation FMU loaded with fmpy, stepped by
:mod:`auvcosim.cosim.algorithm`.

:class:`FmuUnit` has the same small interface as the native engine's
:class:`~auvcosim.cosim.native.CoreUnit`, so both engines run the one algorithm.

Per step an :class:`FmuUnit` makes one ``fmi2SetReal`` per connected source, one ``fmi2DoStep``
and one ``fmi2GetReal`` (plus one ``fmi2GetInteger`` if it has Integer outputs), called directly
on ctypes function pointers of the FMU's library, with value-reference and value buffers
allocated once.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
import weakref
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FmuCallError, FmuError, SystemDescriptionError
from ..files import extract_archive
from ..fmu import read_model_description
from ..model.variables import Interface, coerce
from . import fmilog
from .sink import CODES_PER_UNIT, Beacon

__all__ = ["FmuUnit", "NativeCalls"]

_OK_OR_WARNING = 1
_ERROR = 3
_FATAL = 4


def _raw(dll: Any, name: str) -> Any:
    """``name`` of ``dll`` as a ctypes function returning ``int`` with no argtypes: called with
    ctypes objects made once (component, buffers, sizes), so ctypes converts nothing (argtypes
    that check and convert every argument cost a quarter of a call)."""
    return ctypes.CFUNCTYPE(ctypes.c_int)((name, dll))


def _coerce(v: Any, value: object, where: str) -> Any:
    """A setting as the model description's type of ``v`` wants it."""
    try:
        return coerce(v.type, value)
    except ValueError as exc:
        raise FmuError(f"{where}: {exc}") from None


def _log_tail(log: deque[str], before: str = "; log: ", after: str = "", n: int = 3,
              limit: int = 600) -> str:
    """The last ``n`` log messages on one line (tracebacks reduced to their last line)."""
    if not log:
        return ""
    parts = []
    for entry in list(log)[-n:]:
        lines = [ln.strip() for ln in entry.splitlines() if ln.strip()]
        if lines:
            parts.append(lines[0] if len(lines) == 1 else f"{lines[0]} ... {lines[-1]}")
    text = " | ".join(parts)
    if len(text) > limit:
        text = "..." + text[-limit:]
    return f"{before}{text}{after}"


def _needed_to_run(name: str) -> bool:
    """An FMU's entry that loading it on this platform needs: not its sources, not its
    documentation, not the binaries of other platforms (fmpy loads ``binaries/<platform>``)."""
    from fmpy import platform, platform_tuple

    top, _, rest = name.partition("/")
    if top in ("sources", "documentation"):
        return False
    return top != "binaries" or rest.split("/", 1)[0] in (platform, platform_tuple, "")


def _cleanup(fmu: Any, folder: str, state: dict[str, bool], env: int | None = None) -> None:
    """Free the instance and remove the extracted FMU (also run if a unit is garbage collected)."""
    if not state.get("freed"):
        state["freed"] = True
        try:
            if fmu.component is not None:
                fmu.fmi2FreeInstance(fmu.component)
                fmu.component = None
                fmilog.release_pythonfmu(fmu.dll)
                fmu.freeLibrary()
        except Exception:  # noqa: BLE001 - freeing must not hide the error that got us here
            pass
    fmilog.forget(env)
    shutil.rmtree(folder, ignore_errors=True)


def feedthrough(md: Any, inputs: Sequence[Any], interface: Interface | None) -> bool:
    """True if some output depends directly on an input (FMI ModelStructure)."""
    if not inputs:
        return False
    if interface is not None:  # ours: the table says what a communication point sees (an ME
        return interface.feedthrough  # ModelStructure also lists continuous-time dependencies)
    unknowns = md.outputs
    if unknowns and all(u.dependencies is not None for u in unknowns):
        input_ids = {id(v) for v in inputs}
        return any(id(d) in input_ids for u in unknowns for d in u.dependencies)
    return True  # FMI 2.0: no dependencies declared means "depends on everything"


def address(fn: Any) -> int:
    """The address of a ctypes function (what a compiled runner calls)."""
    value = ctypes.cast(fn, ctypes.c_void_p).value
    if not value:
        raise FmuCallError("an FMI function has no address")
    return int(value)


@dataclass
class NativeCalls:
    """What the compiled runner (:mod:`auvcosim.cosim.runner`) needs to call a unit: the
    instance, the addresses of the FMI functions fmpy loaded, the unit's beacon code, its
    outputs as ``(call, value references, positions)`` per FMI type (in the order the unit
    reads them), and the value reference of each input (None: not Real). ``me`` holds the
    Model Exchange state (:meth:`auvcosim.cosim.me.MeUnit.native_calls`)."""

    component: int
    functions: dict[str, int]
    code: int
    outputs: list[tuple[str, list[int], list[int]]]
    input_vrs: list[int | None]
    me: dict[str, Any] = field(default_factory=dict)


class _Outputs:
    """Reads every output of an FMU into one float array, one call per variable type."""

    def __init__(self, outputs: Sequence[Any], component: ctypes.c_void_p,
                 functions: Mapping[str, Any], fail: Callable[[str, int], None],
                 slots: Any, code: int):
        from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

        self._cp, self._fail = component, fail
        self._slots, self._code = slots, code
        n = len(outputs)
        real = [i for i, v in enumerate(outputs) if v.type == "Real"]
        ints = [i for i, v in enumerate(outputs) if v.type in ("Integer", "Enumeration")]
        bools = [i for i, v in enumerate(outputs) if v.type == "Boolean"]
        self._y = np.zeros(n)
        self._all_real = len(real) == n

        def buffers(idx: list[int], ctype: Any) -> tuple[Any, ...]:
            vr = (fmi2ValueReference * len(idx))(*[outputs[i].valueReference for i in idx])
            buf = (ctype * len(idx))()
            view = np.ctypeslib.as_array(buf) if idx else np.zeros(0)
            return vr, ctypes.c_size_t(len(idx)), buf, view, np.array(idx, dtype=np.intp)

        self._get_real = functions["fmi2GetReal"]
        self._real = buffers(real, fmi2Real)
        # the other types, read after the reals (fmi2Boolean is an int)
        self._other: list[tuple[Any, ...]] = [
            (functions[call], call, *buffers(idx, fmi2Integer))
            for idx, call in ((ints, "fmi2GetInteger"), (bools, "fmi2GetBoolean")) if idx]

    def layout(self) -> list[tuple[str, list[int], list[int]]]:
        """``(call, value references, positions)`` of each call :meth:`read` makes."""
        vr, n, _, _, pos = self._real
        out = [("fmi2GetReal", list(vr), [int(i) for i in pos])] if n.value else []
        for _, call, vr, _, _, _, pos in self._other:
            out.append((call, list(vr), [int(i) for i in pos]))
        return out

    def read(self) -> np.ndarray:
        self._slots[1] = self._code  # Beacon.CODE: this unit, reading its outputs
        vr, n, buf, view, pos = self._real
        if n.value:
            status = self._get_real(self._cp, vr, n, buf)
            if status > _OK_OR_WARNING:
                self._fail("fmi2GetReal", status)
        if self._all_real:
            return view
        y = self._y
        y[pos] = view
        for fn, call, vr, n, buf, view, pos in self._other:
            status = fn(self._cp, vr, n, buf)
            if status > _OK_OR_WARNING:
                self._fail(call, status)
            y[pos] = view
        return y


class FmuUnit:
    """An FMI 2.0 co-simulation FMU presented as a unit of :mod:`auvcosim.cosim.algorithm`.

    Parameters
    ----------
    name
        Component (instance) name.
    path
        The ``.fmu`` file.
    md
        Its model description (read if None).
    settings
        ``{variable: value}`` for parameters and start values of unconnected inputs, set in
        the *instantiated* state (FMI 2.0 section 4.2.4), each checked against the model
        description and converted to the variable's type.
    interface
        Our table for the model, if it is one of ours: fixes the order of inputs and outputs
        (the same as the native engine) and the feedthrough flag when the FMU declares no
        output dependencies.
    log_size
        How many of the FMU's log messages to keep for error messages.
    beacon, uid
        Where every FMI call is announced (:class:`~auvcosim.cosim.sink.Beacon`, as unit
        ``uid``) before it is made, so a supervising process can name the unit and call that
        crashed or hung.
    """

    #: The prefix of the FMI calls named by version (``fmi3`` in :mod:`auvcosim.cosim.fmi3`).
    _API = "fmi2"

    def __init__(self, name: str, path: Path, md: Any = None,
                 settings: Mapping[str, object] | None = None,
                 interface: Interface | None = None, log_size: int = 20,
                 beacon: Beacon | None = None, uid: int = 0):
        self.name = name
        self._beacon_slots = (beacon or Beacon()).slots
        self._code = CODES_PER_UNIT * uid
        self._beacon_slots[Beacon.CODE] = self._code  # loading
        self.path = Path(path)
        md = read_model_description(self.path, name) if md is None else md
        self.model_description = md
        self.log: deque[str] = deque(maxlen=log_size)
        self.time = math.nan
        self._fatal = False
        self._state = "instantiated"
        self._finalizer: weakref.finalize | None = None

        variables = {v.name: v for v in md.modelVariables}
        inputs, outputs = self._bind(md, variables, interface)
        self.input_names = tuple(v.name for v in inputs)
        self.output_names = tuple(v.name for v in outputs)
        self.feedthrough = feedthrough(md, inputs, interface)
        self._inputs = inputs
        self._load(md)
        try:
            self._apply_settings(dict(settings or {}), variables)
        except BaseException:
            self.terminate()
            raise
        self._outputs = self._make_outputs(outputs)
        self.get_outputs: Callable[[], np.ndarray] = self._outputs.read
        self._slots: dict[int, tuple[Any, ...]] = {}

    # -- construction ---------------------------------------------------------------------
    def _bind(self, md: Any, variables: dict[str, Any],
              interface: Interface | None) -> tuple[list[Any], list[Any]]:
        """The input and output variables, in our table's order if the model is ours."""
        if interface is None:
            return ([v for v in md.modelVariables if v.causality == "input"],
                    [v for v in md.modelVariables if v.causality == "output"
                     and v.type not in ("String", "Binary", "Clock")])
        missing = [n for n in interface.input_names + interface.output_names
                   if n not in variables]
        if missing:
            raise FmuError(f"component {self.name}: {self.path} lacks {', '.join(missing)} of "
                           f"{interface.model}")
        return ([variables[n] for n in interface.input_names],
                [variables[n] for n in interface.output_names])

    def _load(self, md: Any) -> None:
        """Extract, load and instantiate the FMU; bind the FMI functions the unit calls."""
        folder = tempfile.mkdtemp(prefix="auvcosim-fmu-")
        try:
            extract_archive(self.path, Path(folder), f"component {self.name}: {self.path}",
                            only=_needed_to_run)
        except SystemDescriptionError as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise FmuError(str(exc)) from None
        state: dict[str, bool] = {}
        try:
            self.fmu = self._open(md, folder)
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exception
            shutil.rmtree(folder, ignore_errors=True)
            raise FmuError(f"component {self.name}: cannot load {self.path}: {exc}") from None
        cb, env = fmilog.callbacks(self.log, self.name)
        self._callbacks = cb
        self._finalizer = weakref.finalize(self, _cleanup, self.fmu, folder, state, env)
        self._beacon_slots[Beacon.CODE] = self._code + 6  # fmi2Instantiate
        try:
            self.fmu.instantiate(callbacks=cb, loggingOn=True)
            self._beacon_slots[Beacon.CODE] = self._code  # loading: the parameters next
        except Exception:  # noqa: BLE001 - fmpy: "Failed to instantiate model"
            self.terminate()
            raise FmuError(f"component {self.name}: {self.path} could not be instantiated"
                           f"{_log_tail(self.log, ' (log: ', ')')}") from None
        self._c = self.fmu.component
        self._cp = ctypes.c_void_p(self._c)  # the component as a ctypes object, made once
        dll = self.fmu.dll
        self._functions = {name: _raw(dll, name) for name in (
            "fmi2SetReal", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2SetInteger",
            "fmi2SetBoolean", "fmi2SetString")}
        self._set_real = self._functions["fmi2SetReal"]
        self._bind_calls(dll)

    def _open(self, md: Any, folder: str) -> Any:
        """The fmpy object of the extracted FMU (a co-simulation slave)."""
        from fmpy.fmi2 import FMU2Slave

        return FMU2Slave(guid=md.guid, unzipDirectory=folder,
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)

    def _bind_calls(self, dll: Any) -> None:
        """The calls of the interface's own step (here ``fmi2DoStep``)."""
        self._do_step = dll.fmi2DoStep  # fmpy gave it its argtypes
        self._do_step.restype = ctypes.c_int

    def _make_outputs(self, outputs: Sequence[Any]) -> Any:
        """What reads the outputs (an object with ``read() -> array``), made once."""
        return _Outputs(outputs, self._cp, self._functions, self._fail, self._beacon_slots,
                        self._code + 3)

    def _settable(self, var_name: str, variables: dict[str, Any]) -> Any:
        """The variable ``var_name``, if a setting may set it (a parameter or an input that is
        not constant); else :class:`~auvcosim.errors.FmuError` naming it."""
        where = f"{self.name}.{var_name}"
        v = variables.get(var_name)
        if v is None:
            raise FmuError(f"{where}: {self.path.name} has no variable {var_name!r}")
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            raise FmuError(f"{where}: {v.causality} {v.variability} variable of "
                           f"{self.path.name} cannot be set")
        return v

    def _apply_settings(self, settings: dict[str, object], variables: dict[str, Any]) -> None:
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2String, fmi2ValueReference

        groups: dict[str, list[tuple[str, int, Any]]] = {}
        for var_name, value in settings.items():
            where = f"{self.name}.{var_name}"
            v = self._settable(var_name, variables)
            kind = "Integer" if v.type == "Enumeration" else v.type
            groups.setdefault(kind, []).append((var_name, v.valueReference,
                                                _coerce(v, value, where)))
        ctypes_of = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean,
                     "String": fmi2String}
        for kind, items in groups.items():
            values = [x.encode("utf-8") if kind == "String" else x for _, _, x in items]
            vr = (fmi2ValueReference * len(items))(*[r for _, r, _ in items])
            buf = (ctypes_of[kind] * len(items))(*values)
            status = self._functions[f"fmi2Set{kind}"](self._cp, vr, ctypes.c_size_t(len(items)),
                                                       buf)
            if status > _OK_OR_WARNING:
                names = ", ".join(n for n, _, _ in items)
                raise FmuError(f"component {self.name}: fmi2Set{kind} of {names} returned "
                               f"{fmilog.status_label(status)}"
                               f"{_log_tail(self.log, ' (log: ', ')')}")

    def _slot(self, index: np.ndarray) -> tuple[Any, ...]:
        """Value-reference and value buffers for one index array of the master (made once)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        idx = np.asarray(index, dtype=np.intp).reshape(-1)
        variables = [self._inputs[i] for i in idx]
        bad = [v.name for v in variables if v.type != "Real"]
        if bad:
            raise FmuCallError(f"{self.name}: only Real inputs can be connected ({', '.join(bad)})")
        vr = (fmi2ValueReference * len(idx))(*[v.valueReference for v in variables])
        buf = (fmi2Real * len(idx))()
        slot = (index, vr, ctypes.c_size_t(len(idx)), buf, np.ctypeslib.as_array(buf))
        self._slots[id(index)] = slot
        return slot

    # -- the compiled runner --------------------------------------------------------------
    def native_calls(self, h: float) -> NativeCalls | str:
        """What the compiled runner needs to replay this unit with steps of ``h``, or why it
        cannot (a sentence)."""
        if self._state != "running":
            return f"{self.name} is not initialised"
        functions = {name: address(fn) for name, fn in self._functions.items()}
        step = getattr(self, "_do_step", None)  # (a Model Exchange unit has none)
        functions["fmi2DoStep"] = address(step) if step is not None else 0
        return NativeCalls(
            component=int(self._c), functions=functions, code=self._code,
            outputs=self._outputs.layout(),
            input_vrs=[v.valueReference if v.type == "Real" else None for v in self._inputs])

    def native_done(self, time: float, state: Mapping[str, Any]) -> None:
        """The compiled runner has stepped this unit to ``time`` (``state``: see
        :meth:`native_calls`)."""
        self.time = time

    # -- failures -------------------------------------------------------------------------
    def _fail(self, call: str, status: int) -> None:
        if status >= _FATAL:
            self._fatal = True
        raise FmuCallError(f"{self.path.name}: {call} returned {fmilog.status_label(status)}"
                           f"{_log_tail(self.log)}")

    def _call(self, what: str, fn: Callable[[], object]) -> None:
        from fmpy.fmi1 import FMICallException

        try:
            fn()
        except FMICallException as exc:
            self._fail(f"fmi2{what[0].upper()}{what[1:]}", exc.status)

    # -- the unit interface ---------------------------------------------------------------
    def enter_initialization(self, t0: float, stop: float | None = None) -> None:
        self.time = t0
        self._beacon_slots[Beacon.CODE] = self._code + 1
        self._call("setupExperiment", lambda: self.fmu.fmi2SetupExperiment(
            self._c, 0, 0.0, t0, int(stop is not None), 0.0 if stop is None else stop))
        self._beacon_slots[Beacon.CODE] = self._code + 7  # fmi2EnterInitializationMode
        self._call("enterInitializationMode", lambda: self.fmu.fmi2EnterInitializationMode(
            self._c))
        self._state = "initialization"

    def exit_initialization(self) -> None:
        """fmi2ExitInitializationMode; an FMU that answers fmi2Error (not Fatal) refuses its
        parameters (FMI 2.0 section 4.2.4: they are checked there): that is bad input, an
        :class:`~auvcosim.errors.FmuError` naming the component, with the FMU's messages."""
        from fmpy.fmi1 import FMICallException

        self._beacon_slots[Beacon.CODE] = self._code + 8  # fmi2ExitInitializationMode
        try:
            self.fmu.fmi2ExitInitializationMode(self._c)
        except FMICallException as exc:
            if exc.status != _ERROR:
                self._fail("fmi2ExitInitializationMode", exc.status)
            raise FmuError(f"component {self.name}: {self.path.name} refused its parameters "
                           "(fmi2ExitInitializationMode returned error)"
                           f"{_log_tail(self.log)}") from None
        self._state = "running"

    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None:
        slot = self._slots.get(id(index))
        if slot is None or slot[0] is not index:
            slot = self._slot(index)
        _, vr, n, buf, view = slot
        view[:] = values
        self._beacon_slots[1] = self._code + 2  # Beacon.CODE: setting inputs
        status = self._set_real(self._cp, vr, n, buf)
        if status > _OK_OR_WARNING:
            self._fail("fmi2SetReal", status)

    def do_step(self, t: float, h: float) -> None:
        slots = self._beacon_slots
        slots[1] = self._code + 4  # Beacon.CODE: stepping, from Beacon.TIME
        slots[2] = t
        status = self._do_step(self._c, t, h, 1)
        if status > _OK_OR_WARNING:
            self._fail(f"fmi2DoStep(t = {t:g} s, h = {h:g} s)", status)
        self.time = t + h

    def terminate(self) -> None:
        """Terminate (if initialised and not fatal), free the instance, remove the extraction."""
        if self._finalizer is None or not self._finalizer.alive:
            return
        self._beacon_slots[Beacon.CODE] = self._code + 5
        try:
            if self._state != "instantiated" and not self._fatal:
                getattr(self.fmu, f"{self._API}Terminate")(self._c)
        except Exception:  # noqa: BLE001 - still free the instance
            pass
        finally:
            self._finalizer()
