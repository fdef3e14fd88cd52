"""Running the tasks: one run per task, what a worker executes, and the in-process executor.

:func:`run_task` is what a worker executes: it takes the system from the payload already on the
worker (:mod:`auvcosim.campaign.payload`), runs it contained
(:func:`auvcosim.simulation.run_prepared` with ``contained=True``: the units in a forked child
that the worker supervises, the summary streamed from its rows) and returns the run's row (and
its summary, and its result CSV with ``keep_traces``). A run that fails
(:class:`~auvcosim.errors.AuvcosimError`: a unit failed mid-run, a bad value) is a row with
status ``failed`` and its message, not an exception: it is deterministic, and retrying it would
fail again. That includes an FMU that crashes (a segfault kills the child, not the worker, whose
row then names the component, the time and the signal) or hangs (the task's ``step_timeout``
and ``timeout``): uncontained, a crash would kill the worker, Dask would retry the task on
another worker, it would crash that one too, and the campaign would lose its workers one by one.
Any other exception leaves the task, so Dask retries it. A SIGINT or SIGTERM of an in-process
campaign (``--workers 1``) during a run raises :class:`~auvcosim.errors.RunInterrupted`, which
stops the campaign.

Two executors share that function and differ only in where it runs: :func:`run_in_process`
(one run after the other, no cluster: ``--workers 1``) and
:func:`auvcosim.campaign.cluster.run_on_dask` (each run one task on dask.distributed).
"""

from __future__ import annotations

import functools
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..analysis.run_metrics import ANALYSES
from ..cosim.contained import scratch
from ..cosim.sink import Recorder, Tee
from ..errors import AuvcosimError, InputError, RunFailure, RunInterrupted, one_line
from ..export import embed
from ..files import archive_limits
from ..model.parameters import PARAMETER_ORDER
from ..model.variables import INTERFACES
from ..results.summary import CONTROLLER_MODELS, Summary, write_results
from ..simulation import MeOptions, RunOptions, prepare, run_prepared
from ..ssp.read import locate_fmu
from . import payload as payload_
from .payload import Payload
from .spec import RunTask
from .table import metrics_of

__all__ = ["Outcome", "run_task", "run_in_process", "error_outcome"]

#: One run at a time per process, whatever the worker's thread count (the FMI engine loads
#: pythonfmu FMUs into this process; a run gains nothing from a second thread under the GIL).
_RUN_LOCK = threading.Lock()

#: Runs are contained (:mod:`auvcosim.cosim.contained`) where the system can fork.
CONTAINED = hasattr(os, "fork")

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
    """The plant's parameters and the controller's bounds of a prepared run (found by FMU
    model, not component name), or None where the system has no such component."""
    nominal = bounds = None
    for name, comp in prepared.spec.components.items():
        itf = INTERFACES.get(comp.model)
        if itf is None:
            continue
        values = {**itf.defaults(), **prepared.settings.get(name, {})}
        if comp.model == "AuvPlant":
            nominal = {p: float(values[p]) for p in PARAMETER_ORDER}
        elif comp.model in CONTROLLER_MODELS:
            bounds = {p: (float(values[f"{p}_min"]), float(values[f"{p}_max"]))
                      for p in PARAMETER_ORDER}
    return nominal, bounds


def _trace(data: Any, failure: str | None) -> bytes:
    with tempfile.TemporaryDirectory(prefix="auvcosim-trace-") as tmp:
        path = Path(tmp) / "results.csv"
        write_results(data, path, failure)
        return path.read_bytes()


@functools.cache
def _model_package() -> str:
    return embed.private_name()


def _preload(prepared: Any) -> None:
    """Before the first contained FMI run in this process: if one of its FMUs carries this
    installation's model package, import that here once (:func:`auvcosim.export.embed.preload`)
    so the forked children need not compile it every run."""
    name = _model_package()
    if name in sys.modules:
        return
    for comp in prepared.spec.components:
        try:
            path = locate_fmu(prepared.spec, comp)
        except InputError:
            continue  # the run reports it
        if embed.carries(path, name):
            embed.preload()
            return


def _run(task: RunTask, prepared: Any) -> tuple[dict[str, Any], Any, str | None]:
    """The contained run of ``task``: its summary (so far, if it failed), its rows (with
    ``keep_traces`` or analyses that need them, else None) and its failure message (None if it
    completed)."""
    if CONTAINED and task.engine == "fmi":
        _preload(prepared)
    acc = Summary(prepared.spec.roles())
    recorder = Recorder() if task.keep_traces or task.analyses else None
    failure = None
    with scratch(redirect=False) as folder:  # what the child extracts; gone with it
        try:
            run_prepared(prepared, consumer=Tee(acc, recorder) if recorder else acc,
                         tmp_dir=folder)
        except RunInterrupted:
            raise  # SIGINT/SIGTERM of an in-process campaign: not this run's failure
        except RunFailure as exc:
            failure = str(exc)
    return acc.result(), recorder.data() if recorder is not None else None, failure


def model_exchange(keys: dict[str, Any]) -> dict[str, Any]:
    """A spec's ``interfaces``, ``me_solver`` and ``me_rtol`` as :class:`RunOptions` fields."""
    out: dict[str, Any] = {}
    if "interfaces" in keys:
        out["interfaces"] = keys["interfaces"]
    if "me_solver" in keys or "me_rtol" in keys:
        out["me"] = MeOptions(solver=keys.get("me_solver", "rk4"), rtol=keys.get("me_rtol"))
    return out


def run_task(task: RunTask) -> Outcome:
    """Run one task on this worker (the payload must be here); returns its outcome."""
    with _RUN_LOCK:
        t0 = time.perf_counter()
        row: dict[str, Any] = {"run_id": task.run_id, "index": task.index, **task.factors,
                               "status": "ok", "message": ""}
        summ: dict[str, Any] = {}
        trace = None
        try:
            with archive_limits(*task.archive_limits):
                system = payload_.local_system(task.digest)
            psets = {c: payload_.local_file(task.digest, n)
                     for c, n in task.parameter_sets.items()}
            settings = {c: dict(v) for c, v in task.settings.items()}
            for comp, name in task.bank_files.items():  # the bank the spec check read
                settings.setdefault(comp, {})["bank_file"] = str(
                    payload_.local_file(task.digest, name))
            prepared = prepare(system, RunOptions(
                parameter_sets=psets, engine=task.engine, algorithm=task.algorithm,
                stop_time=task.stop_time, base_step=task.base_step, steps=task.steps,
                settings=settings, contained=CONTAINED, timeout=task.timeout,
                step_timeout=task.step_timeout, **model_exchange(task.model_exchange)))
            partial, data, failure = _run(task, prepared)
            row["final_time"] = partial.get("final_time")
            if failure is None:
                summ = partial
                row.update(metrics_of(summ, *_roles(prepared)))
                models = {n: c.model for n, c in prepared.spec.components.items()}
                for name in task.analyses:
                    summ[name] = ANALYSES[name](data, models, prepared.settings)
            else:
                row.update(status="failed", message=_one_line(failure))
            if data is not None and task.keep_traces:
                trace = _trace(data, failure)
        except RunInterrupted:
            raise
        except AuvcosimError as exc:
            row.update(status="failed", message=_one_line(str(exc)) if str(exc) else
                       type(exc).__name__)
        row["wall_time_s"] = time.perf_counter() - t0
        row["worker"] = _worker_name()
        return {"row": row, "summary": summ, "trace": trace}


def _one_line(text: str) -> str:
    """The first line of a message, control characters escaped (one row, one line)."""
    return one_line(text.splitlines()[0] if text else "")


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
