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

import json
import math
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..errors import SettingError
from ..files import current_limits
from ..packaged import require
from ..results.summary import write_json
from .execute import Outcome, run_in_process
from .spec import CampaignSpec, load_spec
from .table import Journal, columns, write_tables

__all__ = ["CampaignResult", "run", "DEFAULT_OUTPUT", "DEFAULT_STEP_TIMEOUT", "OUTPUT_FILES",
           "check_outputs"]

DEFAULT_OUTPUT = Path("build/campaign")
#: Seconds one FMI call of a run may take before the run is stopped (as ``simulate``'s).
DEFAULT_STEP_TIMEOUT = 60.0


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
            self.bar.set_postfix_str(f"failed {self.failures}", refresh=False)
            self.bar.update(1)


def _bar(enabled: bool, total: int, initial: int) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", desc="campaign", file=sys.stderr,
                mininterval=0.5, dynamic_ncols=True)


def _start(spec: CampaignSpec, out: Path, resume: bool) -> dict[str, dict[str, Any]]:
    """Prepare ``out``; returns the rows already done (resume) by run id."""
    journal = Journal(out / "runs.jsonl")
    manifest = out / "campaign.json"
    done: dict[str, dict[str, Any]] = {}
    if resume:
        journal.repair()
        done = journal.read()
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


def run(spec: str | Path | CampaignSpec, client: Any = None, *,
        output_dir: str | Path | None = None, workers: int | None = None,
        scheduler: str | None = None, resume: bool = False, keep_traces: bool = False,
        progress: bool = False, retries: int = 2,
        report: Callable[..., Any] | None = None, timeout: float | None = None,
        step_timeout: float | None = DEFAULT_STEP_TIMEOUT) -> CampaignResult:
    """Run a campaign (a TOML spec file, or a :class:`CampaignSpec`).

    Parameters
    ----------
    client : distributed.Client, optional
        Run on this client's cluster. Without one: ``scheduler`` (an address such as
        ``tcp://host:8786``), else a ``LocalCluster`` of ``workers`` processes (default one per
        core), or, with ``workers=1``, every run in this process with no cluster.
    output_dir : path, optional
        Where the table, the runs and the report go (default ``build/campaign/<spec name>``).
    resume : bool
        Keep what ``output_dir`` already holds and run only what is missing.
    keep_traces : bool
        Also write each run's result CSV to ``runs/<id>/results.csv``.
    progress : bool
        A progress bar on stderr: finished runs, failures, time left.
    timeout, step_timeout : float, optional
        Watchdogs of each run, in seconds (None: none): the whole run, and one FMI call. Every
        run is contained (:mod:`auvcosim.campaign.execute`): an FMU that crashes or hangs
        fails its run (a row with the message), not the worker or the campaign.

    Returns
    -------
    CampaignResult
        Also when interrupted (``KeyboardInterrupt``, or
        :class:`~auvcosim.errors.RunInterrupted` from a SIGINT or SIGTERM during an
        in-process run, propagates after the table and report of the runs done so far are
        written).
    """
    require("campaign", "a campaign")
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec)
    if workers is not None and workers < 1:
        raise SettingError(f"--workers {workers}: expected at least 1")
    if scheduler and (client is not None or workers is not None):
        raise SettingError("--scheduler: give either a scheduler or a number of workers")
    for flag, value in (("timeout", timeout), ("step_timeout", step_timeout)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SettingError(f"--{flag.replace('_', '-')} {value}: must be a number of "
                               "seconds > 0")
    out = Path(output_dir) if output_dir is not None else DEFAULT_OUTPUT / spec.path.stem
    check_outputs(spec, out)
    out.mkdir(parents=True, exist_ok=True)
    done = _start(spec, out, resume)
    limits = current_limits()
    pending = [replace(t, keep_traces=keep_traces, timeout=timeout, step_timeout=step_timeout,
                       archive_limits=(limits.max_total, limits.max_ratio))
               for t in spec.runs
               if t.run_id not in done or done[t.run_id].get("status") == "error"]
    journal = Journal(out / "runs.jsonl")
    bar = _bar(progress, len(spec.runs), len(spec.runs) - len(pending))
    record = _Recorder(out, journal, bar)
    try:
        if not pending:
            pass
        elif client is not None:
            from .cluster import run_on_dask

            run_on_dask(client, pending, spec.payload, record, retries=retries)
        elif workers == 1 or (not scheduler and workers is None and _cores() == 1):
            run_in_process(pending, spec.payload, record)
        else:
            from .cluster import connect, run_on_dask

            with connect(workers=workers, scheduler=scheduler) as own:
                run_on_dask(own, pending, spec.payload, record, retries=retries)
    finally:
        if bar is not None:
            bar.close()
        rows = _rows(spec, out)
        write_tables(rows, columns(spec.factors), out)
        result = CampaignResult(spec=spec, output_dir=out, rows=rows,
                                executed=record.count, skipped=len(spec.runs) - len(pending))
        (report or _report)(result)
    return result


#: The files a campaign writes in its output folder (and ``runs/``, which it replaces).
OUTPUT_FILES = ("campaign.json", "runs.jsonl", "runs.csv", "runs.parquet", "index.html")


def check_outputs(spec: CampaignSpec, out: Path) -> None:
    """Refuse an output folder whose files, or whose ``runs/`` (removed unless resuming), would
    be one of the campaign's inputs (:attr:`CampaignSpec.inputs`), or hold one."""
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
