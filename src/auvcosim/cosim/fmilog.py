"""FMU log messages and the process-wide state that FMU binaries keep.

fmpy's native logger proxy (which formats the printf-style arguments that ctypes cannot pass to
Python) forwards to ONE process-wide Python logger, so every FMU gets the same dispatcher and a
unique ``componentEnvironment`` that routes its messages to its own log (:func:`callbacks`).
:func:`release_pythonfmu` works around pythonfmu 0.7's exit-time double free.
"""

from __future__ import annotations

import atexit
import ctypes
import itertools
import os
from collections import deque
from typing import Any

__all__ = ["STATUS", "status_label", "callbacks", "forget", "set_echo", "note",
           "release_pythonfmu", "release_pythonfmu_states"]

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


def status_label(status: int) -> str:
    """``fmi2Status`` as a word (``ok`` ... ``pending``)."""
    return STATUS[status] if 0 <= status < len(STATUS) else f"status {status}"


def forget(env: int | None) -> None:
    """Stop routing the log messages of environment ``env`` (its instance is freed)."""
    _LOGS.pop(env or 0, None)


_LOGS: dict[int, tuple[deque[str], str]] = {}
_ENVIRONMENTS = itertools.count(1)
_DISPATCHER: Any = None
_ECHO: list[bool] = [False]


def set_echo(on: bool) -> None:
    """Also print every log message on stderr as it arrives (``simulate --verbose``), as
    ``<component>: [<status>] <message>``; a contained run's child inherits the setting."""
    _ECHO[0] = bool(on)


def note(log: deque[str], component: str, line: str) -> None:
    """Add ``line`` to a unit's log (and print it with :func:`set_echo`): the messages that
    are not the FMU's own, e.g. the Model Exchange solver's."""
    log.append(line)
    if _ECHO[0]:
        import sys

        print(f"{component}: {line}".replace("\n", "\\n"), file=sys.stderr, flush=True)


def _dispatch(env: int | None, instance: Any, status: int, category: bytes | None,
              message: bytes | None) -> None:
    try:
        entry = _LOGS.get(env or 0)
        if entry is None:
            return
        text = message.decode("utf-8", "replace") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        cat = "" if cat.startswith("logStatus") else cat  # the status says it already
        note(entry[0], entry[1], f"[{status_label(status)}] {cat + ': ' if cat else ''}{text}")
    except Exception:  # noqa: BLE001 - an exception must not cross the C boundary
        pass


def callbacks(log: deque[str], component: str = "") -> tuple[Any, int]:
    """fmi2CallbackFunctions whose log messages end up in ``log`` (of ``component``, which
    :func:`set_echo` names); returns (struct, env id)."""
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
    _LOGS[env] = (log, component)
    cb = fmi2CallbackFunctions()
    cb.logger = _DISPATCHER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = env
    addLoggerProxy(ctypes.byref(cb))  # (re)points the proxy at _DISPATCHER, cb.logger at it
    return cb, env


def release_pythonfmu(dll: Any) -> bool:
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
    """:func:`release_pythonfmu` for every FMU binary loaded in this process (also those that
    fmpy or libcosim loaded); registered to run at interpreter exit. Returns how many."""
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
        count += release_pythonfmu(dll)
    return count


atexit.register(release_pythonfmu_states)
