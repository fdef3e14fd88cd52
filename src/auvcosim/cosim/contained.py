"""Contained runs: the units run in a child process that a supervising parent watches.

An FMU is native code in our address space: if it crashes (any signal) or loops, the process
that loaded it goes with it. So :func:`run_contained` forks a child that makes the units and
runs the algorithm, and the parent only supervises and consumes the rows:

* **Rows** go through two buffers in shared memory (anonymous ``mmap``, inherited by the fork):
  the child fills one while the parent consumes the other, and a buffer is reused only after
  the parent has acknowledged it (a pipe carries the small messages). Memory is bounded by the
  two buffers whatever the stop time, and nothing is pickled per row.
* **Where the run is** is in a :class:`~auvcosim.cosim.sink.Beacon` in shared memory: the last
  committed point, and the unit and FMI call under way (each FMI call is announced there
  before it is made). When the child dies, the parent reads the rows committed since the last
  buffer straight from shared memory, so the partial result ends at the last complete point,
  and names the component, the call, the time and the signal.
* **Watchdogs:** ``timeout`` bounds the wall time of the whole run, ``step_timeout`` the time
  the beacon may stay unchanged (one FMI call, or one point of a native run). Either ends the
  child with SIGKILL and the run as a failure.
* **Signals:** while supervising, SIGINT and SIGTERM are recorded, not raised; the parent then
  stops the child itself and reports an interruption (never an FMU failure). The child ignores
  SIGINT (a Ctrl-C reaches the whole process group) and, when the parent dies (SIGTERM by
  ``PR_SET_PDEATHSIG`` on Linux, and a thread that watches its parent, which also runs while
  an FMU's native code loops), removes the run's temporary files and exits.
* **Temporary files** of a run (extracted archives and FMUs) live in one folder,
  :func:`scratch`, which the parent removes whatever happened; folders left by a process that
  was killed with SIGKILL are removed by the next run.

The child is forked (``os.fork``; not :mod:`multiprocessing`'s ``Process``, which a daemonic
process such as a Dask worker may not start), so the job, the units' settings and the consumer
are not pickled; this needs a POSIX system.
"""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import gc
import math
import mmap
import os
import pickle
import select
import shutil
import signal
import socket
import struct
import sys
import tempfile
import threading
import time as _time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, SettingError
from ..files import process_alive
from .algorithm import CosimResult
from .sink import BEFORE_FIRST_ROW, CHUNK_ROWS, Beacon, RowConsumer

__all__ = ["Outcome", "run_contained", "scratch", "signals_recorded", "BUFFER_BYTES",
           "SCRATCH_PREFIX"]

#: Bytes of each of the two shared row buffers (a chunk is at most this big).
BUFFER_BYTES = 8 * 2**20
#: Name prefix of a run's temporary folder (``auvcosim-run-<pid>-...`` in the temp dir).
SCRATCH_PREFIX = "auvcosim-run-"
_TICK = 0.05  # seconds between two looks at the beacon
_INTERRUPTS = (signal.SIGINT, signal.SIGTERM)


@dataclass
class Outcome:
    """How a contained run ended.

    ``result`` holds the child's run facts (its ``data`` is empty: the rows went to the
    consumer), ``rows`` how many rows the consumer got. ``failure`` is set when the run failed
    (a unit's error, a crash, a watchdog), with ``unit`` and ``time``; ``signal`` when the
    supervisor was interrupted (SIGINT, SIGTERM); ``input_error`` when the child refused its
    input before the run (nothing was consumed).
    """

    result: CosimResult | None = None
    rows: int = 0
    failure: str | None = None
    unit: str | None = None
    time: float | None = None
    signal: int | None = None
    input_error: InputError | None = None


# ------------------------------------------------------------------------ the scratch folder


def _sweep(folder: str) -> None:
    """Remove run folders whose process is gone (killed before it could clean up)."""
    try:
        entries = os.listdir(folder)
    except OSError:
        return
    for name in entries:
        if not name.startswith(SCRATCH_PREFIX):
            continue
        pid = name[len(SCRATCH_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not process_alive(int(pid)):
            shutil.rmtree(os.path.join(folder, name), ignore_errors=True)


@contextlib.contextmanager
def scratch(redirect: bool = True) -> Iterator[Path]:
    """A temporary folder for everything a run extracts, removed at the end.

    While it is open, :data:`tempfile.tempdir` points at it (``redirect``), so archives and
    FMUs extracted by this process and by a forked child land inside it; with
    ``redirect=False`` this process's temporary files stay where they were and only a child
    given the folder (:func:`run_contained`'s ``tmp_dir``) uses it. Stale folders of dead
    processes are removed first.
    """
    base = tempfile.gettempdir()
    _sweep(base)
    folder = tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-", dir=base)
    previous = tempfile.tempdir
    if redirect:
        tempfile.tempdir = folder
    try:
        yield Path(folder)
    finally:
        if redirect:
            tempfile.tempdir = previous
        shutil.rmtree(folder, ignore_errors=True)


def _scratch_folder() -> list[Path]:
    """The scratch folder in use, if any (what a child removes when the parent dies)."""
    current = tempfile.tempdir
    if current and Path(current).name.startswith(f"{SCRATCH_PREFIX}{os.getpid()}-"):
        return [Path(current)]
    return []


# ------------------------------------------------------------------------ the pipe


class _Connection:
    """One end of a pipe of pickled messages, as :func:`multiprocessing.Pipe` gives (``send``,
    ``recv``, ``poll``, ``close``; :class:`EOFError` once the other end is closed), over a
    socket pair: a contained run then does not import :mod:`multiprocessing`."""

    _HEADER = struct.Struct("!Q")

    def __init__(self, sock: socket.socket):
        self._sock = sock

    def send(self, obj: object) -> None:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        self._sock.sendall(self._HEADER.pack(len(data)) + data)

    def _read(self, n: int) -> bytes:
        buf = bytearray(n)
        view, got = memoryview(buf), 0
        while got < n:
            k = self._sock.recv_into(view[got:])
            if not k:
                raise EOFError("the other end of the pipe is closed")
            got += k
        return bytes(buf)

    def recv(self) -> Any:
        (n,) = self._HEADER.unpack(self._read(self._HEADER.size))
        return pickle.loads(self._read(n))

    def poll(self, timeout: float = 0.0) -> bool:
        """True if a message (or the end of the pipe) is waiting, within ``timeout`` s."""
        if self._sock.fileno() < 0:
            raise OSError("the pipe is closed")
        readable, _, _ = select.select([self._sock], [], [], timeout)
        return bool(readable)

    def close(self) -> None:
        self._sock.close()


def _pipe() -> tuple[_Connection, _Connection]:
    a, b = socket.socketpair()
    return _Connection(a), _Connection(b)


# ------------------------------------------------------------------------ the child


class _SharedSink:
    """The child's sink: two buffers in shared memory, handed over through the pipe."""

    def __init__(self, conn: Any, memory: mmap.mmap):
        self.conn, self.memory = conn, memory
        self.index = 0
        self.unacked = [False, False]
        self.views = np.zeros((2, 0, 0))

    def open(self, columns: Sequence[str], n_rows: int) -> np.ndarray:
        per_row = 8 * len(columns)
        rows = min(CHUNK_ROWS, max(1, n_rows), BUFFER_BYTES // per_row)
        if rows < 1:
            raise SettingError(f"{len(columns)} result columns do not fit a row buffer of "
                               f"{BUFFER_BYTES} bytes")
        self.views = np.frombuffer(self.memory, dtype=np.float64,
                                   count=2 * rows * len(columns)).reshape(2, rows, len(columns))
        self.conn.send(("open", list(columns), rows, n_rows))
        return self.views[0]

    def flush(self, n: int) -> np.ndarray:
        self.conn.send(("chunk", self.index, n))
        self.unacked[self.index] = True
        self.index = 1 - self.index
        while self.unacked[self.index]:
            kind, i = self.conn.recv()
            self.unacked[i] = False
        return self.views[self.index]

    def close(self, n: int) -> None:
        if n:
            self.conn.send(("chunk", self.index, n))


def _die_with_parent(parent: int, cleanup: Sequence[Path]) -> None:
    """On Linux, SIGTERM when the parent dies; then remove ``cleanup`` and exit."""

    def clean_and_exit(code: int) -> None:
        for path in cleanup:
            for p in path.parent.glob(path.name) if "*" in path.name else [path]:
                if p.is_dir():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
        os._exit(code)

    def on_term(signum: int, frame: Any) -> None:
        if os.getppid() == parent:  # the parent lives and stops us itself when it decides
            return
        clean_and_exit(128 + signum)

    def orphan_watch() -> None:
        """The same from a thread, for a child stuck in an FMU's native code (ctypes releases
        the GIL during the call, so this thread runs while the main one is stuck)."""
        while os.getppid() == parent:
            _time.sleep(0.2)
        clean_and_exit(128 + signal.SIGTERM)

    signal.signal(signal.SIGTERM, on_term)
    threading.Thread(target=orphan_watch, name="auvcosim-orphan-watch", daemon=True).start()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before prctl
        on_term(signal.SIGTERM, None)


def _facts(result: CosimResult | None) -> dict[str, Any] | None:
    if result is None:
        return None
    return {"algorithm": result.algorithm, "steps": result.steps, "base_step": result.base_step,
            "wall_time_s": result.wall_time_s, "complete": result.complete,
            "failure": result.failure, "extra": result.extra}


def _child_main(job: Callable[[Any, Beacon], CosimResult], conn: Any, beacon: Beacon,
                memory: mmap.mmap, parent: int, cleanup: Sequence[Path],
                tmp_dir: Path | None = None) -> None:
    if tmp_dir is not None:
        tempfile.tempdir = str(tmp_dir)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.disable()  # a crash is the parent's to report, on one line
    _die_with_parent(parent, cleanup)
    from ..errors import RunFailure

    try:
        try:
            conn.send(("done", _facts(job(_SharedSink(conn, memory), beacon))))
        except RunFailure as exc:
            conn.send(("failed", str(exc), exc.unit, exc.time, _facts(exc.result)))
        except InputError as exc:
            conn.send(("input-error", type(exc).__name__, str(exc)))
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which decides
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        conn.close()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)  # no exit handlers: the FMUs' libraries are never unloaded here


# ------------------------------------------------------------------------ the parent


def _signal_name(signum: int) -> str:
    try:
        name = signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"
    text = signal.strsignal(signum)
    return f"{name} ({text})" if text else name


class _Supervisor:
    """The parent's side of one contained run."""

    def __init__(self, consumer: RowConsumer, names: Sequence[str], clock: tuple[float, float],
                 beacon: Beacon, memory: mmap.mmap, conn: Any,
                 progress: Callable[[int, int], None] | None):
        self.consumer, self.names, self.clock = consumer, list(names), clock
        self.beacon, self.memory, self.conn, self.progress = beacon, memory, conn, progress
        self.views: np.ndarray | None = None
        self.n_rows = 0
        self.received = 0
        self.filling = 0  # the buffer the child is filling
        self.outcome = Outcome()
        self.finished = False

    def handle(self, msg: tuple[Any, ...], ack: bool = True) -> None:
        kind = msg[0]
        if kind == "open":
            _, columns, rows, self.n_rows = msg
            self.consumer.begin(columns, self.n_rows)
            self.views = np.frombuffer(self.memory, dtype=np.float64,
                                       count=2 * rows * len(columns)).reshape(
                2, rows, len(columns))
        elif kind == "chunk":
            _, index, n = msg
            assert self.views is not None
            self._consume(self.views[index][:n])
            self.filling = 1 - index
            if ack:
                with contextlib.suppress(OSError):  # the child may have ended after its last
                    self.conn.send(("ack", index))
        elif kind in ("done", "failed"):
            self.outcome.result = _result(msg[-1])
            if kind == "failed":
                self.outcome.failure, self.outcome.unit, self.outcome.time = msg[1:4]
            self.finished = True
        elif kind == "input-error":
            from .. import errors

            cls = getattr(errors, msg[1], InputError)
            self.outcome.input_error = cls(msg[2]) if isinstance(cls, type) and issubclass(
                cls, InputError) else InputError(msg[2])
            self.finished = True
        else:  # "error": a bug or an environment problem in the child
            self.outcome.failure = f"the co-simulation process failed: {msg[1]}"
            self.finished = True

    def _consume(self, block: np.ndarray) -> None:
        if len(block):
            self.consumer.rows(block)
            self.received += len(block)
            self.outcome.rows = self.received
            if self.progress is not None:
                self.progress(self.received, self.n_rows)

    def salvage(self) -> None:
        """After the child died: the buffers it handed over that are still in the pipe,
        then the rows it committed since."""
        self.drain()
        if self.finished:
            return
        committed = int(self.beacon.slots[Beacon.POINT]) + 1
        if self.views is not None and committed > self.received:
            self._consume(self.views[self.filling][:committed - self.received])

    def drain(self) -> None:
        """Handle what is still in the pipe (until the child's last word, if it said it)."""
        while not self.finished:
            try:
                if not self.conn.poll(0):
                    break
                msg = self.conn.recv()
            except (EOFError, OSError):
                break
            self.handle(msg, ack=False)

    def where(self) -> tuple[str, str, float]:
        """``(component, call, time)`` the beacon shows."""
        point, code, t_step = self.beacon.snapshot()
        start, h = self.clock
        decoded = Beacon.decode(code)
        if decoded is None:
            return "system", "", start + (point + 1) * h
        unit, call = decoded
        name = self.names[unit] if unit < len(self.names) else f"unit {unit}"
        if call == "fmi2DoStep" and math.isfinite(t_step):
            return name, call, t_step
        if call in BEFORE_FIRST_ROW or point < 0:
            return name, call, start
        if call == "terminate":  # after the last point
            return name, call, start + point * h
        return name, call, start + (point + 1) * h

    def fail(self, what: str) -> None:
        unit, call, t = self.where()
        during = f" in {call}" if call else ""
        self.outcome.failure = f"{unit} {what}{during} at t = {t:g} s"
        self.outcome.unit, self.outcome.time = unit, t


def _result(facts: dict[str, Any] | None) -> CosimResult | None:
    if facts is None:
        return None
    return CosimResult(data=np.zeros(0), **facts)


@contextlib.contextmanager
def signals_recorded() -> Iterator[list[int]]:
    """SIGINT and SIGTERM recorded in a list instead of raised (main thread only)."""
    caught: list[int] = []
    try:
        previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum))
                    for s in _INTERRUPTS}
    except ValueError:  # not the main thread: signals stay as they are
        previous = {}
    try:
        yield caught
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


class _Child:
    """A child forked to run ``target(*args)``, which ends it with ``os._exit``.

    Not :class:`multiprocessing.Process`: that refuses to start from a daemonic process, and a
    Dask worker is one (``distributed.worker.daemon``), yet a campaign's runs must be
    contained there too. ``exitcode`` is as ``multiprocessing`` gives it: the exit status, or
    minus the signal that ended the child.
    """

    def __init__(self, target: Callable[..., None], args: tuple[Any, ...]):
        self.target, self.args = target, args
        self.pid: int | None = None
        self.exitcode: int | None = None

    def start(self) -> None:
        pid = os.fork()
        if pid == 0:  # the child: never returns into the caller's code
            try:
                self.target(*self.args)
            finally:
                os._exit(70)  # only if the target raised before its own os._exit
        self.pid = pid

    def _reap(self, flags: int) -> None:
        if self.exitcode is not None or self.pid is None:
            return
        try:
            pid, status = os.waitpid(self.pid, flags)
        except ChildProcessError:  # reaped elsewhere (a SIGCHLD handler): status unknown
            self.exitcode = 255
            return
        if pid:
            self.exitcode = os.waitstatus_to_exitcode(status)

    def is_alive(self) -> bool:
        self._reap(os.WNOHANG)
        return self.pid is not None and self.exitcode is None

    def join(self) -> None:
        self._reap(0)


def run_contained(job: Callable[[Any, Beacon], CosimResult], consumer: RowConsumer, *,
                  names: Sequence[str], clock: tuple[float, float],
                  limits: tuple[float | None, float | None] = (None, None),
                  cleanup: Sequence[Path] = (),
                  progress: Callable[[int, int], None] | None = None,
                  tmp_dir: Path | None = None) -> Outcome:
    """Run ``job(sink, beacon)`` in a forked child; its rows go to ``consumer`` here.

    Parameters
    ----------
    job
        Makes the units and runs :func:`auvcosim.cosim.algorithm.run` with the given sink and
        beacon (the units announce their FMI calls on it: unit ``i`` is ``names[i]``).
    consumer
        Gets ``begin`` when the child has made its units, then every block of rows.
    names, clock
        The components in unit order, and ``(start, base_step)``: what a failure names.
    limits
        ``(timeout, step_timeout)``: wall-clock limits in seconds for the run and for one FMI
        call (None: none).
    cleanup
        Files, folders and globs (a ``*`` in the name) the child removes if the parent dies
        first; the scratch folder (:data:`tempfile.tempdir` inside :func:`scratch`) is one.
    progress
        ``progress(rows consumed, rows in the run)`` after each block.
    tmp_dir
        A folder (from ``scratch(redirect=False)``) that the child, and only the child, takes
        as its :data:`tempfile.tempdir`, so what it extracts is removed with that folder while
        this process's own temporary files stay where they are (a Dask worker's threads).
    """
    timeout, step_timeout = limits
    beacon = Beacon(shared=True)
    memory = mmap.mmap(-1, 2 * BUFFER_BYTES)
    parent_conn, child_conn = _pipe()
    sup = _Supervisor(consumer, names, clock, beacon, memory, parent_conn, progress)
    folders = [Path(tmp_dir)] if tmp_dir is not None else _scratch_folder()
    with signals_recorded() as caught:
        proc = _Child(_child_main, (job, child_conn, beacon, memory, os.getpid(),
                                    [*cleanup, *folders], tmp_dir))
        gc.freeze()  # the child's collector then leaves the inherited objects (and pages) alone
        try:
            proc.start()
        finally:
            gc.unfreeze()
        child_conn.close()
        try:
            try:
                _supervise(sup, proc, caught, timeout, step_timeout)
            finally:
                if proc.is_alive() and proc.pid:
                    os.kill(proc.pid, signal.SIGKILL)
                proc.join()
            sup.salvage()
        finally:
            parent_conn.close()
        if caught and sup.outcome.failure is None and not sup.finished:
            sup.outcome.signal = caught[0]
    return sup.outcome


def _supervise(sup: _Supervisor, proc: Any, caught: list[int], timeout: float | None,
               step_timeout: float | None) -> None:
    """Handle the child's messages until it finishes, dies, hangs, times out or a signal
    arrives."""
    conn = sup.conn
    t0 = last_change = _time.monotonic()
    last = sup.beacon.state()
    while not sup.finished:
        if caught:
            return
        if conn.poll(_TICK):
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                msg = None
            if msg is not None:
                sup.handle(msg)
                last_change = _time.monotonic()
                continue
            proc.join()  # the pipe is closed: the child has ended
            _died(sup, proc.exitcode)
            return
        if not proc.is_alive():
            proc.join()
            _died(sup, proc.exitcode)
            return
        now = _time.monotonic()
        snap = sup.beacon.state()
        if snap != last:
            last, last_change = snap, now
        elif step_timeout is not None and now - last_change > step_timeout:
            sup.fail(f"made no progress for {step_timeout:g} s (step timeout)")
            return
        if timeout is not None and now - t0 > timeout:
            sup.fail(f"was stopped by the run's timeout of {timeout:g} s")
            return


def _died(sup: _Supervisor, exitcode: int | None) -> None:
    """The child has ended: a failure unless its last message (``done``, ``failed``...),
    sent just before it exited, is still in the pipe."""
    sup.drain()
    if sup.finished:
        return
    if exitcode is not None and exitcode < 0:
        sup.fail(f"crashed: the co-simulation process died of {_signal_name(-exitcode)}")
    else:
        sup.fail(f"ended the co-simulation process (exit status {exitcode})")
