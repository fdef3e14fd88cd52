"""The FMI engine: every component an fmpy ``FMU2Slave``, stepped by :mod:`auvcosim.cosim`.

:func:`make_units` turns a loaded system (:class:`auvcosim.ssp.SystemSpec`) into
:class:`FmuUnit` objects with the same small interface as the native engine's cores, so both
engines run the one algorithm in :func:`auvcosim.cosim.run`.

Where the FMUs are found
------------------------
A component's ``source`` (``resources/AuvPlant.fmu``) is resolved relative to the SSD:

* ``.ssp`` archive: inside the archive (nothing else is searched; an archive is self-contained);
* ``.ssd`` file or a folder (``ssp/``, where the FMUs are not committed): next to the SSD first,
  then in ``build/fmus/`` (where ``python build_fmus.py`` puts them) relative to the current
  directory, then ``build/fmus/`` next to the SSD's folder (so ``auvcosim simulate
  /path/to/repo/ssp`` works from anywhere). If none exists: :class:`FmuNotFoundError`
  ``FMU not found: ...`` (exit code 2).

Per step an :class:`FmuUnit` makes one ``fmi2SetReal`` per connected source, one ``fmi2DoStep``
and one ``fmi2GetReal`` (plus one ``fmi2GetInteger`` if it has Integer outputs), called directly
on fmpy's ctypes function pointers with value-reference and value buffers allocated once.
"""

from __future__ import annotations

import atexit
import ctypes
import itertools
import math
import shutil
import weakref
import zipfile
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .ssp import ComponentSpec, SystemDescriptionError, SystemSpec
from .variables import INTERFACES, Interface, coerce

__all__ = [
    "FMU_FALLBACK_DIR",
    "FmuError",
    "FmuNotFoundError",
    "FmuCallError",
    "locate_fmu",
    "read_fmu",
    "check_connectors",
    "FmuUnit",
    "make_units",
]

#: Where ``build_fmus.py`` puts the FMUs; searched when the SSD's folder does not hold them.
FMU_FALLBACK_DIR = Path("build") / "fmus"

_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_OK_OR_WARNING = 1
_FATAL = 4


class FmuError(SystemDescriptionError):
    """An FMU that cannot be used: not there, not FMI 2.0 co-simulation, or not matching the
    system description or the settings (names the component and the FMU file)."""


class FmuNotFoundError(FmuError):
    """A component's FMU file does not exist where the system description says."""


class FmuCallError(RuntimeError):
    """An FMI call that failed while running (names the FMU, the call, its time and log)."""


def _label(status: int) -> str:
    return _STATUS[status] if 0 <= status < len(_STATUS) else f"status {status}"


# ------------------------------------------------------------------------------ locating


def locate_fmu(spec: SystemSpec, component: str) -> Path:
    """The FMU file of ``component``; see the module docstring for the search order."""
    source = spec.components[component].source
    primary = spec.root / source
    if primary.is_file():
        return primary
    name = Path(source).name
    looked = [primary]
    if spec._tmp is None:  # not an extracted .ssp archive
        for candidate in (FMU_FALLBACK_DIR / name, spec.root.parent / FMU_FALLBACK_DIR / name):
            if candidate.is_file():
                return candidate
            if candidate.resolve() not in {p.resolve() for p in looked}:
                looked.append(candidate)
        where = f"looked in {', '.join(str(p) for p in looked)}; build them with " \
                f"`python build_fmus.py --out {FMU_FALLBACK_DIR}`"
    else:
        where = f"not in the archive {spec.origin or spec.path}"
    raise FmuNotFoundError(f"FMU not found: {source} (component {component}; {where})")


def read_fmu(path: Path, component: str):
    """The FMU's model description (fmpy's ``ModelDescription``); must be FMI 2.0 co-simulation."""
    from fmpy import read_model_description

    try:
        md = read_model_description(str(path), validate=False)
    except zipfile.BadZipFile:
        raise FmuError(f"component {component}: {path} is not an FMU (zip) archive") from None
    except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exception for a bad description
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise FmuError(f"component {component}: {path}: unreadable model description ({msg})") \
            from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise FmuError(f"component {component}: {path} is not an FMI 2.0 co-simulation FMU "
                       f"(fmiVersion {md.fmiVersion})")
    return md


def check_connectors(comp: ComponentSpec, md, path: Path) -> None:
    """Every SSD connector of ``comp`` must be a variable of the FMU with the same causality."""
    variables = {v.name: v for v in md.modelVariables}
    for name, kind in comp.connectors.items():
        v = variables.get(name)
        if v is None:
            raise FmuError(f"component {comp.name}: connector {name!r} is not a variable of "
                           f"{path}")
        if kind is not None and v.causality != kind:
            raise FmuError(f"component {comp.name}: connector {name} is an {kind} in the SSD but "
                           f"an {v.causality} in {path}")


# ------------------------------------------------------------------------------ the unit


def _coerce(v, value, where: str):
    """A setting as the model description's type of ``v`` wants it."""
    try:
        return coerce(v.type, value)
    except ValueError as exc:
        raise FmuError(f"{where}: {exc}") from None


# FMU log messages. fmpy's native logger proxy (which formats the printf-style arguments that
# ctypes cannot pass to Python) forwards to ONE process-wide Python logger, so every FMU gets the
# same dispatcher and a unique componentEnvironment that routes its messages to its own log.
_LOGS: dict[int, deque] = {}
_ENVIRONMENTS = itertools.count(1)
_DISPATCHER = None


def _dispatch(env, instance, status, category, message) -> None:
    try:
        log = _LOGS.get(env or 0)
        if log is None:
            return
        text = message.decode("utf-8", "replace") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        cat = "" if cat.startswith("logStatus") else cat  # the status says it already
        log.append(f"[{_label(status)}] {cat + ': ' if cat else ''}{text}")
    except Exception:  # noqa: BLE001 - an exception must not cross the C boundary
        pass


def _callbacks(log: deque):
    """fmi2CallbackFunctions whose log messages end up in ``log``; returns (struct, env id)."""
    global _DISPATCHER
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    if _DISPATCHER is None:
        _DISPATCHER = fmi2CallbackLoggerTYPE(_dispatch)
    env = next(_ENVIRONMENTS)
    _LOGS[env] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _DISPATCHER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = env
    addLoggerProxy(ctypes.byref(cb))  # (re)points the proxy at _DISPATCHER, cb.logger at it
    return cb, env


def _release_pythonfmu(dll) -> bool:
    """Drop the interpreter state a pythonfmu 0.7 binary keeps (if ``dll`` is one).

    Its binary keeps a global ``std::shared_ptr`` to a state object and resets it again in a
    library destructor. The library is never unloaded (its C++ code has GNU unique symbols, so
    ``dlclose`` leaves it in place), so that destructor runs at process exit, after the C++
    exit handlers have already destroyed the shared pointer: the second reset releases freed
    memory, and with a few dozen FMUs loaded the process now and then aborts at exit with a
    corrupted heap ("corrupted double-linked list"; valgrind: invalid read in
    ``finalizePythonInterpreter`` of a block freed by ``__run_exit_handlers``). Calling the
    binary's own ``finalizePythonInterpreter`` while the process is alive resets the pointer
    cleanly; both later resets then find it empty. Instances still alive keep their own reference.
    """
    try:
        fn = dll.finalizePythonInterpreter
    except AttributeError:
        return False
    fn.argtypes, fn.restype = [], None
    fn()
    return True


def release_pythonfmu_states() -> int:
    """:func:`_release_pythonfmu` for every FMU binary loaded in this process (also those that
    fmpy or libcosim loaded); registered to run at interpreter exit. Returns how many."""
    import os

    try:
        with open("/proc/self/maps") as f:
            fields = [line.split(None, 5) for line in f]
        paths = {p[5].strip() for p in fields if len(p) == 6}
    except OSError:  # not Linux: the binaries are unloaded normally
        return 0
    count = 0
    for path in sorted(paths):
        path = path.removesuffix(" (deleted)")
        if "/binaries/" not in path or not path.endswith(".so"):
            continue
        try:  # a handle to the loaded library only (RTLD_NOLOAD), never loads a new one
            dll = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue
        count += _release_pythonfmu(dll)
    return count


atexit.register(release_pythonfmu_states)


def _cleanup(fmu, folder: str, state: dict, env: int | None = None) -> None:
    """Free the instance and remove the extracted FMU (also run if a unit is garbage collected)."""
    if not state.get("freed"):
        state["freed"] = True
        try:
            if fmu.component is not None:
                fmu.fmi2FreeInstance(fmu.component)
                fmu.component = None
                _release_pythonfmu(fmu.dll)
                fmu.freeLibrary()
        except Exception:  # noqa: BLE001 - freeing must not hide the error that got us here
            pass
    _LOGS.pop(env, None)
    shutil.rmtree(folder, ignore_errors=True)


class FmuUnit:
    """An FMI 2.0 co-simulation FMU presented as a unit of :mod:`auvcosim.cosim`.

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
    """

    def __init__(self, name: str, path: Path, md=None, settings: Mapping | None = None,
                 interface: Interface | None = None, log_size: int = 20):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        self.name = name
        self.path = Path(path)
        md = read_fmu(self.path, name) if md is None else md
        self.model_description = md
        self.log: deque[str] = deque(maxlen=log_size)
        self.time = math.nan
        self._fatal = False
        self._state = "instantiated"

        variables = {v.name: v for v in md.modelVariables}
        if interface is not None:
            missing = [n for n in interface.input_names + interface.output_names
                       if n not in variables]
            if missing:
                raise FmuError(f"component {name}: {self.path} lacks {', '.join(missing)} of "
                               f"{interface.model}")
            inputs = [variables[n] for n in interface.input_names]
            outputs = [variables[n] for n in interface.output_names]
        else:
            inputs = [v for v in md.modelVariables if v.causality == "input"]
            outputs = [v for v in md.modelVariables if v.causality == "output"
                       and v.type != "String"]
        self.input_names = tuple(v.name for v in inputs)
        self.output_names = tuple(v.name for v in outputs)
        self.feedthrough = self._feedthrough(md, inputs, interface)
        self._inputs = inputs

        folder = extract(str(self.path))
        self._folder = str(folder)
        state: dict = {}
        try:
            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._folder,
                                 modelIdentifier=md.coSimulation.modelIdentifier,
                                 instanceName=name)
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exception
            shutil.rmtree(self._folder, ignore_errors=True)
            raise FmuError(f"component {name}: cannot load {self.path}: {exc}") from None
        cb, env = _callbacks(self.log)
        self._callbacks = cb
        self._finalizer = weakref.finalize(self, _cleanup, self.fmu, self._folder, state, env)
        try:
            self.fmu.instantiate(callbacks=cb, loggingOn=True)
        except Exception:  # noqa: BLE001 - fmpy: "Failed to instantiate model"
            self.terminate()
            raise FmuError(f"component {name}: {self.path} could not be instantiated"
                           f"{self._log_tail(' (log: ', ')')}") from None

        f = self.fmu._functions
        self._c = self.fmu.component
        self._cp = ctypes.c_void_p(self._c)  # the component as a ctypes object, made once
        dll = self.fmu.dll

        def raw(name: str):
            """``fmi2Get*``/``fmi2Set*(c, vr[], nvr, value[])`` without argtypes: called with
            ctypes objects made once (component, buffers, sizes), so ctypes converts nothing
            (fmpy's pointer argtypes check and convert every argument: a quarter of a call)."""
            fn = type(f[name])((name, dll))
            fn.restype = ctypes.c_int
            return fn

        self._set_real, self._get_real = raw("fmi2SetReal"), raw("fmi2GetReal")
        self._get_int, self._get_bool = raw("fmi2GetInteger"), raw("fmi2GetBoolean")
        self._do_step = f["fmi2DoStep"]

        try:
            self._apply_settings(dict(settings or {}), variables)
        except BaseException:
            self.terminate()
            raise
        self._prepare_outputs(outputs)
        self._slots: dict[int, tuple] = {}

    # -- construction helpers ------------------------------------------------------------
    @staticmethod
    def _feedthrough(md, inputs: Sequence, interface: Interface | None) -> bool:
        """True if some output depends directly on an input (FMI ModelStructure)."""
        if not inputs:
            return False
        unknowns = md.outputs
        if unknowns and all(u.dependencies is not None for u in unknowns):
            input_ids = {id(v) for v in inputs}
            return any(id(d) in input_ids for u in unknowns for d in u.dependencies)
        if interface is not None:
            return interface.feedthrough
        return True  # FMI 2.0: no dependencies declared means "depends on everything"

    def _apply_settings(self, settings: dict, variables: dict) -> None:
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2String, fmi2ValueReference

        groups: dict[str, list] = {"Real": [], "Integer": [], "Boolean": [], "String": []}
        for var_name, value in settings.items():
            where = f"{self.name}.{var_name}"
            v = variables.get(var_name)
            if v is None:
                raise FmuError(f"{where}: {self.path.name} has no variable {var_name!r}")
            if v.causality not in ("parameter", "input") or v.variability == "constant":
                raise FmuError(f"{where}: {v.causality} {v.variability} variable of "
                               f"{self.path.name} cannot be set")
            kind = "Integer" if v.type == "Enumeration" else v.type
            groups.setdefault(kind, []).append((var_name, v.valueReference,
                                                _coerce(v, value, where)))
        ctypes_of = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean,
                     "String": fmi2String}
        for kind, items in groups.items():
            if not items:
                continue
            values = [x.encode("utf-8") if kind == "String" else x for _, _, x in items]
            vr = (fmi2ValueReference * len(items))(*[r for _, r, _ in items])
            buf = (ctypes_of[kind] * len(items))(*values)
            status = self.fmu._functions[f"fmi2Set{kind}"](self._c, vr, len(items), buf)
            if status > _OK_OR_WARNING:
                names = ", ".join(n for n, _, _ in items)
                raise FmuError(f"component {self.name}: fmi2Set{kind} of {names} returned "
                               f"{_label(status)}{self._log_tail(' (log: ', ')')}")

    def _prepare_outputs(self, outputs: Sequence) -> None:
        from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

        n = len(outputs)
        real = [i for i, v in enumerate(outputs) if v.type == "Real"]
        ints = [i for i, v in enumerate(outputs) if v.type in ("Integer", "Enumeration")]
        bools = [i for i, v in enumerate(outputs) if v.type == "Boolean"]
        self._y = np.zeros(n)
        self._all_real = len(real) == n

        def buffers(idx, ctype):
            vr = (fmi2ValueReference * len(idx))(*[outputs[i].valueReference for i in idx])
            buf = (ctype * len(idx))()
            view = np.ctypeslib.as_array(buf) if idx else np.zeros(0)
            return vr, ctypes.c_size_t(len(idx)), buf, view, np.array(idx, dtype=np.intp)

        self._out_real = buffers(real, fmi2Real)
        # the other types, read after the reals (fmi2Boolean is an int)
        self._out_other = [(fn, call, *buffers(idx, fmi2Integer))
                           for idx, fn, call in ((ints, self._get_int, "fmi2GetInteger"),
                                                 (bools, self._get_bool, "fmi2GetBoolean"))
                           if idx]

    def _slot(self, index: np.ndarray) -> tuple:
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

    # -- logging and failures -------------------------------------------------------------
    def _log_tail(self, before: str = "; log: ", after: str = "", n: int = 3,
                  limit: int = 600) -> str:
        """The last ``n`` log messages on one line (tracebacks reduced to their last line)."""
        if not self.log:
            return ""
        parts = []
        for entry in list(self.log)[-n:]:
            lines = [ln.strip() for ln in entry.splitlines() if ln.strip()]
            if not lines:
                continue
            head = lines[0] if len(lines) == 1 else f"{lines[0]} ... {lines[-1]}"
            parts.append(head)
        text = " | ".join(parts)
        if len(text) > limit:
            text = "..." + text[-limit:]
        return f"{before}{text}{after}"

    def _fail(self, call: str, status: int) -> None:
        if status >= _FATAL:
            self._fatal = True
        raise FmuCallError(f"{self.path.name}: {call} returned {_label(status)}"
                           f"{self._log_tail()}")

    # -- the unit interface ---------------------------------------------------------------
    def enter_initialization(self, t0: float, stop: float | None = None) -> None:
        self.time = t0
        self._call("setupExperiment", lambda: self.fmu.fmi2SetupExperiment(
            self._c, 0, 0.0, t0, int(stop is not None), 0.0 if stop is None else stop))
        self._call("enterInitializationMode", lambda: self.fmu.fmi2EnterInitializationMode(
            self._c))
        self._state = "initialization"

    def exit_initialization(self) -> None:
        self._call("exitInitializationMode",
                   lambda: self.fmu.fmi2ExitInitializationMode(self._c))
        self._state = "running"

    def _call(self, what: str, fn) -> None:
        from fmpy.fmi1 import FMICallException

        try:
            fn()
        except FMICallException as exc:
            self._fail(f"fmi2{what[0].upper()}{what[1:]}", exc.status)

    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None:
        slot = self._slots.get(id(index))
        if slot is None or slot[0] is not index:
            slot = self._slot(index)
        _, vr, n, buf, view = slot
        view[:] = values
        status = self._set_real(self._cp, vr, n, buf)
        if status > _OK_OR_WARNING:
            self._fail("fmi2SetReal", status)

    def get_outputs(self) -> np.ndarray:
        vr, n, buf, view, pos = self._out_real
        if n.value:
            status = self._get_real(self._cp, vr, n, buf)
            if status > _OK_OR_WARNING:
                self._fail("fmi2GetReal", status)
        if self._all_real:
            return view
        y = self._y
        y[pos] = view
        for fn, call, vr, n, buf, view, pos in self._out_other:
            status = fn(self._cp, vr, n, buf)
            if status > _OK_OR_WARNING:
                self._fail(call, status)
            y[pos] = view
        return y

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._c, t, h, 1)
        if status > _OK_OR_WARNING:
            self._fail(f"fmi2DoStep(t = {t:g} s, h = {h:g} s)", status)
        self.time = t + h

    def terminate(self) -> None:
        """Terminate (if initialised and not fatal), free the instance, remove the extraction."""
        if self._finalizer is None or not self._finalizer.alive:
            return
        try:
            if self._state != "instantiated" and not self._fatal:
                self.fmu.fmi2Terminate(self._c)
        except Exception:  # noqa: BLE001 - still free the instance
            pass
        finally:
            self._finalizer()


# ------------------------------------------------------------------------------ the system


def _check_values(model: str, component: str, values: dict) -> None:
    """For our models, build the core with these parameters: the same checks and one-line
    messages as the native engine, before any FMU is loaded."""
    from .native import CORES, build_core

    if model in CORES:
        build_core(model, component, values)


def make_units(spec: SystemSpec, settings: dict[str, dict[str, object]]) -> dict[str, FmuUnit]:
    """One :class:`FmuUnit` per component of ``spec``.

    ``settings`` maps component -> {name: value} (ParameterBindings and ``--set`` merged and
    typed by :func:`auvcosim.simulation.split_settings`). Raises :class:`FmuError` (an
    :class:`~auvcosim.errors.InputError`) for an FMU that is missing or does not fit.
    """
    paths = {name: locate_fmu(spec, name) for name in spec.components}
    descriptions = {}
    for name, comp in spec.components.items():
        md = read_fmu(paths[name], name)
        check_connectors(comp, md, paths[name])
        descriptions[name] = md
        _check_values(comp.model, name, settings.get(name, {}))
    units: dict[str, FmuUnit] = {}
    try:
        for name, comp in spec.components.items():
            units[name] = FmuUnit(name, paths[name], descriptions[name], settings.get(name, {}),
                                  interface=INTERFACES.get(comp.model))
    except BaseException:
        for unit in units.values():
            unit.terminate()
        raise
    return units
