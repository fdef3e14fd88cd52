"""The FMI engine's unit for FMI 2.0 **Model Exchange** FMUs: integrated inside each
co-simulation step by our master.

:class:`MeUnit` has :class:`~auvcosim.cosim.fmi.FmuUnit`'s interface, so the one algorithm of
:mod:`auvcosim.cosim.algorithm` steps it like a co-simulation FMU. A step from ``t`` to
``t + h``:

* **inputs held**: the inputs set at ``t`` stay over the whole step;
* **integration** of the continuous states, with

  - ``rk4``: classical fixed-step RK4; each stretch between events is split into
    ``ceil(length / h_int)`` equal steps (the plant's own scheme, so an ME plant with the
    same ``h_int`` gives the co-simulation plant's numbers). ``h_int`` defaults to the FMU's
    own ``h_int`` parameter if it has one, else the communication step;
  - ``cvode``: fmpy's CVode (BDF, relative tolerance ``rtol``, absolute ``rtol`` times each
    state's nominal), restarted whenever the inputs changed or an event happened. SUNDIALS
    prints its errors on stderr and its warnings on stdout; here they go to two files of the
    unit's, read into its solver log after every step (:attr:`MeUnit.solver_log`, printed as
    they arrive with ``simulate --verbose``). An FMU call that fails inside CVode's callbacks
    ends the integration (the callback returns "unrecoverable" instead of raising through
    ctypes), and the failure is one :class:`~auvcosim.errors.FmuCallError` naming the
    component, the step and CVode's reason (and the FMU's own last messages);

* **time events** (``nextEventTimeDefined``): the integration stops at the event time, the
  event is handled and the integration goes on; an event within ``1e-9 h`` of the step's end
  is handled at the start of the next step, so the outputs at a communication point are the
  left limits (as our co-simulation plant reports a parameter change at a point);
* **state events** (event indicators, for third parties' FMUs): RK4 finds a sign change after
  each step and locates it by bisection on the step (one RK4 step from the step's start to
  the trial time, to ``1e-13`` of the time), CVode by its root finding; the event is handled
  at the first time found after the crossing;
* the **event iteration**: ``fmi2EnterEventMode``, ``fmi2NewDiscreteStates`` until no new
  discrete states are needed, ``fmi2EnterContinuousTimeMode``, and the states read again;
  also after initialization;
* ``fmi2CompletedIntegratorStep`` after every integrator step (an event if the FMU asks),
  unless the FMU says ``completedIntegratorStepNotNeeded``;
  ``terminateSimulation`` from the FMU ends the run as a failure that names the component;
* **outputs** after the step are at the new time and the new states with the inputs held
  (the master reads a unit without direct feedthrough before it sets its new inputs). At
  the start, such a unit's outputs are those under its inputs' start values: the inputs the
  master passes on in initialization mode reach the FMU right after it (the master sets them
  again then, before the first step), so an ME plant reports at ``t0`` what the
  co-simulation plant does (the force-free acceleration, no force applied yet), although
  in continuous time its acceleration depends on the force directly.
"""

from __future__ import annotations

import ctypes
import functools
import math
import re
import shutil
import tempfile
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FmuCallError, FmuError, one_line
from ..fmu import base_type
from ..model.variables import Interface
from . import fmilog
from .fmi import FmuUnit, NativeCalls, _log_tail, address
from .sink import Beacon

__all__ = ["MeUnit", "ME_SOLVERS", "DEFAULT_RTOL", "MAX_SUBSTEPS", "EVENT_ITERATIONS",
           "EVENTS_PER_STEP"]

ME_SOLVERS = ("rk4", "cvode")
#: CVode's relative tolerance unless one is given.
DEFAULT_RTOL = 1e-6
#: Most RK4 steps one stretch of a communication step may be split into.
MAX_SUBSTEPS = 100_000
#: Most fmi2NewDiscreteStates calls of one event iteration (a model that never settles).
EVENT_ITERATIONS = 1000
#: Most events inside one communication step (a Zeno model: a ball that comes to rest).
EVENTS_PER_STEP = 10_000
_BISECTIONS = 200
_OK_OR_WARNING = 1


@functools.cache
def _cvode_class() -> Any:
    """fmpy's ``CVodeSolver`` whose callbacks never raise through ctypes: an exception in
    the right-hand side or the event indicators (an FMU call that fails) is kept as
    ``failure`` and the callback returns -1, which CVode takes as an unrecoverable failure
    and reports (instead of a Python traceback per call, printed by ctypes, while CVode goes
    on with garbage)."""
    from fmpy.sundials import CVodeSolver

    class Solver(CVodeSolver):
        failure: str | None = None

        def _failed(self, what: str, t: float, exc: BaseException) -> int:
            if self.failure is None:
                text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                self.failure = f"{what} at t = {t:.17g} s: {text}"
            return -1

        def f(self, t: float, y: Any, ydot: Any, user_data: Any) -> int:
            try:
                return int(super().f(t, y, ydot, user_data))
            except Exception as exc:  # noqa: BLE001 - must not cross the C boundary
                return self._failed("the derivatives", t, exc)

        def g(self, t: float, y: Any, gout: Any, user_data: Any) -> int:
            try:
                return int(super().g(t, y, gout, user_data))
            except Exception as exc:  # noqa: BLE001 - must not cross the C boundary
                return self._failed("the event indicators", t, exc)

    return Solver


class _SolverLog:
    """The SUNDIALS logger of one CVode context, pointed at two files in ``folder`` (its
    errors and its warnings, which SUNDIALS prints on stderr and stdout by default) and read
    after every step: each message becomes one line, ``[warning] CVode (<function>): <text>``.
    At most :attr:`MAX_BYTES` are read; beyond that the files are dropped (and that noted)."""

    MAX_BYTES = 16 * 2**20
    _LINE = re.compile(r"^\[(\w+)\](?:\[rank \d+\])?(?:\[[^\]]*\])?\[([^\]]*)\] ?(.*)$")

    def __init__(self, sunctx: Any, folder: Path):
        from fmpy.sundials.libraries import sundials_core as lib

        self._lib = lib
        lib.SUNContext_GetLogger.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
        lib.SUNLogger_SetErrorFilename.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        lib.SUNLogger_SetWarningFilename.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        lib.SUNLogger_Flush.argtypes = [ctypes.c_void_p, ctypes.c_int]
        self.logger = ctypes.c_void_p()
        self.paths = [folder / "errors.log", folder / "warnings.log"]
        self.offsets = [0, 0]
        self.read_bytes = 0
        self.ok = lib.SUNContext_GetLogger(sunctx, ctypes.byref(self.logger)) == 0 \
            and bool(self.logger.value)
        if self.ok:
            lib.SUNLogger_SetErrorFilename(self.logger, str(self.paths[0]).encode())
            lib.SUNLogger_SetWarningFilename(self.logger, str(self.paths[1]).encode())

    def lines(self) -> list[str]:
        """The messages written since the last call."""
        if not self.ok:
            return []
        self._lib.SUNLogger_Flush(self.logger, -1)  # SUN_LOGLEVEL_ALL
        out: list[str] = []
        for i, path in enumerate(self.paths):
            try:
                with path.open("rb") as f:
                    f.seek(self.offsets[i])
                    data = f.read(max(0, self.MAX_BYTES - self.read_bytes))
            except OSError:
                continue
            whole = data[:data.rfind(b"\n") + 1]
            self.offsets[i] += len(whole)
            self.read_bytes += len(whole)
            out += [self._format(ln) for ln in whole.decode("utf-8", "replace").splitlines()
                    if ln.strip()]
        if self.read_bytes >= self.MAX_BYTES:
            for name in ("SUNLogger_SetErrorFilename", "SUNLogger_SetWarningFilename"):
                getattr(self._lib, name)(self.logger, b"/dev/null")
            self.ok = False
            out.append(f"[warning] CVode: more than {self.MAX_BYTES} bytes of messages; "
                       "the rest are dropped")
        return out

    @classmethod
    def _format(cls, line: str) -> str:
        m = cls._LINE.match(line.strip())
        if m is None:
            return f"[info] CVode: {one_line(line.strip())}"
        level, function, text = m.groups()
        return f"[{level.lower()}] CVode ({function}): {one_line(text)}"


class _HeldInputs:
    """fmpy's CVode applies inputs at every root-function call: ours are held (set by the
    master at the communication points)."""

    def apply(self, t: float) -> None:
        pass


def _positive(value: object, what: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise FmuError(f"{what} = {value!r} must be a number > 0") from None
    if not (math.isfinite(x) and x > 0):
        raise FmuError(f"{what} = {value!r} must be a finite number > 0")
    return x


class MeUnit(FmuUnit):
    """An FMI 2.0 Model Exchange FMU as a unit of :mod:`auvcosim.cosim.algorithm` (the
    integration is version-neutral: :class:`~auvcosim.cosim.fmi3.Me3Unit` is the FMI 3.0 one,
    with the calls named by the class attributes below).

    Parameters are those of :class:`~auvcosim.cosim.fmi.FmuUnit`, and

    solver
        ``"rk4"`` (fixed step ``h_int``) or ``"cvode"`` (fmpy's CVode, ``rtol``).
    h_int
        The RK4 step; None: the FMU's ``h_int`` parameter (as set, else its start value) if
        it has one, else the communication step.
    rtol
        CVode's relative tolerance (default :data:`DEFAULT_RTOL`).
    """

    #: The FMI calls whose names differ between versions (fmpy's methods, the C functions).
    _GET_DERIVATIVES = "getDerivatives"
    #: The type of the Boolean flags fmi2CompletedIntegratorStep answers in (fmi2Boolean).
    _FLAG: Any = ctypes.c_int
    _NEW_DISCRETE_STATES = "newDiscreteStates"

    def __init__(self, name: str, path: Path, md: Any = None,
                 settings: Mapping[str, object] | None = None,
                 interface: Interface | None = None, log_size: int = 20,
                 beacon: Beacon | None = None, uid: int = 0, *, solver: str = "rk4",
                 h_int: float | None = None, rtol: float | None = None):
        if solver not in ME_SOLVERS:
            raise FmuError(f"component {name}: unknown Model Exchange solver {solver!r} "
                           f"(choose {', '.join(ME_SOLVERS)})")
        self.solver = solver
        self.rtol = DEFAULT_RTOL if rtol is None else _positive(rtol, f"component {name}: rtol")
        if md is None:
            from ..fmu import read_model_description

            md = read_model_description(Path(path), name, "me")
        if md.modelExchange is None:
            raise FmuError(f"component {name}: {path} has no Model Exchange interface")
        self.h_int = self._default_h_int(name, md, settings or {}, h_int)
        self.nx = len(md.derivatives)
        self.nz = int(md.numberOfEventIndicators or 0)
        #: fmi2CompletedIntegratorStep is called unless completedIntegratorStepNotNeeded
        self.needs_completed_step = bool(md.modelExchange.needsCompletedIntegratorStep)
        self.events = 0  # event iterations after initialization (time, state, step events)
        self._cvode: Any = None
        self._solver_log: _SolverLog | None = None
        self._solver_dir: Path | None = None
        #: The Model Exchange solver's messages (CVode's warnings and errors), newest last.
        self.solver_log: deque[str] = deque(maxlen=log_size)
        self._next_event: float | None = None
        self._step_events = 0
        self._handled = math.nan  # the time of the last event iteration
        self._held: tuple[float, Any] = (math.nan, None)  # what _put gave the FMU last
        super().__init__(name, path, md, settings, interface, log_size, beacon, uid)

    @staticmethod
    def _default_h_int(name: str, md: Any, settings: Mapping[str, object],
                       h_int: float | None) -> float | None:
        if h_int is not None:
            return _positive(h_int, f"component {name}: h_int of the Model Exchange solver")
        own = next((v for v in md.modelVariables if v.name == "h_int"
                    and base_type(v.type) == "Real" and v.causality == "parameter"), None)
        if own is None:
            return None
        value = settings.get("h_int", own.start)
        return _positive(value, f"component {name}.h_int")

    # -- construction ---------------------------------------------------------------------
    def _open(self, md: Any, folder: str) -> Any:
        from fmpy.fmi2 import FMU2Model

        return FMU2Model(guid=md.guid, unzipDirectory=folder,
                         modelIdentifier=md.modelExchange.modelIdentifier,
                         instanceName=self.name)

    def _bind_calls(self, dll: Any) -> None:
        """The integration's calls, named by :attr:`_API` and :attr:`_GET_DERIVATIVES`."""
        c_double, c_size_t, flag = ctypes.c_double, ctypes.c_size_t, self._FLAG
        vec = ctypes.POINTER(c_double)

        def bind(fn: str, *argtypes: Any) -> Any:
            return ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, *argtypes)((self._API + fn,
                                                                              dll))

        self._set_time = bind("SetTime", c_double)
        self._set_x = bind("SetContinuousStates", vec, c_size_t)
        self._get_x = bind("GetContinuousStates", vec, c_size_t)
        self._get_dx = bind("Get" + self._GET_DERIVATIVES[3:], vec, c_size_t)
        self._get_z = bind("GetEventIndicators", vec, c_size_t)
        self._completed = bind("CompletedIntegratorStep", flag, ctypes.POINTER(flag),
                               ctypes.POINTER(flag))
        n = max(self.nx, 1)
        self._xbuf = (c_double * n)()
        self._dxbuf = (c_double * n)()
        self._zbuf = (c_double * max(self.nz, 1))()
        self._x = np.ctypeslib.as_array(self._xbuf)[:self.nx]
        self._dx = np.ctypeslib.as_array(self._dxbuf)[:self.nx]
        self._z = np.ctypeslib.as_array(self._zbuf)[:self.nz]
        self._enter: Any = flag()
        self._terminate: Any = flag()

    # -- calls ----------------------------------------------------------------------------
    def _check(self, call: str, status: int, t: float) -> None:
        if status > _OK_OR_WARNING:
            self._fail(f"{call}(t = {t:g} s)", status)

    def _put(self, t: float, x: np.ndarray) -> None:
        """Time and states into the FMU (``x`` is never changed in place afterwards: the
        integrators make new arrays, so ``(t, x)`` says what the FMU holds)."""
        self._check(f"{self._API}SetTime", self._set_time(self._cp, t), t)
        if self.nx:
            self._x[:] = x
            self._check(f"{self._API}SetContinuousStates",
                        self._set_x(self._cp, self._xbuf, self.nx), t)
        self._held = (t, x)

    def _derivatives(self, t: float, x: np.ndarray) -> np.ndarray:
        held_t, held_x = self._held
        if held_x is not x or held_t != t:  # (the FMU often holds them already)
            self._put(t, x)
        self._check(f"{self._API}Get{self._GET_DERIVATIVES[3:]}",
                    self._get_dx(self._cp, self._dxbuf, self.nx), t)
        return self._dx.copy()

    def _states(self, t: float) -> np.ndarray:
        if not self.nx:
            return np.zeros(0)
        self._check(f"{self._API}GetContinuousStates",
                    self._get_x(self._cp, self._xbuf, self.nx), t)
        return self._x.copy()

    def _indicators(self, t: float) -> np.ndarray:
        self._check(f"{self._API}GetEventIndicators",
                    self._get_z(self._cp, self._zbuf, self.nz), t)
        return self._z.copy()

    def _completed_step(self, t: float) -> bool:
        """fmi2CompletedIntegratorStep: True if the FMU asks for an event now."""
        if not self.needs_completed_step:
            return False
        self._check(f"{self._API}CompletedIntegratorStep",
                    self._completed(self._cp, 1, ctypes.byref(self._enter),
                                    ctypes.byref(self._terminate)), t)
        if self._terminate.value:
            self._terminated(t)
        return bool(self._enter.value)

    def _terminated(self, t: float) -> None:
        raise FmuCallError(f"{self.path.name}: the FMU asked to terminate the simulation at "
                           f"t = {t:g} s{_log_tail(self.log)}")

    def _event_iteration(self, t: float, enter: bool = True) -> None:
        """Event mode at ``t``: new discrete states until none are needed, then back to
        continuous time; the next time event noted."""
        from fmpy.fmi1 import FMICallException

        fmu = self.fmu
        try:
            if enter:
                fmu.enterEventMode()
            for _ in range(EVENT_ITERATIONS):
                needed, terminate, _, _, defined, next_time = getattr(
                    fmu, self._NEW_DISCRETE_STATES)()
                if terminate:
                    self._terminated(t)
                if not needed:
                    break
            else:
                raise FmuCallError(f"{self.path.name}: the event iteration at t = {t:g} s did "
                                   f"not settle in {EVENT_ITERATIONS} "
                                   f"{self._API}{self._NEW_DISCRETE_STATES[0].upper()}"
                                   f"{self._NEW_DISCRETE_STATES[1:]} calls")
            fmu.enterContinuousTimeMode()
        except FMICallException as exc:
            self._fail(f"event iteration (t = {t:g} s)", exc.status)
        self._next_event = float(next_time) if defined else None

    # -- the unit interface ---------------------------------------------------------------
    def exit_initialization(self) -> None:
        super().exit_initialization()  # now in event mode (FMI 2.0 section 3.2.2)
        t = self.time
        self._beacon_slots[Beacon.CODE] = self._code + 1
        self._event_iteration(t, enter=False)
        self._xs = self._states(t)
        if self.solver == "cvode":
            self._start_cvode(t)
        self._inputs_changed = False

    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None:
        if self._state == "initialization" and not self.feedthrough:
            return  # the inputs held over the interval before t0 are the start values
        super().set_inputs(index, values)
        self._inputs_changed = True

    def _start_cvode(self, t: float) -> None:
        fmu = self.fmu
        self._cvode = _cvode_class()(
            nx=self.nx, nz=self.nz, get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates, get_dx=getattr(fmu, self._GET_DERIVATIVES),
            get_z=fmu.getEventIndicators, get_nominals=fmu.getNominalsOfContinuousStates,
            set_time=fmu.setTime, input=_HeldInputs(), startTime=t,
            relativeTolerance=self.rtol, maxNumSteps=100_000)
        self._solver_dir = Path(tempfile.mkdtemp(prefix="auvcosim-cvode-"))
        self._solver_log = _SolverLog(self._cvode.sunctx, self._solver_dir)

    def _read_solver_log(self) -> None:
        if self._solver_log is not None:
            for line in self._solver_log.lines():
                fmilog.note(self.solver_log, self.name, line)

    def _cvode_failure(self, tc: float, stop: float, exc: BaseException) -> str:
        """One line: the step, CVode's reason, what failed inside it, the FMU's messages."""
        self._read_solver_log()
        solver = self._cvode
        info = getattr(solver, "error_info", None)
        if info is not None:
            reason = f"{info[3]} (SUNDIALS error {info[0]} in {info[1]})"
        else:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if getattr(solver, "failure", None):
            reason += f"; {solver.failure}"
        return one_line(f"{self.path.name}: CVode failed in the step from t = {tc:g} s to "
                        f"{stop:g} s: {reason}{_log_tail(self.log)}")

    def terminate(self) -> None:
        try:
            self._read_solver_log()
        finally:
            super().terminate()
            if self._solver_dir is not None:
                shutil.rmtree(self._solver_dir, ignore_errors=True)
                self._solver_dir = None

    def do_step(self, t: float, h: float) -> None:
        slots = self._beacon_slots
        slots[1] = self._code + 4  # Beacon.CODE: stepping, from Beacon.TIME
        slots[2] = t
        if not (math.isfinite(h) and h > 0):
            raise FmuCallError(f"{self.path.name}: step h = {h} must be > 0")
        if abs(t - self.time) > 1e-9 * max(h, abs(t)):
            raise FmuCallError(f"{self.path.name}: step from t = {t:g} s, but the unit is at "
                               f"t = {self.time:g} s")
        end = t + h
        self._step_events = 0
        if self.solver == "rk4":
            self._integrate_rk4(t, end, h, 1e-9 * h)
        else:
            self._integrate_cvode(t, end, 1e-9 * h)
        if self._held[0] != end or self._held[1] is not self._xs:
            self._put(end, self._xs)  # the outputs at the new time and states, inputs held
        self.time = end
        self._inputs_changed = False

    # -- the compiled runner --------------------------------------------------------------
    def native_calls(self, h: float) -> NativeCalls | str:
        """As :meth:`FmuUnit.native_calls`; the compiled runner integrates RK4 steps without
        events (no event indicators, no time event announced, no
        fmi2CompletedIntegratorStep needed), as :meth:`_integrate_rk4` does then."""
        why = (f"{self.name} integrates with CVode" if self.solver != "rk4" else
               f"{self.name} has event indicators" if self.nz else
               f"{self.name} needs fmi2CompletedIntegratorStep" if self.needs_completed_step
               else f"{self.name} announces a time event" if self._next_event is not None
               else f"{self.name} has no continuous states" if not self.nx else None)
        if why is not None:
            return why
        try:
            n_sub = self._substeps(h)
        except FmuCallError as exc:
            return str(exc)
        calls = super().native_calls(h)
        if isinstance(calls, str):
            return calls
        calls.functions.update(fmi2SetTime=address(self._set_time),
                               fmi2SetContinuousStates=address(self._set_x),
                               fmi2GetDerivatives=address(self._get_dx))
        calls.me = {"nx": self.nx, "n_sub": n_sub, "xs": self._xs.copy(),
                    "held_t": self._held[0], "held_xs": self._held[1] is self._xs}
        return calls

    def native_done(self, time: float, state: Mapping[str, Any]) -> None:
        self.time = time
        self._xs = np.array(state["xs"], dtype=float)
        self._held = (float(state["held_t"]), self._xs if state["held_xs"] else None)
        self._inputs_changed = False

    # -- RK4 ------------------------------------------------------------------------------
    def _substeps(self, length: float) -> int:
        if self.h_int is None:
            return 1
        ratio = length / self.h_int
        if not ratio <= MAX_SUBSTEPS + 1e-9:
            raise FmuCallError(f"{self.path.name}: h_int = {self.h_int:g} s splits a "
                               f"{length:g} s stretch into {ratio:.3g} RK4 steps, more than "
                               f"the limit of {MAX_SUBSTEPS}")
        return max(1, math.ceil(ratio - 1e-9))

    def _rk4(self, t: float, x: np.ndarray, dt: float) -> np.ndarray:
        """One classical RK4 step (the plant's operations, in its order)."""
        if not self.nx:
            return x
        h2, h6 = 0.5 * dt, dt / 6.0
        k1 = self._derivatives(t, x)
        k2 = self._derivatives(t + h2, x + h2 * k1)
        k3 = self._derivatives(t + h2, x + h2 * k2)
        k4 = self._derivatives(t + dt, x + dt * k3)
        return x + h6 * (k1 + 2.0 * (k2 + k3) + k4)

    def _crossed(self, z0: np.ndarray, z1: np.ndarray) -> bool:
        return bool(np.any((z0 > 0.0) != (z1 > 0.0)))

    def _locate(self, t: float, x: np.ndarray, dt: float, z0: np.ndarray) -> float:
        """The first time in ``(t, t + dt]`` (to 1e-13 of the time) after which an
        indicator has changed sign, with one RK4 step from ``t``; the state is left there."""
        lo, hi = 0.0, dt
        tol = 1e-13 * max(1.0, abs(t))
        for _ in range(_BISECTIONS):
            if hi - lo <= tol:
                break
            mid = 0.5 * (lo + hi)
            self._put(t + mid, self._rk4(t, x, mid))
            if self._crossed(z0, self._indicators(t + mid)):
                hi = mid
            else:
                lo = mid
        self._xs = self._rk4(t, x, hi)
        self._put(t + hi, self._xs)
        return t + hi

    def _integrate_rk4(self, t: float, end: float, h: float, eps: float) -> None:
        """RK4 from ``t`` to ``end = t + h`` in equal substeps of each stretch between events.
        A stretch that is the whole step has the length ``h`` itself, not ``end - t`` (which
        differs from it in the last bits), and every substep the same ``dt``: the CS plant's
        arithmetic, so that the C plant as ME equals it as CS bit for bit."""
        tc = t
        while True:
            if self._time_event_due(tc, eps):
                self._event(tc)
            stop = self._stop(tc, end, eps)
            length = h if (tc == t and stop == end) else stop - tc
            n = self._substeps(length)
            dt = length / n
            z0 = self._indicators(tc) if self.nz else None
            located = None
            for i in range(n):
                t_i = tc + i * dt
                t_next = stop if i == n - 1 else tc + (i + 1) * dt
                x0 = self._xs
                self._xs = self._rk4(t_i, x0, dt)
                self._put(t_next, self._xs)
                if z0 is not None:
                    z1 = self._indicators(t_next)
                    if self._crossed(z0, z1):
                        located = self._locate(t_i, x0, dt, z0)
                        self._completed_step(located)
                        self._event(located)
                        break
                    z0 = z1
                if self._completed_step(t_next):
                    self._event(t_next)
                    if z0 is not None:
                        z0 = self._indicators(t_next)
            if located is not None:
                tc = located
                if end - tc > eps:
                    continue
                return
            tc = stop
            if stop == end:
                return

    def _time_event_due(self, tc: float, eps: float) -> bool:
        """A time event at ``tc`` (within ``eps``) not handled there yet: an FMU that still
        announces it after its event iteration is integrated up to it exactly (it may use a
        tighter tolerance than ours), one that announces a past time is ignored until the
        next step."""
        te = self._next_event
        return te is not None and te <= tc + eps and tc != self._handled

    def _stop(self, tc: float, end: float, eps: float) -> float:
        """Where the stretch from ``tc`` ends: the next time event if it is inside the step,
        else the step's end."""
        te = self._next_event
        return te if te is not None and tc < te < end - eps else end

    def _event(self, t: float) -> None:
        """The event iteration at ``t`` (the FMU holds time ``t`` and the states)."""
        self._handled = t
        self._step_events += 1
        if self._step_events > EVENTS_PER_STEP:
            raise FmuCallError(f"{self.path.name}: more than {EVENTS_PER_STEP} events in one "
                               f"step, the last at t = {t:.17g} s (events that accumulate: "
                               "a Zeno model?)")
        self._put(t, self._xs)
        self._event_iteration(t)
        self.events += 1
        self._xs = self._states(t)
        if self._cvode is not None:
            self._cvode.reset(t)

    # -- CVode ----------------------------------------------------------------------------
    def _integrate_cvode(self, t: float, end: float, eps: float) -> None:
        solver = self._cvode
        self._put(t, self._xs)
        if self._inputs_changed:
            solver.reset(t)  # the right-hand side jumped with the inputs
        tc = t
        while end - tc > eps:
            if self._time_event_due(tc, eps):
                self._event(tc)
            stop = self._stop(tc, end, eps)
            try:
                root, _, t_ret = solver.step(tc, stop)
                if solver.failure is not None:  # a callback failed, CVode recovered anyway
                    raise RuntimeError("a callback failed")
            except Exception as exc:  # noqa: BLE001 - fmpy raises RuntimeError/Exception
                raise FmuCallError(self._cvode_failure(tc, stop, exc)) from None
            self._read_solver_log()
            self._xs = self._states(t_ret) if self.nx else self._xs
            self._put(t_ret, self._xs)
            enter = self._completed_step(t_ret)
            if root or enter:
                self._event(t_ret)
            tc = t_ret if root else stop
