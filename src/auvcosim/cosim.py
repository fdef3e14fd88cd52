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

__all__ = ["Unit", "RunFailure", "CosimResult", "check_steps", "run", "ALGORITHMS"]

ALGORITHMS = ("gauss-seidel", "jacobi")


class Unit(Protocol):
    name: str
    input_names: Sequence[str]
    output_names: Sequence[str]
    feedthrough: bool

    def enter_initialization(self, t0: float) -> None: ...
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


def _dependency_order(units: dict[str, Unit], connections: Sequence) -> list[str]:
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
    """Co-simulate ``units`` from ``start`` to ``stop``; see the module docstring."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} (choose {', '.join(ALGORITHMS)})")
    steps = {name: steps.get(name, base_step) for name in units}
    checked = check_steps(steps, base_step, start, stop)
    multiples, n_points = checked["multiples"], checked["n_points"]
    order = _dependency_order(units, connections)

    # Wiring: for each destination, (source, source indices, destination indices).
    wiring: dict[str, list[tuple[str, np.ndarray, np.ndarray, int]]] = {n: [] for n in units}
    grouped: dict[tuple[str, str], tuple[list, list]] = {}
    for c in connections:
        src_i = list(units[c.src].output_names).index(c.src_var)
        dst_i = list(units[c.dst].input_names).index(c.dst_var)
        g = grouped.setdefault((c.dst, c.src), ([], []))
        g[0].append(src_i)
        g[1].append(dst_i)
    for (dst, src), (si, di) in grouped.items():
        wiring[dst].append((src, np.array(si), np.array(di),
                            math.lcm(multiples[src], multiples[dst])))

    columns = ["time"] + [f"{n}.{v}" for n in units for v in units[n].output_names]
    offsets, col = {}, 1
    for n in units:
        offsets[n] = (col, col + len(units[n].output_names))
        col += len(units[n].output_names)
    rows = np.full((n_points + 1, len(columns)), np.nan)
    cache: dict[str, np.ndarray] = {}

    def set_inputs(name: str, k: int = 0) -> None:
        nonlocal current
        current = name
        for src, si, di, period in wiring[name]:
            if k % period == 0:
                units[name].set_inputs(di, cache[src][si])

    def read(name: str) -> None:
        nonlocal current
        current = name
        cache[name] = np.array(units[name].get_outputs(), dtype=float)

    def exchange(k: int, initial: bool) -> None:
        due = [n for n in order if k % multiples[n] == 0]
        if algorithm == "gauss-seidel" or initial:
            for n in due:
                if units[n].feedthrough:
                    set_inputs(n)
                read(n)
            for n in due:
                if not units[n].feedthrough:
                    set_inputs(n)
        else:  # jacobi
            for n in due:
                read(n)
            for n in due:
                set_inputs(n, k)

    def record(k: int, t: float) -> None:
        row = rows[k]
        row[0] = t
        for n, (a, b) in offsets.items():
            row[a:b] = cache[n]
        if observer is not None:
            observer(k, t, units)

    def result(k_done: int, complete: bool, failure: str | None, wall: float) -> CosimResult:
        data = np.rec.fromarrays(rows[: k_done + 1].T, names=columns) if k_done >= 0 else \
            np.rec.fromarrays(rows[:0].T, names=columns)
        return CosimResult(data=np.asarray(data), algorithm=algorithm, steps=steps,
                           base_step=base_step, wall_time_s=wall, complete=complete,
                           failure=failure)

    t_wall = _time.perf_counter()
    k, current, t_now = -1, None, start  # last recorded point, unit being called, its time
    try:
        for n in order:
            current = n
            units[n].enter_initialization(start)
        exchange(0, initial=True)
        for n in order:
            current = n
            units[n].exit_initialization()
        # Outputs as they are after initialization (an FMU may finalise them in
        # exitInitializationMode), passed on as libcosim does before its first step.
        exchange(0, initial=algorithm == "gauss-seidel")
        current = None
        record(0, start)
        k = 0
        for k1 in range(1, n_points + 1):
            t_now = t = start + (k1 - 1) * base_step
            for n in order:
                m = multiples[n]
                if (k1 - 1) % m == 0:
                    current = n
                    units[n].do_step(t, m * base_step)
            t_now = start + k1 * base_step
            exchange(k1, initial=False)
            current = None
            record(k1, t_now)
            k = k1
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
