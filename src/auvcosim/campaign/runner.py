"""``auvcosim campaign``: a spec's runs executed, recorded as they arrive, tabled and reported.

Output in ``output_dir``::

    campaign.json          the spec's fingerprint, its factors and run ids
    runs.jsonl             the journal: one row per finished run, appended as it arrives
    runs.csv, runs.parquet one row per run, in the spec's order (see auvcosim.campaign.table)
    runs/<id>/summary.json the run's summary (and results.csv with keep_traces)
    index.html             the report (auvcosim.campaign.report)

``resume=True`` keeps the journal and runs only what is missing: runs with no row, or whose row
has status ``error`` (lost outside the run). Run ids hash everything that determines a run, so
a resumed spec that changed runs what is new and the table holds exactly the current spec's
runs. Without ``resume`` the previous campaign in ``output_dir`` is replaced.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..errors import SettingError
from ..files import current_limits
from ..packaged import require
from ..progress import Stages
from ..results.summary import write_json
from .execute import Outcome, run_in_process
from .lock import LOCK_NAME, check_free, hold
from .spec import DEFAULT_MAX_RUNS, CampaignSpec, load_spec
from .table import Journal, columns, write_tables

__all__ = ["CampaignResult", "CampaignOptions", "run", "recorded", "DEFAULT_OUTPUT",
           "DEFAULT_STEP_TIMEOUT", "OUTPUT_FILES", "check_outputs", "check_cluster",
           "check_max_runs", "MAX_WORKERS_PER_CORE"]

DEFAULT_OUTPUT = Path("build/campaign")
#: Seconds one FMI call of a run may take before the run is stopped (as ``simulate``'s).
DEFAULT_STEP_TIMEOUT = 60.0


@dataclass(frozen=True)
class CampaignOptions:
    """How a campaign runs, one field per option of ``auvcosim campaign``.

    ``workers``: local worker processes (None: one per core; 1: every run in this process, no
    cluster); ``scheduler``: the address of an existing Dask cluster (``tcp://host:8786``);
    ``resume``: keep what the output folder holds and run only what is missing;
    ``keep_traces``: also write each run's result CSV to ``runs/<id>/results.csv``;
    ``progress``: show progress on stderr (a bar on a terminal, a line per run otherwise; a
    :class:`~auvcosim.progress.Stages` to count the runs in, e.g. a study's);
    ``retries``: re-runs of a task whose function raised on a worker; ``timeout`` and
    ``step_timeout``: the watchdogs of each run in seconds (None: none), the whole run and one
    FMI call; ``max_runs``: a spec that expands to more runs is refused before any is made.
    """

    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False
    keep_traces: bool = False
    progress: bool | Stages = False
    retries: int = 2
    timeout: float | None = None
    step_timeout: float | None = DEFAULT_STEP_TIMEOUT
    max_runs: int = DEFAULT_MAX_RUNS


@dataclass
class CampaignResult:
    """What :func:`run` did: the table's rows (spec order), where it wrote them, and counts."""

    spec: CampaignSpec
    output_dir: Path
    rows: list[dict[str, Any]]
    executed: int
    skipped: int

    @property
    def columns(self) -> list[str]:
        return columns(self.spec.factors)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] != "ok"]

    @property
    def missing(self) -> int:
        return len(self.spec.runs) - len(self.rows)

    @property
    def complete(self) -> bool:
        return self.missing == 0


class _Recorder:
    """Writes each outcome as it arrives: its folder first, then its journal line (the
    commit point), then the progress bar."""

    def __init__(self, out: Path, journal: Journal, bar: Any):
        self.out, self.journal, self.bar = out, journal, bar
        self.failures = 0
        self.count = 0

    def __call__(self, outcome: Outcome) -> None:
        row = outcome["row"]
        folder = self.out / "runs" / row["run_id"]
        folder.mkdir(parents=True, exist_ok=True)
        write_json({"row": row, "summary": outcome["summary"]}, folder / "summary.json")
        if outcome["trace"] is not None:
            from ..files import write_atomic

            write_atomic(folder / "results.csv", outcome["trace"])
        self.journal.append(row)
        self.count += 1
        self.failures += row["status"] != "ok"
        if self.bar is not None:
            status = row["status"] if row["status"] == "ok" else \
                f"{row['status']}: {row['message']}"[:80]
            self.bar.done(f"run {row['run_id']} {status}, {self.failures} failed")


def _bar(progress: bool | Stages, total: int, initial: int) -> Stages | None:
    """The progress of the runs: a study's shared :class:`Stages`, or the campaign's own."""
    if isinstance(progress, Stages):
        return progress
    if not progress:
        return None
    return Stages("campaign", total, unit="run", initial=initial)


def _start(spec: CampaignSpec, out: Path, resume: bool) -> dict[str, dict[str, Any]]:
    """Prepare ``out`` (its lock held); returns the rows already done (resume) by run id."""
    journal = Journal(out / "runs.jsonl")
    manifest = out / "campaign.json"
    done: dict[str, dict[str, Any]] = {}
    if resume:
        done = journal.read()  # read again under the lock
        journal.repair()
    else:
        if manifest.exists() and (out / "runs").is_dir():
            shutil.rmtree(out / "runs")
        journal.reset()
    write_json({"spec": spec.path, "title": spec.title, "fingerprint": spec.fingerprint,
                "factors": spec.factors, "runs": [r.run_id for r in spec.runs]}, manifest)
    return done


def _rows(spec: CampaignSpec, out: Path) -> list[dict[str, Any]]:
    by_id = Journal(out / "runs.jsonl").read()
    return [by_id[r.run_id] for r in spec.runs if r.run_id in by_id]


#: ``--workers`` is at most this many times the machine's cores (a local cluster of more
#: processes only thrashes); an external ``--scheduler`` brings its own workers.
MAX_WORKERS_PER_CORE = 4


def check_cluster(workers: int | None, scheduler: str | None, client: Any = None) -> None:
    """``workers`` and ``scheduler`` checked by arithmetic (nothing started): at least 1 and
    at most :data:`MAX_WORKERS_PER_CORE` per core, and not both."""
    if workers is not None and workers < 1:
        raise SettingError(f"--workers {workers}: expected at least 1")
    if scheduler and (client is not None or workers is not None):
        raise SettingError("--scheduler: give either a scheduler or a number of workers")
    limit = MAX_WORKERS_PER_CORE * _cores()
    if workers is not None and workers > limit:
        raise SettingError(f"--workers {workers}: more than {limit} ({MAX_WORKERS_PER_CORE} "
                           f"per core on this machine's {_cores()}); for more workers start a "
                           "cluster and give --scheduler")


def check_max_runs(max_runs: int) -> None:
    if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 1:
        raise SettingError(f"--max-runs {max_runs}: expected an integer >= 1")



def recorded(spec: CampaignSpec, output_dir: str | Path) -> CampaignResult:
    """What ``output_dir``'s journal holds of ``spec``'s runs (an interrupted campaign's)."""
    out = Path(output_dir)
    rows = _rows(spec, out) if (out / "runs.jsonl").exists() else []
    return CampaignResult(spec=spec, output_dir=out, rows=rows, executed=len(rows), skipped=0)


def run(spec: str | Path | CampaignSpec, options: CampaignOptions | None = None, *,
        client: Any = None, output_dir: str | Path | None = None,
        report: Callable[..., Any] | None = None) -> CampaignResult:
    """Run a campaign (a TOML spec file, or a :class:`CampaignSpec`).

    Nothing in ``output_dir`` is touched before every check has passed: the options (by
    arithmetic), the spec against the system (:func:`~auvcosim.campaign.spec.load_spec`), the
    output folder against every input (:func:`check_outputs`), its lock, the journal (with
    ``resume``), and the cluster (the scheduler is reached, or the local cluster started).
    Then the folder's lock (:mod:`auvcosim.campaign.lock`) is held until the table and the
    report are written: a second campaign on the same folder is refused.

    Parameters
    ----------
    options : CampaignOptions, optional
        Workers or scheduler, resume, traces, progress, retries and the watchdogs. Every run
        is contained (:mod:`auvcosim.campaign.execute`): an FMU that crashes or hangs fails its
        run (a row with the message), not the worker or the campaign.
    client : distributed.Client, optional
        Run on this client's cluster. Without one: ``options.scheduler`` (an address such as
        ``tcp://host:8786``), else a ``LocalCluster`` of ``options.workers`` processes (default
        one per core, at most :data:`MAX_WORKERS_PER_CORE` per core), or, with ``workers=1``,
        every run in this process with no cluster.
    output_dir : path, optional
        Where the table, the runs and the report go (default ``build/campaign/<spec name>``).
    report : callable, optional
        Writes the report of a :class:`CampaignResult` (default ``index.html``).

    Returns
    -------
    CampaignResult
        Also when interrupted (``KeyboardInterrupt``, or
        :class:`~auvcosim.errors.RunInterrupted` from a SIGINT or SIGTERM during an
        in-process run, propagates after the table and report of the runs done so far are
        written).
    """
    require("campaign", "a campaign")
    o = options or CampaignOptions()
    workers, scheduler, max_runs = o.workers, o.scheduler, o.max_runs
    check_cluster(workers, scheduler, client)
    check_max_runs(max_runs)
    for flag, value in (("timeout", o.timeout), ("step_timeout", o.step_timeout)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SettingError(f"--{flag.replace('_', '-')} {value}: must be a number of "
                               "seconds > 0")
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec, max_runs)
    elif len(spec.runs) > max_runs:
        raise SettingError(f"{spec.path}: {len(spec.runs)} runs, more than --max-runs "
                           f"{max_runs}")
    out = Path(output_dir) if output_dir is not None else DEFAULT_OUTPUT / spec.path.stem
    check_outputs(spec, out)
    check_free(out)
    if o.resume:
        Journal(out / "runs.jsonl").read()  # a corrupt journal is refused before anything
    in_process = workers == 1 or (not scheduler and workers is None and _cores() == 1)
    with contextlib.ExitStack() as stack:
        if client is None and not in_process:
            from .cluster import connect

            client = stack.enter_context(connect(workers=workers, scheduler=scheduler))
        stack.enter_context(hold(out))
        return _run(spec, out, client, o, report)


def _run(spec: CampaignSpec, out: Path, client: Any, o: CampaignOptions,
         report: Callable[..., Any] | None) -> CampaignResult:
    """The campaign in ``out`` (checked, its lock held): on ``client``, or in this process."""
    done = _start(spec, out, o.resume)
    limits = current_limits()
    pending = [replace(t, keep_traces=o.keep_traces, timeout=o.timeout,
                       step_timeout=o.step_timeout,
                       archive_limits=(limits.max_total, limits.max_ratio))
               for t in spec.runs
               if t.run_id not in done or done[t.run_id].get("status") == "error"]
    journal = Journal(out / "runs.jsonl")
    bar = _bar(o.progress, len(spec.runs), len(spec.runs) - len(pending))
    record = _Recorder(out, journal, bar)
    try:
        if not pending:
            pass
        elif client is not None:
            from .cluster import run_on_dask

            run_on_dask(client, pending, spec.payload, record, retries=o.retries)
        else:
            run_in_process(pending, spec.payload, record)
    finally:
        if bar is not None and bar is not o.progress:
            bar.close()
        rows = _rows(spec, out)
        write_tables(rows, columns(spec.factors), out)
        result = CampaignResult(spec=spec, output_dir=out, rows=rows,
                                executed=record.count, skipped=len(spec.runs) - len(pending))
        (report or _report)(result)
    return result


#: The files a campaign writes in its output folder (and ``runs/``, which it replaces).
OUTPUT_FILES = ("campaign.json", "runs.jsonl", "runs.csv", "runs.parquet", "index.html",
                LOCK_NAME)


def check_outputs(spec: CampaignSpec, out: Path) -> None:
    """Refuse an output folder whose files, or whose ``runs/`` (removed unless resuming), would
    be one of the campaign's inputs (:attr:`CampaignSpec.inputs`: the spec, the system, its
    FMUs, parameter sets and bank files), or hold one; and one that is not a folder."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SettingError(f"--output-dir {out}: is not a folder")
    base = out.resolve()
    targets = [base / n for n in OUTPUT_FILES]
    for p in spec.inputs:
        q = Path(p).resolve()
        if q in targets or q == base / "runs" or base / "runs" in q.parents:
            raise SettingError(f"--output-dir {out}: the campaign would overwrite or remove "
                               f"its input {p}; choose another folder")


def _cores() -> int:
    import os

    return os.cpu_count() or 1


def _report(result: CampaignResult) -> None:
    from .report import write_report

    write_report(result)


def manifest(output_dir: str | Path) -> dict[str, Any]:
    """``campaign.json`` of ``output_dir``."""
    return dict(json.loads((Path(output_dir) / "campaign.json").read_text()))
