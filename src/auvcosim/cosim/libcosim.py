"""libcosim (the Open Simulation Platform's engine, through libcosimpy) driving a packed ``.ssp``.

libcosim loads the archive on its own (SSD, ParameterBindings, OSP step-size annotations, FMUs)
and runs its fixed-step algorithm, which is what our ``jacobi`` algorithm reproduces. Used by
``tests/cosim/test_libcosim.py`` (agreement) and ``benchmarks/run.py`` (speed).

>>> from auvcosim.cosim import libcosim
>>> run = libcosim.run("build/AUVUnfalsified.ssp", 1.0, ["plant.x"])  # doctest: +SKIP
>>> steps, times, values = run.samples["plant.x"]                     # doctest: +SKIP

Samples are read with libcosimc's ``cosim_observer_slave_get_*_samples`` directly: libcosimpy
0.0.6's ``time_series_*_samples`` trims the sample arrays by counting step numbers equal to 0,
which drops real samples (the initial values are step 0).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LibcosimError

__all__ = ["OBSERVERS", "LibcosimError", "LibcosimResult", "available", "run"]

#: ``time-series``: record ``columns`` at every step (what our engines do for every output);
#: ``last-value``: libcosim's last-value observer (reads every variable each step, keeps the
#: latest); ``none``: no observer (libcosim still transfers the connected variables).
OBSERVERS = ("time-series", "last-value", "none")


@dataclass
class LibcosimResult:
    """``samples``: column -> (step numbers, times in s, values), for ``time-series`` only."""

    samples: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    wall_time_s: float  # simulate_until alone
    load_time_s: float  # loading the archive (FMUs extracted and instantiated)
    n_steps: int
    columns: list[str] = field(default_factory=list)


def available() -> bool:
    """True if libcosimpy and its libcosimc library load."""
    try:
        from libcosimpy._internal import libcosimc

        libcosimc()
    except (ImportError, OSError):
        return False
    return True


@contextlib.contextmanager
def _pinned(cpu: int | None):
    """Pin the calling thread (and the threads it starts meanwhile) to one CPU."""
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {cpu})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def _sample_reader(lib, real: bool):
    fn = lib.cosim_observer_slave_get_real_samples if real else \
        lib.cosim_observer_slave_get_integer_samples
    ctype = ctypes.c_double if real else ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                   ctypes.POINTER(ctype), ctypes.POINTER(ctypes.c_int64),
                   ctypes.POINTER(ctypes.c_int64)]
    fn.restype = ctypes.c_int64
    return fn, ctype


def run(
    ssp: str | Path,
    stop: float,
    columns: Iterable[str] | None = (),
    *,
    observer: str = "time-series",
    base_step: float = 1e-3,
    pin_cpu: int | None = None,
) -> LibcosimResult:
    """Run ``ssp`` with libcosim from 0 to ``stop`` seconds.

    ``columns`` (``component.variable``) are recorded at every step with a time-series observer;
    ``None`` means every output of every component. ``base_step`` only sizes the sample buffers
    (libcosim takes its steps from the archive). ``pin_cpu`` runs libcosim's threads on one CPU
    (to see what its thread scheduling costs).
    """
    from libcosimpy._internal import libcosimc
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    if observer not in OBSERVERS:
        raise ValueError(f"unknown observer {observer!r} (choose {', '.join(OBSERVERS)})")
    log_output_level(CosimLogLevel.ERROR)
    n_steps = int(round(stop / base_step))
    n_max = n_steps + 10
    with _pinned(pin_cpu):
        t0 = time.perf_counter()
        execution = CosimExecution.from_ssp_file(str(ssp))
        if execution is None:
            raise LibcosimError(f"libcosim could not load {ssp}")
        index = {s.name.decode(): s.index for s in execution.slave_infos()}
        variables = {(comp, v.name.decode()): v for comp, i in index.items()
                     for v in execution.slave_variables(i)}
        if columns is None:
            columns = [f"{c}.{n}" for (c, n), v in variables.items()
                       if CosimVariableCausality(v.causality) == CosimVariableCausality.OUTPUT
                       and CosimVariableType(v.type) in (CosimVariableType.REAL,
                                                         CosimVariableType.INTEGER)]
        columns = list(columns) if observer == "time-series" else []
        obs = None
        if observer == "time-series":
            obs = CosimObserver.create_time_series(buffer_size=n_max)
        elif observer == "last-value":
            obs = CosimObserver.create_last_value()
        if obs is not None and not execution.add_observer(obs):
            raise LibcosimError("libcosim refused the observer")
        refs: dict[str, tuple[int, int, bool]] = {}
        for col in columns:
            comp, var = col.split(".", 1)
            v = variables.get((comp, var))
            if v is None:
                raise LibcosimError(f"{ssp}: no variable {col}")
            kind = CosimVariableType(v.type)
            if kind not in (CosimVariableType.REAL, CosimVariableType.INTEGER):
                raise LibcosimError(f"{col}: only Real and Integer variables are recorded")
            refs[col] = (index[comp], v.reference, kind == CosimVariableType.REAL)
            assert obs is not None  # a time-series observer when there are columns
            if not obs.start_time_series(index[comp], v.reference, kind):
                raise LibcosimError(f"libcosim cannot observe {col}")
        t1 = time.perf_counter()
        ok = execution.simulate_until(int(round(stop * 1e9)))
        t2 = time.perf_counter()
    if not ok:
        raise LibcosimError(f"libcosim stopped: {execution.status()}")

    samples = {}
    if obs is not None and refs:
        lib, ptr = libcosimc(), ctypes.cast(obs.ptr(), ctypes.c_void_p)
        readers = {real: _sample_reader(lib, real) for real in (True, False)}
        for col, (slave, ref, real) in refs.items():
            fn, ctype = readers[real]
            values = (ctype * n_max)()
            steps, times = (ctypes.c_int64 * n_max)(), (ctypes.c_int64 * n_max)()
            n = fn(ptr, slave, ref, 0, n_max, values, steps, times)
            if n <= 0:
                raise LibcosimError(f"libcosim recorded no samples of {col}")
            samples[col] = (np.array(steps[:n]), np.array(times[:n]) * 1e-9,
                            np.array(values[:n], dtype=float))
    del execution, obs
    return LibcosimResult(samples=samples, wall_time_s=t2 - t1, load_time_s=t1 - t0,
                          n_steps=n_steps, columns=columns)


def run_columns(ssp: str | Path, stop: float, columns: Sequence[str]) -> dict:
    """``column -> (step numbers, times, values)``: :func:`run` with a time-series observer."""
    return run(ssp, stop, columns).samples
