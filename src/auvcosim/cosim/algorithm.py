"""The fixed-step co-simulation algorithm, shared by the native and the FMI engine.

Both engines hand :func:`run` a set of *units* (an in-process core or an fmpy FMU) with the same
small interface, so the order of calls is the same by construction and the two agree to
rounding.

Time is ``t_k = t0 + k * h_base`` (never accumulated). A unit with step ``m * h_base`` is at a
communication point when ``k % m == 0``; only then are its inputs set and its outputs read, and it
steps from ``t_k`` to ``t_k + m h_base``; in between its inputs and outputs are held.

* ``gauss-seidel``: at each point the units' outputs are propagated in dependency order, so a
  unit with direct feedthrough (the supervisor) sees this point's outputs of its sources before
  its own outputs are read (``T(t_k)`` from ``eta(t_k)``).
* ``jacobi``: at each point every unit's outputs are read first, then all inputs are set from
  them, as libcosim's fixed-step algorithm does (a feedthrough output lags one step). As in
  libcosim, a connection between units with steps ``m1`` and ``m2`` base steps transfers only at
  points ``k % lcm(m1, m2) == 0`` (the same as "latest value" when one step divides the other).

Initialization (FMI 2.0 initialization mode at ``t0``) propagates values in dependency order for
both algorithms (libcosim iterates set/get as often as there are units, which reaches the same
values for feedthrough chains without loops); after ``exit_initialization`` the outputs are read
and passed on once more (in dependency order, or all at once for ``jacobi``, as libcosim).
Connections are any objects with ``src, src_var, dst, dst_var``.

The exchange at a point is a list of typed operations (:class:`Read`, :class:`Set`,
:class:`Hold`) on the result row, worked out once per phase of the step cycle
(:class:`ExchangePlanner`) and replayed at every point of that phase.
"""

from __future__ import annotations

import math
import signal
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..errors import InputError, RunFailure, RunInterrupted, SettingError
from .sink import Beacon, BufferedSink, Recorder, Sink

__all__ = ["Unit", "RunFailure", "CosimResult", "check_steps", "dependency_order", "run",
           "ALGORITHMS", "Read", "Set", "Hold", "ExchangePlanner", "Sink", "Beacon"]

ALGORITHMS = ("gauss-seidel", "jacobi")

#: Plans are cached per phase ``k % cycle`` when the cycle of the step multiples is at most this
#: long, else per pattern of due units and transfers.
_MAX_CYCLE = 4096


class Unit(Protocol):
    """What the algorithm steps: a core in process or an FMU (read-only attributes)."""

    @property
    def name(self) -> str: ...
    @property
    def input_names(self) -> Sequence[str]: ...
    @property
    def output_names(self) -> Sequence[str]: ...
    @property
    def feedthrough(self) -> bool: ...

    def enter_initialization(self, t0: float, stop: float | None = None) -> None: ...
    def exit_initialization(self) -> None: ...
    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None: ...
    def get_outputs(self) -> np.ndarray: ...
    def do_step(self, t: float, h: float) -> None: ...
    def terminate(self) -> None: ...


class Connection(Protocol):
    """A connection from ``src.src_var`` to ``dst.dst_var``."""

    @property
    def src(self) -> str: ...
    @property
    def src_var(self) -> str: ...
    @property
    def dst(self) -> str: ...
    @property
    def dst_var(self) -> str: ...


@dataclass
class CosimResult:
    """Result rows (``time`` first, then ``component.variable``) and run facts."""

    data: np.ndarray  # structured array
    algorithm: str
    steps: dict[str, float]
    base_step: float
    wall_time_s: float = 0.0
    complete: bool = True
    failure: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        names = self.data.dtype.names
        assert names is not None
        return names

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]


def check_steps(steps: dict[str, float], base_step: float, start: float,
                stop: float) -> tuple[dict[str, int], int]:
    """Validate step sizes; returns ``({unit: multiple of the base step}, number of points)``."""
    if not (math.isfinite(base_step) and base_step > 0):
        raise ValueError(f"base step {base_step} must be > 0")
    if not (math.isfinite(stop) and stop > start):
        raise ValueError(f"stop time {stop} must be after the start time {start}")
    n_points = (stop - start) / base_step
    if abs(n_points - round(n_points)) > 1e-6 * max(1.0, n_points):
        raise ValueError(f"stop time {stop} is not a whole number of base steps {base_step}")
    multiples = {}
    for name, h in steps.items():
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"step of {name}: {h} must be > 0")
        m = h / base_step
        if abs(m - round(m)) > 1e-9 * max(1.0, m) or round(m) < 1:
            raise ValueError(f"step of {name}: {h} is not a multiple of the base step {base_step}")
        multiples[name] = int(round(m))
    return multiples, int(round(n_points))


def dependency_order(units: dict[str, Any], connections: Sequence[Connection]) -> list[str]:
    """Units sorted so that every feedthrough unit comes after the sources of its inputs."""
    deps: dict[str, set[str]] = {name: set() for name in units}
    for c in connections:
        if units[c.dst].feedthrough:
            deps[c.dst].add(c.src)
    order: list[str] = []
    done: set[str] = set()
    while len(order) < len(units):
        ready = [n for n in units if n not in done and deps[n] <= done]
        if not ready:
            raise ValueError("algebraic loop: feedthrough units depend on each other "
                             f"({', '.join(sorted(set(units) - done))})")
        for n in ready:
            order.append(n)
            done.add(n)
    return order


# ------------------------------------------------------------------------ the exchange plan


class Read(NamedTuple):
    """The outputs of ``unit`` go to columns ``start:stop`` of this point's row."""

    unit: str
    get_outputs: Callable[[], np.ndarray]
    start: int
    stop: int

    def apply(self, row: np.ndarray, previous: np.ndarray) -> None:
        row[self.start:self.stop] = self.get_outputs()


class Set(NamedTuple):
    """One call sets every input transferred to ``unit`` now: inputs ``inputs`` from columns
    ``columns`` of this point's row."""

    unit: str
    set_inputs: Callable[[np.ndarray, np.ndarray], None]
    inputs: np.ndarray
    columns: np.ndarray

    def apply(self, row: np.ndarray, previous: np.ndarray) -> None:
        self.set_inputs(self.inputs, row[self.columns])


class Hold(NamedTuple):
    """A unit not at a communication point keeps its outputs (columns ``start:stop`` copied
    from the previous row)."""

    unit: str
    start: int
    stop: int

    def apply(self, row: np.ndarray, previous: np.ndarray) -> None:
        row[self.start:self.stop] = previous[self.start:self.stop]


Operation = Read | Set | Hold


class Wire(NamedTuple):
    """The connections from one source unit into one destination unit."""

    src: str
    columns: np.ndarray  # source columns in the result row
    inputs: np.ndarray  # destination input indices
    period: int  # jacobi transfers at k % period == 0 (lcm of the two steps)


class ExchangePlanner:
    """The exchange and step operations at each point, worked out once per phase.

    What happens at a point depends only on its phase in the cycle of the step multiples, so
    the operations of each phase are cached (by ``k % cycle`` when the cycle is short, else by
    the pattern of due units and transfers).
    """

    def __init__(self, units: dict[str, Unit], connections: Sequence[Connection],
                 algorithm: str, multiples: dict[str, int], base_step: float):
        self.units = units
        self.algorithm = algorithm
        self.multiples = multiples
        self.base_step = base_step
        self.order = dependency_order(units, connections)
        self.columns = ["time"] + [f"{n}.{v}" for n in units for v in units[n].output_names]
        self.offsets: dict[str, tuple[int, int]] = {}
        col = 1
        for n in units:
            self.offsets[n] = (col, col + len(units[n].output_names))
            col += len(units[n].output_names)
        self.wiring = self._wiring(connections)
        self.cycle = math.lcm(*multiples.values()) if multiples else 1
        self._exchanges: dict[Any, list[Operation]] = {}
        self._steps: dict[Any, list[tuple[str, Callable[[float, float], None], float]]] = {}

    def _wiring(self, connections: Sequence[Connection]) -> dict[str, list[Wire]]:
        grouped: dict[tuple[str, str], tuple[list[int], list[int]]] = {}
        for c in connections:
            src_i = list(self.units[c.src].output_names).index(c.src_var)
            dst_i = list(self.units[c.dst].input_names).index(c.dst_var)
            g = grouped.setdefault((c.dst, c.src), ([], []))
            g[0].append(self.offsets[c.src][0] + src_i)
            g[1].append(dst_i)
        wiring: dict[str, list[Wire]] = {n: [] for n in self.units}
        for (dst, src), (si, di) in grouped.items():
            wiring[dst].append(Wire(src, np.array(si, dtype=np.intp), np.array(di, dtype=np.intp),
                                    math.lcm(self.multiples[src], self.multiples[dst])))
        return wiring

    def _phase(self, k: int) -> Any:
        if self.cycle <= _MAX_CYCLE:
            return k % self.cycle
        return tuple(k % m == 0 for m in self.multiples.values()) + tuple(
            k % w.period == 0 for ws in self.wiring.values() for w in ws)

    def phase_groups(self, ks: np.ndarray) -> tuple[list[Any], np.ndarray, np.ndarray]:
        """The points ``ks`` grouped by phase (points of one phase have the same
        :meth:`plan` and :meth:`steps`): ``(key of each group, group of each point, first
        point of each group)``; a key is what :meth:`_phase` gives."""
        ks = np.asarray(ks, dtype=np.int64)
        if self.cycle <= _MAX_CYCLE:
            _, first, inverse = np.unique(ks % self.cycle, return_index=True,
                                          return_inverse=True)
            return [int(k) % self.cycle for k in ks[first]], inverse.reshape(-1), ks[first]
        bits = np.stack([ks % m == 0 for m in self.multiples.values()] + [
            ks % w.period == 0 for ws in self.wiring.values() for w in ws], axis=1)
        rows, first, inverse = np.unique(bits, axis=0, return_index=True, return_inverse=True)
        return ([tuple(bool(b) for b in row) for row in rows], inverse.reshape(-1),
                ks[first])

    def _set(self, name: str, jacobi_k: int | None) -> list[Operation]:
        wires = [w for w in self.wiring[name] if jacobi_k is None or jacobi_k % w.period == 0]
        if not wires:
            return []
        return [Set(name, self.units[name].set_inputs,
                    np.concatenate([w.inputs for w in wires]),
                    np.concatenate([w.columns for w in wires]))]

    def plan(self, k: int, initial: bool = False) -> list[Operation]:
        """The operations of the exchange at point ``k``, in the order the algorithm makes
        them (``initial``: in initialization mode, always in dependency order)."""
        if not initial:
            key = self._phase(k)
            cached = self._exchanges.get(key)
            if cached is None:
                cached = self._exchanges[key] = self.plan(k, initial=True) \
                    if self.algorithm == "gauss-seidel" else self._jacobi(k)
            return cached
        due = [n for n in self.order if k % self.multiples[n] == 0]
        ops: list[Operation] = [Hold(n, *self.offsets[n]) for n in self.order if n not in due]
        for n in due:
            if self.units[n].feedthrough:
                ops += self._set(n, None)
            ops.append(Read(n, self.units[n].get_outputs, *self.offsets[n]))
        for n in due:
            if not self.units[n].feedthrough:
                ops += self._set(n, None)
        return ops

    def _jacobi(self, k: int) -> list[Operation]:
        due = [n for n in self.order if k % self.multiples[n] == 0]
        ops: list[Operation] = [Hold(n, *self.offsets[n]) for n in self.order if n not in due]
        ops += [Read(n, self.units[n].get_outputs, *self.offsets[n]) for n in due]
        for n in due:
            ops += self._set(n, k)
        return ops

    def steps(self, k: int) -> list[tuple[str, Callable[[float, float], None], float]]:
        """``(unit, do_step, h)`` of the units that step from point ``k``, in order."""
        key = self._phase(k)
        plan = self._steps.get(key)
        if plan is None:
            plan = self._steps[key] = [
                (n, self.units[n].do_step, self.multiples[n] * self.base_step)
                for n in self.order if k % self.multiples[n] == 0]
        return plan


# ------------------------------------------------------------------------ the run


class _Cursor:
    """Where the run is: the last recorded point, the unit being called and its time (what a
    failure names)."""

    def __init__(self, start: float):
        self.k = -1
        self.unit: str | None = None
        self.time = start


def _replay(ops: list[Operation], row: np.ndarray, previous: np.ndarray,
            cursor: _Cursor) -> None:
    for op in ops:
        cursor.unit = op.unit
        op.apply(row, previous)


def run(
    units: dict[str, Unit],
    connections: Sequence[Connection],
    *,
    start: float,
    stop: float,
    base_step: float,
    steps: dict[str, float],
    algorithm: str = "gauss-seidel",
    observer: Callable[[int, float, dict[str, Unit]], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
    sink: Sink | None = None,
    beacon: Beacon | None = None,
    runner: str = "auto",
) -> CosimResult:
    """Co-simulate ``units`` from ``start`` to ``stop``; see the module docstring.

    The rows are written into buffers that ``sink`` lends (:mod:`auvcosim.cosim.sink`): at each
    point every unit at a communication point writes its outputs into its columns of the row,
    the others' are copied from the previous row, and inputs are set from the row. A full
    buffer is handed back and the run goes on in the next one, so memory is bounded whatever
    the stop time. Without a ``sink`` every row is kept in memory (:class:`Recorder`) and
    returned in ``data``; with one, ``data`` is empty and the rows are the sink's. ``beacon``
    gets the last committed point after each one. A unit that fails raises
    :class:`~auvcosim.errors.RunFailure` with the rows computed so far (handed to the sink);
    an :class:`~auvcosim.errors.InputError` in initialization (an FMU that refuses its
    parameters) is raised as it is: bad input, not a failed run.

    ``runner``: ``python`` steps the points in this loop (the reference), ``c`` replays the
    plan in the compiled runner (:mod:`auvcosim.cosim.runner`; the same rows bit for bit),
    ``auto`` replays it there when every unit can run in it (else here). Initialization is
    always done here. ``result.extra["runner"]`` says which one ran.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} (choose {', '.join(ALGORITHMS)})")
    from . import runner as _runner

    _runner.check_runner(runner)
    if runner == "c":
        why = _runner.reasons(units, observer)
        try:
            _runner.library()
        except OSError as exc:
            why.append(str(exc))
        if why:
            _terminate(units)
            raise SettingError(f"--runner c: {'; '.join(why)} (use --runner python or auto)")
    if observer is not None:
        runner = "python"
    steps = {name: steps.get(name, base_step) for name in units}
    multiples, n_points = check_steps(steps, base_step, start, stop)
    planner = ExchangePlanner(units, connections, algorithm, multiples, base_step)
    recorder = None
    if sink is None:
        recorder = Recorder()
        sink = BufferedSink(recorder)
    dtype = np.dtype([(name, float) for name in planner.columns])
    try:
        chunk = _Chunk(sink, sink.open(planner.columns, n_points + 1), start, base_step)
    except BaseException:
        _terminate(units)
        raise

    def result(complete: bool, failure: str | None, wall: float) -> CosimResult:
        chunk.close(cursor.k)
        data = recorder.data() if recorder is not None else np.zeros(0, dtype)
        return CosimResult(data=data, algorithm=algorithm, steps=steps, base_step=base_step,
                           wall_time_s=wall, complete=complete, failure=failure,
                           extra={"rows": cursor.k + 1, "runner": ran[0]})

    t_wall = _time.perf_counter()
    cursor = _Cursor(start)
    slots = (beacon or Beacon()).slots
    ran = ["python"]
    try:
        _initialize(planner, chunk.buffer[0], start, stop, cursor)
        slots[Beacon.POINT] = 0
        if observer is not None:
            observer(0, start, units)
        try:
            native = _runner.native_replay(planner, runner, slots, start)
        except InputError:  # --runner c, and a unit announced what C cannot replay
            cursor.k = -1
            raise
        if native is not None:
            ran[0] = "c"
            native.step_points(chunk, n_points, cursor, progress)
        else:
            _step_points(planner, chunk, start, n_points, cursor, observer, progress, slots)
    except KeyboardInterrupt:  # Ctrl-C in process: the rows so far, and not a unit's failure
        wall = _time.perf_counter() - t_wall
        msg = f"interrupted by SIGINT at t = {start + max(cursor.k, 0) * base_step:g} s"
        raise RunInterrupted(msg, signal.SIGINT, result(False, msg, wall)) from None
    except Exception as exc:
        if isinstance(exc, InputError) and cursor.k < 0:
            raise  # refused in initialization (an FMU's parameters): bad input, no run
        wall = _time.perf_counter() - t_wall
        where = cursor.unit if cursor.unit in units else "system"
        msg = f"{where} failed at t = {cursor.time:g} s: {exc}"
        raise RunFailure(msg, where, cursor.time, result(False, msg, wall)) from exc
    finally:
        _terminate(units)
    return result(True, None, _time.perf_counter() - t_wall)


def _terminate(units: dict[str, Unit]) -> None:
    for n in units:
        try:
            units[n].terminate()
        except Exception:  # noqa: BLE001 - terminate must not hide the real error
            pass


class _Chunk:
    """The buffer being filled: rows ``k0 .. k0 + len - 1`` of the run, with their times
    ``t_k = t0 + k h`` filled in (the same product and sum as for the whole run)."""

    def __init__(self, sink: Sink, buffer: np.ndarray, start: float, base_step: float):
        self.sink, self.start, self.base_step = sink, start, base_step
        self.k0 = 0
        self._take(buffer)

    def _take(self, buffer: np.ndarray) -> None:
        self.buffer = buffer
        self.end = self.k0 + len(buffer)  # first point that is not in this buffer
        buffer[:, 0] = self.start + np.arange(self.k0, self.end) * self.base_step

    def next(self) -> None:
        """The buffer is full: hand it over and take the next one."""
        buffer = self.sink.flush(len(self.buffer))
        self.k0 = self.end
        self._take(buffer)

    def close(self, last: int) -> None:
        """The run ended after point ``last``: hand over what is filled."""
        self.sink.close(max(last + 1 - self.k0, 0))


def _initialize(planner: ExchangePlanner, row: np.ndarray, start: float, stop: float,
                cursor: _Cursor) -> None:
    """Initialization mode at ``start``: values propagated in dependency order; after
    ``exit_initialization`` the outputs (an FMU may finalise them there) are passed on once
    more, as libcosim does before its first step."""
    units = planner.units
    for n in planner.order:
        cursor.unit = n
        units[n].enter_initialization(start, stop)
    initial = planner.plan(0, initial=True)
    _replay(initial, row, row, cursor)
    for n in planner.order:
        cursor.unit = n
        units[n].exit_initialization()
    _replay(initial if planner.algorithm == "gauss-seidel" else planner.plan(0), row, row, cursor)
    cursor.unit = None
    cursor.k = 0


def _step_points(planner: ExchangePlanner, chunk: _Chunk, start: float, n_points: int,
                 cursor: _Cursor, observer: Callable[[int, float, dict[str, Unit]], None] | None,
                 progress: Callable[[int, int], None] | None, slots: Any) -> None:
    """Points 1..n_points: the due units step from the previous point, then the exchange."""
    base_step = planner.base_step
    previous = chunk.buffer[0].copy()
    rows, k0, end = chunk.buffer, chunk.k0, chunk.end
    for k1 in range(1, n_points + 1):
        cursor.time = t = start + (k1 - 1) * base_step
        for cursor.unit, do_step, h in planner.steps(k1 - 1):
            do_step(t, h)
        cursor.time = start + k1 * base_step
        if k1 == end:  # the buffer is full: the run goes on in the next one
            previous = previous.copy()  # the sink may reuse the buffer
            chunk.next()
            rows, k0, end = chunk.buffer, chunk.k0, chunk.end
        row = rows[k1 - k0]
        for op in planner.plan(k1):
            cursor.unit = op.unit
            op.apply(row, previous)
        cursor.unit = None
        if observer is not None:
            observer(k1, cursor.time, planner.units)
        cursor.k = k1
        slots[0] = k1
        previous = row
        if progress is not None:
            progress(k1, n_points)
