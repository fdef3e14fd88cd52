"""Where result rows go while a run goes on: bounded chunks handed to a consumer.

The algorithm (:func:`auvcosim.cosim.algorithm.run`) writes each point's row into a buffer that
a :class:`Sink` lends it, and hands the buffer back when it is full (:meth:`Sink.flush`) or the
run ends (:meth:`Sink.close`), so a run holds a bounded number of rows whatever its stop time.

* :class:`BufferedSink` owns one buffer of ``chunk_rows`` rows and passes every full chunk to a
  :class:`RowConsumer` (a file writer, a summary, an in-memory :class:`Recorder`, or several
  through :class:`Tee`);
* :class:`Recorder` keeps every row in memory (what :func:`auvcosim.simulation.simulate`
  returns by default); it refuses, before the run, a result larger than the memory available;
* :class:`Beacon` is a few numbers in shared memory that say where the run is (the last
  committed point, the unit and FMI call under way, its time): a supervising process reads it
  when the process running the units dies or stops making progress
  (:mod:`auvcosim.cosim.contained`).

Rows are float64, ``time`` first (the algorithm's row layout); a block passed to a consumer is
valid only during the call (the buffer is reused).
"""

from __future__ import annotations

import math
import mmap
import os
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from ..errors import SettingError

__all__ = ["CHUNK_ROWS", "Sink", "RowConsumer", "BufferedSink", "Recorder", "Tee", "Beacon",
           "CALLS", "CODES_PER_UNIT", "BEFORE_FIRST_ROW", "available_memory"]

#: Rows per chunk (about 1.6 MB for the paper's 49 columns).
CHUNK_ROWS = 4096


class Sink(Protocol):
    """Lends the algorithm buffers of rows and takes them back filled."""

    def open(self, columns: Sequence[str], n_rows: int) -> np.ndarray:
        """The first buffer (rows x ``len(columns)``) of a run of ``n_rows`` rows."""
        ...

    def flush(self, n: int) -> np.ndarray:
        """The first ``n`` rows of the current buffer are done; returns the next buffer."""
        ...

    def close(self, n: int) -> None:
        """The run ended (complete or not): the first ``n`` rows of the buffer are its last."""
        ...


class RowConsumer(Protocol):
    """What a :class:`BufferedSink` feeds: the columns once, then blocks of rows."""

    def begin(self, columns: Sequence[str], n_rows: int) -> None: ...

    def rows(self, block: np.ndarray) -> None: ...


class Tee:
    """Several consumers fed the same rows, in order."""

    def __init__(self, *consumers: RowConsumer):
        self.consumers = consumers

    def begin(self, columns: Sequence[str], n_rows: int) -> None:
        for c in self.consumers:
            c.begin(columns, n_rows)

    def rows(self, block: np.ndarray) -> None:
        for c in self.consumers:
            c.rows(block)


class BufferedSink:
    """One buffer of ``chunk_rows`` rows, each full chunk passed to ``consumer``."""

    def __init__(self, consumer: RowConsumer, chunk_rows: int = CHUNK_ROWS):
        self.consumer = consumer
        self.chunk_rows = chunk_rows
        self._buffer = np.zeros((0, 0))

    def open(self, columns: Sequence[str], n_rows: int) -> np.ndarray:
        self.consumer.begin(columns, n_rows)
        self._buffer = np.full((max(1, min(self.chunk_rows, n_rows)), len(columns)), np.nan)
        return self._buffer

    def flush(self, n: int) -> np.ndarray:
        if n:
            self.consumer.rows(self._buffer[:n])
        return self._buffer

    def close(self, n: int) -> None:
        self.flush(n)


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), if known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class Recorder:
    """Every row in memory, in one array allocated when the run starts.

    A result larger than the memory available (:func:`available_memory`) is refused before
    the run with a :class:`~auvcosim.errors.SettingError` (never a ``MemoryError`` midway):
    stream such a run to a file instead.
    """

    def __init__(self) -> None:
        self.columns: tuple[str, ...] = ()
        self._rows = np.zeros((0, 0))
        self.n = 0

    def begin(self, columns: Sequence[str], n_rows: int) -> None:
        need = n_rows * len(columns) * 8
        free = available_memory()
        if free is not None and need > free:
            raise SettingError(
                f"stop time: {n_rows} points x {len(columns)} columns need "
                f"{need / 2**30:.3g} GiB in memory ({free / 2**30:.3g} GiB available); stream "
                "the result to a file (auvcosim simulate --output-file) or shorten the run")
        self.columns = tuple(columns)
        self._rows = np.empty((n_rows, len(columns)))
        self.n = 0

    def rows(self, block: np.ndarray) -> None:
        self._rows[self.n:self.n + len(block)] = block
        self.n += len(block)

    def data(self) -> np.ndarray:
        """The rows so far as a structured array (``time`` first)."""
        dtype = np.dtype([(name, float) for name in self.columns])
        return np.asarray(self._rows[:self.n].view(dtype).reshape(-1))


#: What a unit is doing, as written to the beacon (``code = CODES_PER_UNIT * unit index +
#: call``): ``loading`` is extracting the FMU and setting its parameters, ``initialization``
#: fmi2SetupExperiment and a Model Exchange unit's first event iteration.
CALLS = ("loading", "initialization", "fmi2SetReal", "fmi2GetReal/Integer", "fmi2DoStep",
         "terminate", "fmi2Instantiate", "fmi2EnterInitializationMode",
         "fmi2ExitInitializationMode")
#: Codes per unit on the beacon (room for every call of :data:`CALLS`).
CODES_PER_UNIT = 16
#: The calls before a unit's first communication point (a failure there has no row).
BEFORE_FIRST_ROW = ("loading", "initialization", "fmi2Instantiate",
                    "fmi2EnterInitializationMode", "fmi2ExitInitializationMode")


class Beacon:
    """Where the run is, in four float64 slots of (optionally shared) memory.

    ``POINT`` is the last committed point ``k`` (-1 before the first), ``CODE`` the unit and
    call under way (``CODES_PER_UNIT * unit index + index in`` :data:`CALLS`; -1 for none),
    ``TIME`` the
    start time of the last ``fmi2DoStep``. Writes are single stores, cheap enough for every
    FMI call. ``shared=True`` maps anonymous shared memory, which a forked child inherits.
    """

    POINT, CODE, TIME, STAMP = 0, 1, 2, 3

    def __init__(self, shared: bool = False):
        self._map = mmap.mmap(-1, 32) if shared else bytearray(32)
        self.slots = memoryview(self._map).cast("d")
        self.slots[self.POINT] = -1.0
        self.slots[self.CODE] = -1.0
        self.slots[self.TIME] = math.nan

    def mark(self, unit: int, call: int) -> None:
        self.slots[self.CODE] = CODES_PER_UNIT * unit + call

    def snapshot(self) -> tuple[float, float, float]:
        """``(point, code, time)`` as now."""
        s = self.slots
        return s[self.POINT], s[self.CODE], s[self.TIME]

    def state(self) -> bytes:
        """The slots as bytes (to compare two looks; NaN-safe)."""
        return self.slots.tobytes()

    @staticmethod
    def decode(code: float) -> tuple[int, str] | None:
        """``(unit index, call name)`` of a ``CODE`` value, or None."""
        if not code >= 0:
            return None
        unit, call = divmod(int(code), CODES_PER_UNIT)
        return unit, CALLS[call] if call < len(CALLS) else f"call {call}"
