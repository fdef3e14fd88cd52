"""Runs on dask.distributed: a ``LocalCluster`` on this machine or an existing scheduler.

* :func:`connect` gives a client: ``LocalCluster`` with one single-threaded worker process per
  core (or ``workers``), or ``Client(scheduler)`` for a cluster started with ``dask scheduler``
  and ``dask worker``. Every worker must import the same auvcosim version as the client
  (:func:`check_workers`).
* :func:`run_on_dask`: each run is one task. The payload (the system archive and parameter
  sets) travels once per worker in a :class:`PayloadPlugin`, registered with the scheduler, so
  a worker that joins or is restarted later gets it too; tasks carry only its digest. Results
  are collected with ``as_completed`` as they finish. A worker that dies mid-run loses
  nothing: the scheduler runs its task again on another worker (up to
  ``distributed.scheduler.allowed-failures`` times; after that the row has status ``error``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from distributed import Client, LocalCluster, WorkerPlugin, as_completed

from .. import interrupt
from ..errors import SettingError
from . import payload as payload_
from .execute import Outcome, error_outcome, run_task
from .payload import Payload
from .spec import RunTask

__all__ = ["PayloadPlugin", "connect", "check_workers", "run_on_dask", "worker_version"]


class PayloadPlugin(WorkerPlugin):
    """Writes the campaign's payload into the worker's local directory when the worker starts
    (or when the plugin is registered); drops it on teardown."""

    def __init__(self, payload: Payload):
        self.payload = payload

    def setup(self, worker: Any) -> None:
        payload_.materialize(self.payload, Path(worker.local_directory))

    def teardown(self, worker: Any) -> None:
        payload_.forget(self.payload.digest)


def worker_version() -> str:
    """The auvcosim version of this process."""
    from .. import __version__

    return str(__version__)


def check_workers(client: Client, where: str) -> int:
    """The number of workers; :class:`SettingError` if there is none or one has another
    auvcosim version than this process."""
    try:
        versions = client.run(worker_version)
    except Exception as exc:  # noqa: BLE001 - e.g. a worker that cannot import auvcosim
        raise SettingError(f"{where}: a worker cannot run auvcosim ({type(exc).__name__}: "
                           f"{exc}); install auvcosim on every worker") from None
    if not versions:
        raise SettingError(f"{where}: the cluster has no workers")
    ours = worker_version()
    for address, version in sorted(versions.items()):
        if version != ours:
            raise SettingError(f"{where}: worker {address} has auvcosim {version}, this "
                               f"client {ours}; install the same version everywhere")
    return len(versions)


@contextlib.contextmanager
def connect(workers: int | None = None, scheduler: str | None = None,
            timeout: float = 10.0) -> Iterator[Client]:
    """A client for the campaign, closed (with its ``LocalCluster``) on exit."""
    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SettingError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            check_workers(client, f"--scheduler {scheduler}")
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # a worker killed with its process group (a signal to the whole group) makes its nanny's
    # restart fail in this process's event loop: asyncio logs that, not the user's business
    logging.getLogger("asyncio").setLevel(logging.CRITICAL + 1)
    # the workers' and scheduler's own log lines (a cancelled task, a closed comm at shutdown)
    # are not the user's business: a lost run is a row with its message
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        try:
            client.wait_for_workers(n, timeout=120)
            client.run(_leave_sigint)
            yield client
        except KeyboardInterrupt:  # SIGINT or SIGTERM: no shutdown noise from the client side
            interrupt.quiet_dask()
            raise


#: Set by :func:`abort`: every :func:`run_on_dask` of this process stops waiting (a study's
#: campaigns wait in threads, which a signal to the main thread does not reach).
_ABORT = threading.Event()


def abort() -> None:
    """Make every :func:`run_on_dask` of this process raise ``KeyboardInterrupt`` within
    0.1 s (the tables of the runs done are still written by their campaigns)."""
    _ABORT.set()


def _completed(futures: list[Any]) -> Iterator[Any]:
    """The futures as they finish (``as_completed``), polled so that :func:`abort` is seen."""
    pending = as_completed(futures)
    while not pending.is_empty():
        if _ABORT.is_set():
            raise KeyboardInterrupt
        batch = pending.next_batch(block=False)
        if not batch:
            _ABORT.wait(0.1)
        yield from batch


def _leave_sigint() -> None:
    """On a local worker: SIGINT (a Ctrl-C to the whole process group) is the client's to
    handle; the client stops its workers."""
    with contextlib.suppress(ValueError):  # not the worker's main thread
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_on_dask(client: Client, tasks: Sequence[RunTask], payload: Payload,
                on_outcome: Callable[[Outcome], None], retries: int = 2) -> None:
    """Run every task on ``client``'s cluster, each one task; ``on_outcome`` sees each result
    as it arrives. ``retries`` re-runs a task whose function raised (not one whose run failed,
    which is a result)."""
    name = f"auvcosim-payload-{payload.digest}"
    client.register_plugin(PayloadPlugin(payload), name=name)
    futures: dict[Any, RunTask] = {}
    try:
        futures = {client.submit(run_task, t, key=f"auvcosim-run-{t.run_id}", pure=False,
                                 retries=retries): t for t in tasks}
        for future in _completed(list(futures)):
            task = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: BLE001 - a lost task becomes a row; the rest go on
                outcome = error_outcome(task, f"{type(exc).__name__}: {exc}".splitlines()[0])
            future.release()
            on_outcome(outcome)
    except KeyboardInterrupt:
        futures = {}  # the workers are being stopped: nothing to cancel
        raise
    finally:
        if futures:
            client.cancel(list(futures))
        with contextlib.suppress(Exception):  # the cluster may be gone already
            client.unregister_worker_plugin(name)
