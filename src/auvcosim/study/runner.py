"""``auvcosim study``: stage the system, run one campaign per variant, collect, aggregate, report.

Output in ``output_dir`` (default ``build/study``)::

    index.html               the report (self-contained, figures embedded)
    study.json               set-up, every run's metrics, the cells' medians and spreads,
                             the verdict on "7 s against 10 s", the comparison
    figures/*.png            the report's figures
    system/                  the study's system: the variants, the controllers' parameter sets
    campaigns/<variant>.toml and campaigns/<variant>/   each campaign's spec and its output

Every spec is checked before any run starts (bad input: :class:`~auvcosim.errors.SettingError`,
exit 2). All campaigns share one Dask client (a ``LocalCluster`` of ``workers`` processes, an
existing ``scheduler``, or with ``workers=1`` every run in this process). A run that fails is a
row with its message (the study goes on; :attr:`StudyResult.failed` lists them, exit 1).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SettingError
from ..packaged import require
from ..results.summary import write_json
from .aggregate import assemble
from .design import CONTROLLERS, SPEC_DIR, SYSTEM_DIR, Controller, Run, stage, write_specs

__all__ = ["DEFAULT_OUTPUT", "FULL", "QUICK", "StudyResult", "run_study", "collect"]

DEFAULT_OUTPUT = Path("build/study")
#: ``(stop time [s], seeds per seeded scenario)`` of the full study and of ``--quick``.
FULL = (20.0, 10)
QUICK = (2.0, 2)


@dataclass
class StudyResult:
    """What :func:`run_study` wrote: the folder and the content of ``study.json``."""

    output_dir: Path
    study: dict[str, Any]

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.study["runs"] if r["status"] != "ok"]


def _check(stop_time: float, seeds: int, workers: int | None, scheduler: str | None) -> None:
    if not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time) and stop_time > 0):
        raise SettingError(f"--stop-time {stop_time}: expected a finite number > 0")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise SettingError(f"--seeds {seeds}: expected an integer >= 1")
    if workers is not None and workers < 1:
        raise SettingError(f"--workers {workers}: expected at least 1")
    if scheduler and workers is not None:
        raise SettingError("--scheduler: give either a scheduler or a number of workers")


@contextlib.contextmanager
def _client(client: Any, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """The client every campaign shares (None: every run in this process)."""
    import os

    if client is not None:
        yield client
    elif workers == 1 or (not scheduler and workers is None and (os.cpu_count() or 1) == 1):
        yield None
    else:
        from ..campaign.cluster import connect

        with connect(workers=workers, scheduler=scheduler) as own:
            yield own


def collect(runs: Sequence[Run], results: Sequence[Any]) -> list[dict[str, Any]]:
    """One record per run of every campaign: which cell it is, its status, and its summary
    (with the ``study`` analysis) from ``runs/<id>/summary.json``."""
    records = []
    for run, result in zip(runs, results, strict=True):
        for row in result.rows:
            rec: dict[str, Any] = {
                "controller": run.controllers[row[run.factor] if run.factor else ""],
                "scenario": run.scenario, "variant": run.variant,
                "seed": row[run.seed_factor] if run.seed_factor else None,
                "run_id": row["run_id"], "status": row["status"], "message": row["message"]}
            path = result.output_dir / "runs" / row["run_id"] / "summary.json"
            if row["status"] == "ok" and path.is_file():
                rec["summary"] = json.loads(path.read_text(encoding="utf-8"))["summary"]
            records.append(rec)
    return records


def _execute(specs: Sequence[Any], runs: Sequence[Run], out: Path, client: Any,
             progress: bool) -> list[Any]:
    """Every campaign, in this process one after the other (``client`` None), or all at once
    on the client (one thread each submits its runs, so no worker idles while a campaign
    waits for its last run)."""
    from concurrent.futures import ThreadPoolExecutor

    from ..campaign import run as run_campaign

    t0 = time.perf_counter()

    def one(spec: Any, r: Run) -> Any:
        result = run_campaign(spec, client=client, workers=1 if client is None else None,
                              output_dir=out / SPEC_DIR / r.variant, report=lambda _r: None)
        if progress:
            print(f"study: {r.variant}: {len(spec.runs)} runs done at "
                  f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
        return result

    if client is None:
        return [one(spec, r) for spec, r in zip(specs, runs, strict=True)]
    with ThreadPoolExecutor(max_workers=len(specs)) as pool:
        futures = [pool.submit(one, spec, r) for spec, r in zip(specs, runs, strict=True)]
        return [f.result() for f in futures]


def run_study(output_dir: str | Path = DEFAULT_OUTPUT, *, stop_time: float | None = None,
              seeds: int | None = None, quick: bool = False, workers: int | None = None,
              scheduler: str | None = None, client: Any = None, progress: bool = False,
              controllers: Sequence[Controller] = CONTROLLERS, engine: str = "native"
              ) -> StudyResult:
    """Run the study (module docstring). ``stop_time`` and ``seeds`` default to :data:`FULL`,
    or :data:`QUICK` with ``quick``; ``client`` is any ``distributed.Client``."""
    from ..campaign import load_spec

    require("campaign", "the study")
    stop, n_seeds = QUICK if quick else FULL
    stop = stop if stop_time is None else stop_time
    n_seeds = n_seeds if seeds is None else seeds
    _check(stop, n_seeds, workers, scheduler)
    out = Path(output_dir)
    stage(out / SYSTEM_DIR, controllers)
    runs = write_specs(out, stop, n_seeds, engine, controllers)
    specs = [load_spec(r.spec) for r in runs]
    t0 = time.perf_counter()
    with _client(client, workers, scheduler) as c:
        results = _execute(specs, runs, out, c, progress)
    wall = time.perf_counter() - t0
    setup = {"stop_time": stop, "seeds": n_seeds, "engine": engine, "quick": quick,
             "runs": sum(len(s.runs) for s in specs), "wall_time_s": wall,
             "workers": workers, "scheduler": scheduler}
    study = assemble(collect(runs, results), controllers, setup)
    write_json(study, out / "study.json")
    from .report import write_report

    write_report(study, out)
    return StudyResult(out, study)
