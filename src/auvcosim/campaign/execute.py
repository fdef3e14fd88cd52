"""Running the tasks: one run per task, what a worker executes, and the in-process executor.

:func:`run_task` is what a worker executes: it takes the system from the payload already on the
worker (:mod:`auvcosim.campaign.payload`), runs it with :func:`auvcosim.simulation.simulate`
and returns the run's row (and its summary, and its result CSV with ``keep_traces``). A run
that fails (:class:`~auvcosim.errors.AuvcosimError`: a unit failed mid-run, a bad value) is a
row with status ``failed`` and its message, not an exception: it is deterministic, and
retrying it would fail again. Any other exception leaves the task, so Dask retries it.

Two executors share that function and differ only in where it runs: :func:`run_in_process`
(one run after the other, no cluster: ``--workers 1``) and
:func:`auvcosim.campaign.cluster.run_on_dask` (each run one task on dask.distributed).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..analysis.results import summary, write_results
from ..errors import AuvcosimError, RunFailure
from ..model.parameters import PARAMETER_ORDER
from ..model.variables import INTERFACES
from ..simulation import prepare, simulate
from . import payload as payload_
from .payload import Payload
from .spec import RunTask
from .table import metrics_of

__all__ = ["Outcome", "run_task", "run_in_process", "error_outcome"]

#: One run at a time per process, whatever the worker's thread count (the FMI engine loads
#: pythonfmu FMUs into this process; a run gains nothing from a second thread under the GIL).
_RUN_LOCK = threading.Lock()

#: What a task returns: ``{"row": ..., "summary": ..., "trace": bytes | None}``.
Outcome = dict[str, Any]


def _worker_name() -> str:
    if "distributed" in sys.modules:
        from distributed import get_worker

        try:
            return str(get_worker().address)
        except ValueError:
            pass
    return f"local:{os.getpid()}"


def _roles(prepared: Any) -> tuple[dict[str, float] | None, dict[str, tuple[float, float]] | None]:
    """The plant's parameters and the supervisor's bounds of a prepared run (found by FMU
    model, not component name), or None where the system has no such component."""
    nominal = bounds = None
    for name, comp in prepared.spec.components.items():
        itf = INTERFACES.get(comp.model)
        if itf is None:
            continue
        values = {**itf.defaults(), **prepared.settings.get(name, {})}
        if comp.model == "AuvPlant":
            nominal = {p: float(values[p]) for p in PARAMETER_ORDER}
        elif comp.model == "UnfalsifiedSupervisor":
            bounds = {p: (float(values[f"{p}_min"]), float(values[f"{p}_max"]))
                      for p in PARAMETER_ORDER}
    return nominal, bounds


def _trace(result: Any, failure: str | None) -> bytes:
    with tempfile.TemporaryDirectory(prefix="auvcosim-trace-") as tmp:
        path = Path(tmp) / "results.csv"
        write_results(result.data, path, failure)
        return path.read_bytes()


def run_task(task: RunTask) -> Outcome:
    """Run one task on this worker (the payload must be here); returns its outcome."""
    with _RUN_LOCK:
        t0 = time.perf_counter()
        row: dict[str, Any] = {"run_id": task.run_id, "index": task.index, **task.factors,
                               "status": "ok", "message": ""}
        summ: dict[str, Any] = {}
        trace = None
        try:
            system = payload_.local_system(task.digest)
            psets = {c: payload_.local_file(task.digest, n)
                     for c, n in task.parameter_sets.items()}
            kwargs: dict[str, Any] = dict(engine=task.engine, algorithm=task.algorithm,
                                          stop_time=task.stop_time, base_step=task.base_step,
                                          steps=task.steps, settings=task.settings)
            prepared = prepare(system, parameter_sets=psets, **kwargs)
            try:
                result, failure = simulate(prepared.spec, **kwargs), None
            except RunFailure as exc:
                result, failure = exc.result, str(exc)
            data = result.data
            row["final_time"] = float(data["time"][-1]) if len(data) else None
            if failure is None:
                summ = summary(data, result.wall_time_s)
                row.update(metrics_of(summ, *_roles(prepared)))
            else:
                row.update(status="failed", message=failure)
            if task.keep_traces:
                trace = _trace(result, failure)
        except AuvcosimError as exc:
            row.update(status="failed", message=str(exc).splitlines()[0] if str(exc) else
                       type(exc).__name__)
        row["wall_time_s"] = time.perf_counter() - t0
        row["worker"] = _worker_name()
        return {"row": row, "summary": summ, "trace": trace}


def error_outcome(task: RunTask, message: str) -> Outcome:
    """The outcome of a task lost outside its run (status ``error``)."""
    row = {"run_id": task.run_id, "index": task.index, **task.factors, "status": "error",
           "message": message, "wall_time_s": None, "worker": None}
    return {"row": row, "summary": {}, "trace": None}


def run_in_process(tasks: Sequence[RunTask], payload: Payload,
                   on_outcome: Callable[[Outcome], None]) -> None:
    """Run ``tasks`` one after the other in this process."""
    with tempfile.TemporaryDirectory(prefix="auvcosim-campaign-") as tmp:
        payload_.materialize(payload, Path(tmp))
        try:
            for task in tasks:
                on_outcome(run_task(task))
        finally:
            payload_.forget(payload.digest)
