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
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

__all__ = ["Unit", "RunFailure", "CosimResult", "check_steps", "dependency_order", "run",
           "ALGORITHMS"]

ALGORITHMS = ("gauss-seidel", "jacobi")


class Unit(Protocol):
    name: str
    input_names: Sequence[str]
    output_names: Sequence[str]
    feedthrough: bool

    def enter_initialization(self, t0: float, stop: float | None = None) -> None: ...
    def exit_initialization(self) -> None: ...
    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None: ...
    def get_outputs(self) -> np.ndarray: ...
    def do_step(self, t: float, h: float) -> None: ...
    def terminate(self) -> None: ...


class RunFailure(RuntimeError):
    """A unit failed mid-run; ``result`` holds everything computed up to ``time``."""

    def __init__(self, message: str, unit: str, time: float, result: CosimResult):
        super().__init__(message)
        self.unit = unit
        self.time = time
        self.result = result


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
    extra: dict = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        return self.data.dtype.names

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]


def check_steps(steps: dict[str, float], base_step: float, start: float, stop: float) -> dict:
    """Validate step sizes; returns ``{unit: multiple of the base step}`` and the point count."""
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
    return {"multiples": multiples, "n_points": int(round(n_points))}


def dependency_order(units: dict[str, Unit], connections: Sequence) -> list[str]:
    """Units sorted so that every feedthrough unit comes after the sources of its inputs."""
    deps = {name: set() for name in units}
    for c in connections:
        if units[c.dst].feedthrough:
            deps[c.dst].add(c.src)
    order, done = [], set()
    while len(order) < len(units):
        ready = [n for n in units if n not in done and deps[n] <= done]
        if not ready:
            raise ValueError("algebraic loop: feedthrough units depend on each other "
                             f"({', '.join(sorted(set(units) - done))})")
        for n in ready:
            order.append(n)
            done.add(n)
    return order


# Operations of a communication point's exchange (see :func:`_exchange_plan`).
_HOLD, _READ, _SET = 0, 1, 2

#: Plans are cached per phase ``k % cycle`` when the cycle of the step multiples is at most this
#: long, else per pattern of due units and transfers.
_MAX_CYCLE = 4096


def _exchange_plan(k: int, initial: bool, *, algorithm: str, order: Sequence[str], units: dict,
                   multiples: dict, wiring: dict, offsets: dict) -> list[tuple]:
    """The operations of the exchange at point ``k``, in the order the algorithm makes them.

    ``(_HOLD, None, None, a, b)``: a unit not at a communication point keeps its outputs (columns
    ``a:b`` copied from the previous row); ``(_READ, name, get_outputs, a, b)``: its outputs go
    to columns ``a:b`` of this row; ``(_SET, name, set_inputs, index, cols)``: one call sets
    every input transferred to ``name`` now, from columns ``cols`` of this row.
    """
    due = [n for n in order if k % multiples[n] == 0]
    ops: list[tuple] = [(_HOLD, None, None, *offsets[n]) for n in order if n not in due]

    def set_op(name: str, jacobi_k: int | None) -> None:
        groups = [(cols, di) for _, cols, di, period in wiring[name]
                  if jacobi_k is None or jacobi_k % period == 0]
        if groups:
            cols = np.concatenate([c for c, _ in groups])
            index = np.concatenate([d for _, d in groups])
            ops.append((_SET, name, units[name].set_inputs, index, cols))

    if algorithm == "gauss-seidel" or initial:
        for n in due:
            if units[n].feedthrough:
                set_op(n, None)
            ops.append((_READ, n, units[n].get_outputs, *offsets[n]))
        for n in due:
            if not units[n].feedthrough:
                set_op(n, None)
    else:  # jacobi
        for n in due:
            ops.append((_READ, n, units[n].get_outputs, *offsets[n]))
        for n in due:
            set_op(n, k)
    return ops


def run(
    units: dict[str, Unit],
    connections: Sequence,
    *,
    start: float,
    stop: float,
    base_step: float,
    steps: dict[str, float],
    algorithm: str = "gauss-seidel",
    observer: Callable[[int, float, dict[str, Unit]], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CosimResult:
    """Co-simulate ``units`` from ``start`` to ``stop``; see the module docstring.

    The result rows are the buffer the units' outputs are written into: at each point every
    unit at a communication point writes its outputs into its columns of the row, the others'
    are copied from the previous row, and inputs are set from the row. What happens at a point
    depends only on its phase in the cycle of the step multiples, so the calls of each phase
    are worked out once (:func:`_exchange_plan`) and replayed.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} (choose {', '.join(ALGORITHMS)})")
    steps = {name: steps.get(name, base_step) for name in units}
    checked = check_steps(steps, base_step, start, stop)
    multiples, n_points = checked["multiples"], checked["n_points"]
    order = dependency_order(units, connections)

    columns = ["time"] + [f"{n}.{v}" for n in units for v in units[n].output_names]
    offsets, col = {}, 1
    for n in units:
        offsets[n] = (col, col + len(units[n].output_names))
        col += len(units[n].output_names)

    # Wiring: for each destination, (source, source columns in the row, destination input
    # indices, transfer period of jacobi), one entry per source.
    wiring: dict[str, list[tuple[str, np.ndarray, np.ndarray, int]]] = {n: [] for n in units}
    grouped: dict[tuple[str, str], tuple[list, list]] = {}
    for c in connections:
        src_i = list(units[c.src].output_names).index(c.src_var)
        dst_i = list(units[c.dst].input_names).index(c.dst_var)
        g = grouped.setdefault((c.dst, c.src), ([], []))
        g[0].append(offsets[c.src][0] + src_i)
        g[1].append(dst_i)
    for (dst, src), (si, di) in grouped.items():
        wiring[dst].append((src, np.array(si, dtype=np.intp), np.array(di, dtype=np.intp),
                            math.lcm(multiples[src], multiples[dst])))

    rows = np.full((n_points + 1, len(columns)), np.nan)
    rows[:, 0] = start + np.arange(n_points + 1) * base_step  # t_k = t0 + k h, as in the loop
    dtype = np.rec.fromarrays(rows[:0].T, names=columns).dtype
    context = dict(algorithm=algorithm, order=order, units=units, multiples=multiples,
                   wiring=wiring, offsets=offsets)
    cycle = math.lcm(*multiples.values()) if multiples else 1
    by_phase = cycle <= _MAX_CYCLE
    exchange_plans: dict = {}
    step_plans: dict = {}

    def phase_key(k: int):
        if by_phase:
            return k % cycle
        return tuple(k % m == 0 for m in multiples.values()) + tuple(
            k % period == 0 for w in wiring.values() for *_, period in w)

    def exchange_plan(k: int) -> list[tuple]:
        key = phase_key(k)
        plan = exchange_plans.get(key)
        if plan is None:
            plan = exchange_plans[key] = _exchange_plan(k, False, **context)
        return plan

    def step_plan(k: int) -> list[tuple]:
        key = phase_key(k)
        plan = step_plans.get(key)
        if plan is None:
            plan = step_plans[key] = [(n, units[n].do_step, multiples[n] * base_step)
                                      for n in order if k % multiples[n] == 0]
        return plan

    def replay(ops: list[tuple], row: np.ndarray, previous: np.ndarray) -> None:
        """Run one exchange plan on a result row: read outputs into it, set inputs from it,
        or hold a unit's outputs from the previous row."""
        nonlocal current
        for kind, current, fn, x, y in ops:  # noqa: B007 - ``current`` names a failure
            if kind == _READ:
                row[x:y] = fn()
            elif kind == _SET:
                fn(x, row[y])
            else:
                row[x:y] = previous[x:y]

    def result(k_done: int, complete: bool, failure: str | None, wall: float) -> CosimResult:
        data = np.asarray(rows[: max(k_done + 1, 0)].view(dtype).reshape(-1))
        return CosimResult(data=data, algorithm=algorithm, steps=steps, base_step=base_step,
                           wall_time_s=wall, complete=complete, failure=failure)

    t_wall = _time.perf_counter()
    k, current, t_now = -1, None, start  # last recorded point, unit being called, its time
    try:
        for n in order:
            current = n
            units[n].enter_initialization(start, stop)
        row = rows[0]
        initial = _exchange_plan(0, True, **context)
        replay(initial, row, row)  # in initialization mode
        for n in order:
            current = n
            units[n].exit_initialization()
        # the outputs as they are after initialization (an FMU may finalise them in
        # exitInitializationMode), passed on as libcosim does before its first step
        replay(initial if algorithm == "gauss-seidel" else exchange_plan(0), row, row)
        current = None
        if observer is not None:
            observer(0, start, units)
        k = 0
        previous = row
        for k1 in range(1, n_points + 1):
            t_now = t = start + (k1 - 1) * base_step
            for current, fn, h in step_plan(k1 - 1):  # noqa: B007 - named by a failure
                fn(t, h)
            t_now = start + k1 * base_step
            row = rows[k1]
            replay(exchange_plan(k1), row, previous)
            current = None
            if observer is not None:
                observer(k1, t_now, units)
            k = k1
            previous = row
            if progress is not None:
                progress(k1, n_points)
    except Exception as exc:
        wall = _time.perf_counter() - t_wall
        t_fail = t_now
        where = current if current in units else "system"
        msg = f"{where} failed at t = {t_fail:g} s: {exc}"
        raise RunFailure(msg, where, t_fail, result(k, False, msg, wall)) from exc
    finally:
        for n in units:
            try:
                units[n].terminate()
            except Exception:  # noqa: BLE001 - terminate must not hide the real error
                pass
    return result(k, True, None, _time.perf_counter() - t_wall)
