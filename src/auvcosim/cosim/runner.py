"""The compiled plan runner: the points of a run replayed in C (``runner.c``).

:class:`~auvcosim.cosim.algorithm.ExchangePlanner` stays the one source of truth and the
Python loop (:func:`auvcosim.cosim.algorithm.run`, ``runner="python"``) the reference. Here
the planner's operations of each phase (steps, reads, sets, holds) are flattened into arrays
of four int32 each and replayed chunk by chunk by a small C function that calls the FMI
functions fmpy has already loaded, straight into the rows of the sink's buffer. It writes the
same beacon as the Python loop (:class:`~auvcosim.cosim.sink.Beacon`), so containment names
the unit, the call and the time of a crash or a hang; a status above Warning stops it, and
the unit raises the Python loop's error. Model Exchange units integrated with RK4 and without
events are stepped in C too, with the stage order of :mod:`auvcosim.cosim.me`.

Initialization stays in Python; so do an ``observer`` (called at every point), the native
engine's cores and CVode. ``runner="auto"`` replays in C when every unit can run in it,
``"c"`` insists (a :class:`~auvcosim.errors.SettingError` naming the unit that cannot).

``runner.c`` ships in the package and is compiled at first use with the zig toolchain of the
``ziglang`` package (``python -m ziglang cc``), into a cache folder (``AUVCOSIM_CACHE``, else
``$XDG_CACHE_HOME/auvcosim``, else ``~/.cache/auvcosim``), one library per source version.
"""

from __future__ import annotations

import ctypes
import math
import os
import platform
import subprocess
import sys
import tempfile
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FmuCallError, SettingError

__all__ = ["RUNNERS", "library", "check_runner", "reasons", "NativeReplay", "cache_dir",
           "csv_formatter"]

RUNNERS = ("auto", "c", "python")
SOURCE = Path(__file__).with_name("runner.c")
FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-shared", "-fPIC", "-g0")
#: Points replayed per call (a Ctrl-C in process is seen, and progress reported, between two).
SLICE = 1024
#: The calls a failure names, by the index runner.c gives them.
CALLS = ("fmi2DoStep", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2SetReal",
         "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives")
_OP = {"step": 0, "read": 1, "set": 2, "hold": 3}

_p, _i32, _d = ctypes.c_void_p, ctypes.c_int32, ctypes.c_double


class _Unit(ctypes.Structure):
    _fields_ = [("component", _p), ("set_real", _p), ("get_real", _p), ("get_integer", _p),
                ("get_boolean", _p), ("do_step", _p), ("set_time", _p), ("set_states", _p),
                ("get_derivatives", _p), ("code", _d), ("n_real", _i32), ("n_int", _i32),
                ("n_bool", _i32), ("real_vr", _p), ("real_pos", _p), ("int_vr", _p),
                ("int_pos", _p), ("bool_vr", _p), ("bool_pos", _p), ("real_buf", _p),
                ("int_buf", _p), ("me", _i32), ("nx", _i32), ("n_sub", _i32), ("xs", _p),
                ("work", _p), ("held_t", _d), ("held_xs", _i32), ("time", _d)]


class _Plan(ctypes.Structure):
    _fields_ = [("n_units", _i32), ("units", _p), ("ops", _p), ("plan_first", _p),
                ("plan_count", _p), ("step_h", _p), ("set_vr", _p), ("set_col", _p),
                ("set_buf", _p), ("n_cols", _i32), ("start", _d), ("base_step", _d),
                ("beacon", _p)]


class _Outcome(ctypes.Structure):
    _fields_ = [("failed", _i32), ("unit", _i32), ("call", _i32), ("status", _i32),
                ("stepping", _i32), ("pad", _i32), ("k", ctypes.c_int64), ("call_t", _d)]


# ------------------------------------------------------------------------ the library


def cache_dir() -> Path:
    """Where the compiled runner is kept."""
    if os.environ.get("AUVCOSIM_CACHE"):
        return Path(os.environ["AUVCOSIM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "auvcosim"


_LIBRARY: list[Any] = []  # [CDLL] once loaded, [str] once it failed


def _suffix() -> str:
    return ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" else ".so"


def _compile(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem + "-", suffix=_suffix(), dir=path.parent)
    os.close(fd)
    cmd = [sys.executable, "-m", "ziglang", "cc", *FLAGS, str(SOURCE), "-o", tmp]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
            raise OSError(lines[0] if lines else f"exit status {proc.returncode}")
        os.replace(tmp, path)
    except subprocess.TimeoutExpired:
        raise OSError("the compiler took more than 600 s") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def library() -> ctypes.CDLL:
    """The compiled runner, built at first use (an :class:`OSError` saying why it cannot)."""
    if _LIBRARY:
        if isinstance(_LIBRARY[0], str):
            raise OSError(_LIBRARY[0])
        return _LIBRARY[0]
    source = SOURCE.read_bytes()
    tag = (" ".join(FLAGS) + sys.platform + platform.machine()).encode()
    # a cache key, not a check of the file: crc32 (zlib is loaded already; hashlib is not)
    key = f"{zlib.crc32(source):08x}{zlib.crc32(tag):08x}{len(source):x}"
    path = cache_dir() / f"runner-{key}{_suffix()}"
    try:
        if not path.is_file():
            _compile(path)
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        _LIBRARY.append(f"the compiled runner cannot be built or loaded ({exc})")
        raise OSError(_LIBRARY[0]) from None
    fn = lib.auvcosim_replay
    fn.restype = ctypes.c_int64
    fn.argtypes = [ctypes.POINTER(_Plan), ctypes.c_int64, ctypes.c_int64, _p, _p, _p, _p,
                   ctypes.POINTER(_Outcome)]
    _LIBRARY.append(lib)
    return lib


def ryu_tables() -> tuple[np.ndarray, np.ndarray]:
    """The tables of ``runner.c``'s shortest-digits algorithm (Ryu), from exact integers:
    ``floor(2^(bits(5^i) - 1 + 125) / 5^i) + 1`` for i < 342 and the top 125 bits of ``5^i``
    for i < 326, each as (low, high) uint64."""
    mask = (1 << 64) - 1
    inv, pos = [], []
    for i in range(342):
        p5 = 5**i
        v = (1 << (p5.bit_length() - 1 + 125)) // p5 + 1
        inv += [v & mask, v >> 64]
    for i in range(326):
        p5 = 5**i
        shift = p5.bit_length() - 125
        v = p5 >> shift if shift >= 0 else p5 << -shift
        pos += [v & mask, v >> 64]
    return np.array(inv, dtype=np.uint64), np.array(pos, dtype=np.uint64)


_TABLES: list[Any] = []


def csv_formatter(whole: Sequence[int] = ()) -> Callable[[np.ndarray], bytes] | None:
    """A function that gives the CSV text of a block of rows (each value as ``repr`` writes
    it, commas, ``\\r\\n`` after each row), formatted in C (``runner.c``: the shortest
    digits that read back as the same double, Ryu, laid out as ``repr`` lays them out), or
    None where the compiled library is not available. The columns ``whole`` (Integer and
    Boolean outputs) are written as ``repr(int(value))`` writes them (a NaN as ``nan``)."""
    try:
        lib = library()
    except OSError:
        return None
    if not _TABLES:
        _TABLES.extend(ryu_tables())
        lib.auvcosim_ryu_tables(_TABLES[0].ctypes.data_as(_p), _TABLES[1].ctypes.data_as(_p))
    fn = lib.auvcosim_format_csv
    fn.restype = ctypes.c_int64
    fn.argtypes = [_p, ctypes.c_int64, ctypes.c_int32, _p, _p, ctypes.c_int64]
    masks: dict[int, np.ndarray] = {}

    def text(block: np.ndarray) -> bytes:
        block = np.ascontiguousarray(block, dtype=np.float64)
        n_rows, n_cols = block.shape
        if not n_cols:
            return b"\r\n" * n_rows
        mask = masks.get(n_cols)
        if mask is None:
            mask = masks[n_cols] = np.zeros(n_cols, dtype=np.uint8)
            mask[[j for j in whole if j < n_cols]] = 1
        out = ctypes.create_string_buffer(n_rows * (n_cols * 26 + 2) + 8)
        n = fn(block.ctypes.data, n_rows, n_cols, mask.ctypes.data, out, len(out))
        if n < 0:  # (the buffer holds the longest text; not reached)
            raise ValueError("the text of a block did not fit its buffer")
        return out.raw[:n]

    return text


def check_runner(runner: str) -> str:
    """``runner`` checked (a :class:`SettingError` naming ``--runner``)."""
    if runner not in RUNNERS:
        raise SettingError(f"--runner {runner}: choose {', '.join(RUNNERS)}")
    return runner


def reasons(units: dict[str, Any], observer: object = None) -> list[str]:
    """Why these units cannot be replayed in C before they are initialised (empty: they
    may be; a Model Exchange unit may still announce a time event in initialization)."""
    why = ["an observer is called at every point"] if observer is not None else []
    for name, unit in units.items():
        if not hasattr(unit, "native_calls"):
            why.append(f"{name} is not an FMU (the native engine's core)")
        elif getattr(unit, "solver", "rk4") != "rk4":
            why.append(f"{name} integrates with CVode")
    return why


# ------------------------------------------------------------------------ the replay


class _Table:
    """The flattened operations, grown as new phases come up."""

    def __init__(self) -> None:
        self.ops: list[int] = []
        self.first: list[int] = []
        self.count: list[int] = []
        self.set_vr: list[int] = []
        self.set_col: list[int] = []
        self.step_h: list[float] = []
        self.ids: dict[tuple[int, ...], int] = {}
        self.max_set = 1

    def add(self, ops: list[tuple[int, int, int, int]]) -> int:
        flat = tuple(x for op in ops for x in op)
        plan = self.ids.get(flat)
        if plan is None:
            plan = self.ids[flat] = len(self.first)
            self.first.append(len(self.ops) // 4)
            self.count.append(len(ops))
            self.ops.extend(flat)
        return plan

    def h_index(self, h: float) -> int:
        for i, x in enumerate(self.step_h):
            if x == h:
                return i
        self.step_h.append(h)
        return len(self.step_h) - 1

    def set_block(self, vrs: list[int], columns: list[int]) -> int:
        offset = len(self.set_vr)
        self.set_vr.extend(vrs)
        self.set_col.extend(columns)
        self.max_set = max(self.max_set, len(vrs))
        return offset


class NativeReplay:
    """The points of one run replayed by the compiled runner (see the module docstring)."""

    def __init__(self, planner: Any, calls: dict[str, Any], slots: Any, start: float):
        self.planner, self.calls, self.start = planner, calls, start
        self.names = list(planner.units)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.lib = library()
        self.table = _Table()
        self._sets: dict[tuple[Any, ...], int] = {}  # a Set's unit, inputs, columns -> offset
        self._keep: list[Any] = []  # numpy arrays the structs point into
        self._beacon = (ctypes.c_double * 4).from_buffer(slots)
        self.units = (_Unit * len(self.names))()
        for i, n in enumerate(self.names):
            self._fill(self.units[i], calls[n])
        self.plan = _Plan(n_units=len(self.names), units=ctypes.addressof(self.units),
                          n_cols=len(planner.columns), start=start,
                          base_step=planner.base_step,
                          beacon=ctypes.addressof(self._beacon))
        self._step_ids: dict[Any, int] = {}
        self._exchange_ids: dict[Any, int] = {}
        self._arrays: list[Any] = []
        self._published = -1
        self.outcome = _Outcome()

    def _array(self, values: Any, dtype: Any) -> int:
        a = np.ascontiguousarray(np.array(values, dtype=dtype).reshape(-1))
        if not a.size:
            a = np.zeros(1, dtype=dtype)
        self._keep.append(a)
        return int(a.ctypes.data)

    def _fill(self, u: _Unit, c: Any) -> None:
        f = c.functions
        u.component = c.component
        u.set_real, u.get_real = f["fmi2SetReal"], f["fmi2GetReal"]
        u.get_integer, u.get_boolean = f["fmi2GetInteger"], f["fmi2GetBoolean"]
        u.do_step = f["fmi2DoStep"]
        u.code = float(c.code)
        u.time = math.nan
        layout = {call: (vrs, pos) for call, vrs, pos in c.outputs}
        n_int = 1
        for call, prefix in (("fmi2GetReal", "real"), ("fmi2GetInteger", "int"),
                             ("fmi2GetBoolean", "bool")):
            vrs, pos = layout.get(call, ([], []))
            setattr(u, f"n_{prefix}", len(vrs))
            setattr(u, f"{prefix}_vr", self._array(vrs, np.uint32))
            setattr(u, f"{prefix}_pos", self._array(pos, np.int32))
            if prefix != "real":
                n_int = max(n_int, len(vrs))
        u.real_buf = self._array(np.zeros(max(1, len(layout.get("fmi2GetReal", ([], []))[0]))),
                                 np.float64)
        u.int_buf = self._array(np.zeros(n_int), np.intc)
        if c.me:
            me = c.me
            u.me, u.nx, u.n_sub = 1, me["nx"], me["n_sub"]
            u.set_time, u.set_states = f["fmi2SetTime"], f["fmi2SetContinuousStates"]
            u.get_derivatives = f["fmi2GetDerivatives"]
            xs = np.array(me["xs"], dtype=np.float64)
            work = np.zeros(6 * me["nx"])
            self._keep += [xs, work]
            u.xs, u.work = int(xs.ctypes.data), int(work.ctypes.data)
            u.held_t, u.held_xs = float(me["held_t"]), int(bool(me["held_xs"]))
            c.me["xs_array"] = xs

    # -- the plans --------------------------------------------------------------------------
    def _flatten_steps(self, k: int) -> list[tuple[int, int, int, int]]:
        return [(_OP["step"], self.index[n], self.table.h_index(h), 0)
                for n, _, h in self.planner.steps(k)]

    def _flatten_exchange(self, k: int) -> list[tuple[int, int, int, int]]:
        out = []
        for op in self.planner.plan(k):  # Read, Set or Hold of the algorithm (told apart by
            if hasattr(op, "get_outputs"):  # their fields: this module does not import it)
                out.append((_OP["read"], self.index[op.unit], op.start, 0))
            elif not hasattr(op, "set_inputs"):
                out.append((_OP["hold"], self.index[op.unit], op.start, op.stop))
            else:
                key = (op.unit, tuple(int(i) for i in op.inputs),
                       tuple(int(c) for c in op.columns))
                offset = self._sets.get(key)
                if offset is None:
                    vrs = [self.calls[op.unit].input_vrs[i] for i in key[1]]
                    if any(v is None for v in vrs):  # (refused already in initialization)
                        raise FmuCallError(f"{op.unit}: only Real inputs can be connected")
                    offset = self._sets[key] = self.table.set_block(
                        [int(v) for v in vrs if v is not None], list(key[2]))
                out.append((_OP["set"], self.index[op.unit], offset, len(op.inputs)))
        return out

    def _ids(self, ks: np.ndarray, cache: dict[Any, int],
             flatten: Callable[[int], list[tuple[int, int, int, int]]]) -> np.ndarray:
        keys, group, first = self.planner.phase_groups(ks)
        ids = np.empty(len(keys), dtype=np.int32)
        for g, key in enumerate(keys):
            plan = cache.get(key)
            if plan is None:
                plan = cache[key] = self.table.add(flatten(int(first[g])))
            ids[g] = plan
        return np.ascontiguousarray(ids[group])

    def _publish(self) -> None:
        """The table's arrays to the plan struct (again after it has grown)."""
        t = self.table
        if len(t.first) == self._published:
            return
        arrays = [np.array(t.ops or [0], dtype=np.int32), np.array(t.first, dtype=np.int32),
                  np.array(t.count, dtype=np.int32), np.array(t.step_h or [0.0]),
                  np.array(t.set_vr or [0], dtype=np.uint32),
                  np.array(t.set_col or [0], dtype=np.int32), np.zeros(t.max_set)]
        self._arrays = arrays
        p = self.plan
        (p.ops, p.plan_first, p.plan_count, p.step_h, p.set_vr, p.set_col,
         p.set_buf) = (int(a.ctypes.data) for a in arrays)
        self._published = len(t.first)

    # -- the run ------------------------------------------------------------------------
    def step_points(self, chunk: Any, n_points: int, cursor: Any,
                    progress: Callable[[int, int], None] | None) -> None:
        """Points 1..n_points, as :func:`auvcosim.cosim.algorithm._step_points`."""
        base_step = self.planner.base_step
        previous = np.array(chunk.buffer[0])
        k1 = 1
        try:
            while k1 <= n_points:
                if k1 == chunk.end:  # the buffer is full: the run goes on in the next one
                    previous = np.array(chunk.buffer[-1])  # the sink may reuse the buffer
                    chunk.next()
                rows = chunk.buffer
                if not (rows.flags.c_contiguous and rows.dtype == np.float64):
                    raise FmuCallError("the row buffer is not a contiguous float64 array")
                last = min(n_points, chunk.end - 1, k1 + SLICE - 1)
                ks = np.arange(k1, last + 1, dtype=np.int64)
                step_ids = self._ids(ks - 1, self._step_ids, self._flatten_steps)
                exchange_ids = self._ids(ks, self._exchange_ids, self._flatten_exchange)
                self._publish()
                i = k1 - chunk.k0
                prev = previous if i == 0 else rows[i - 1]
                done = self.lib.auvcosim_replay(
                    ctypes.byref(self.plan), k1, last, rows[i:].ctypes.data,
                    prev.ctypes.data, step_ids.ctypes.data, exchange_ids.ctypes.data,
                    ctypes.byref(self.outcome))
                cursor.k = int(done)
                if progress is not None:  # after each point, as the Python loop
                    for k in range(k1, cursor.k + 1):
                        progress(k, n_points)
                if self.outcome.failed:
                    self._raise(cursor, base_step)
                cursor.time = self.start + cursor.k * base_step
                k1 = last + 1
        finally:
            self._done()

    def _raise(self, cursor: Any, base_step: float) -> None:
        """The error the Python loop raises for the call that failed."""
        o = self.outcome
        name = self.names[o.unit]
        unit = self.planner.units[name]
        cursor.unit = name
        k = int(o.k)
        cursor.time = self.start + ((k - 1) if o.stepping else k) * base_step
        call = CALLS[o.call] if 0 <= o.call < len(CALLS) else f"call {o.call}"
        if call == "fmi2DoStep":
            h = self.planner.multiples[name] * base_step
            call = f"fmi2DoStep(t = {cursor.time:g} s, h = {h:g} s)"
        elif call in ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives"):
            call = f"{call}(t = {o.call_t:g} s)"
        unit._fail(call, int(o.status))

    def _done(self) -> None:
        """Each unit told where the replay left it."""
        for i, n in enumerate(self.names):
            u, me = self.units[i], self.calls[n].me
            state = {}
            if me:
                state = {"xs": me["xs_array"].copy(), "held_t": u.held_t,
                         "held_xs": bool(u.held_xs)}
            if u.time == u.time:  # stepped at least once
                self.planner.units[n].native_done(u.time, state)
        self._beacon = None  # type: ignore[assignment]


def native_replay(planner: Any, runner: str, slots: Any, start: float) -> NativeReplay | None:
    """The compiled replay of an initialised run, or None for the Python loop (``runner``
    ``python``, or ``auto`` when a unit cannot run in C: ``c`` then raises a
    :class:`SettingError` naming it)."""
    if runner == "python":
        return None
    why = reasons(planner.units)
    calls: dict[str, Any] = {}
    if not why:
        for name, unit in planner.units.items():
            c = unit.native_calls(planner.multiples[name] * planner.base_step)
            if isinstance(c, str):
                why.append(c)
            else:
                calls[name] = c
    if not why:
        try:
            library()
        except OSError as exc:
            why.append(str(exc))
    if why:
        if runner == "c":
            raise SettingError(f"--runner c: {'; '.join(why)} (use --runner python or auto)")
        return None
    return NativeReplay(planner, calls, slots, start)
