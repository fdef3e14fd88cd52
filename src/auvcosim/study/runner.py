"""``auvcosim study``: stage the system, run one campaign per variant, collect, aggregate, report.

Output in ``output_dir`` (default ``build/study``)::

    index.html               the report (self-contained, figures embedded)
    study.json               set-up, every run's metrics, the cells' medians and spreads,
                             the verdict on "7 s against 10 s", the comparison
    figures/*.png            the report's figures
    system/                  the study's system: the variants, the controllers' parameter sets
    campaigns/<variant>.toml and campaigns/<variant>/   each campaign's spec and its output

Nothing in ``output_dir`` is touched before every check has passed: the options by arithmetic
(the number of runs at most :data:`~auvcosim.campaign.spec.DEFAULT_MAX_RUNS`, the workers), then
the system and every spec, staged and checked in a temporary folder, the folder's lock
(:mod:`auvcosim.campaign.lock`) and the cluster; only then are ``system/`` and the specs moved
in (bad input: :class:`~auvcosim.errors.SettingError`, exit 2, nothing written). All campaigns
share one Dask client (a ``LocalCluster`` of ``workers`` processes, an existing ``scheduler``,
or with ``workers=1`` every run in this process). A run that fails is a
row with its message (the study goes on; :attr:`StudyResult.failed` lists them, exit 1).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..campaign.lock import check_free, hold
from ..campaign.spec import DEFAULT_MAX_RUNS
from ..errors import RunInterrupted, SettingError
from ..packaged import require
from ..results.summary import write_json
from .aggregate import assemble
from .design import CONTROLLERS, SPEC_DIR, SYSTEM_DIR, Controller, Run, seed_key, stage, write_specs

__all__ = ["DEFAULT_OUTPUT", "FULL", "QUICK", "StudyResult", "run_study", "collect",
           "count_runs", "max_seeds"]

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


def _check(stop_time: float, seeds: int, workers: int | None, scheduler: str | None,
           controllers: Sequence[Controller], client: Any = None) -> None:
    """The options, by arithmetic: nothing is written or started."""
    from ..campaign.runner import check_cluster

    if not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time) and stop_time > 0):
        raise SettingError(f"--stop-time {stop_time}: expected a finite number > 0")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise SettingError(f"--seeds {seeds}: expected an integer >= 1")
    check_cluster(workers, scheduler, client)
    n = count_runs(seeds, controllers)
    if n > DEFAULT_MAX_RUNS:
        raise SettingError(f"--seeds {seeds}: {n} runs, more than the limit of "
                           f"{DEFAULT_MAX_RUNS} (at most {max_seeds(controllers)} seeds)")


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
    waits for its last run). ``progress``: one stage per run (:mod:`auvcosim.progress`)."""
    from concurrent.futures import ThreadPoolExecutor

    from ..campaign import CampaignOptions
    from ..campaign import run as run_campaign
    from ..progress import Stages

    stages = Stages("study", sum(len(s.runs) for s in specs), unit="run", enabled=progress)

    def one(spec: Any, r: Run) -> Any:
        return run_campaign(spec, CampaignOptions(workers=1 if client is None else None,
                                                  progress=stages),
                            client=client, output_dir=out / SPEC_DIR / r.variant,
                            report=lambda _r: None)

    with stages:
        if client is None:
            return [one(spec, r) for spec, r in zip(specs, runs, strict=True)]
        with ThreadPoolExecutor(max_workers=len(specs)) as pool:
            futures = [pool.submit(one, spec, r) for spec, r in zip(specs, runs, strict=True)]
            try:
                return [f.result() for f in futures]
            except BaseException:
                from ..campaign.cluster import abort

                abort()  # the campaigns' threads stop waiting, write their tables and end
                for f in futures:
                    f.cancel()
                raise


def _write_partial(out: Path, specs: Sequence[Any], runs: Sequence[Run],
                   setup: dict[str, Any]) -> None:
    """An interrupted study: ``study.json`` (``"partial": true``) with the runs done so far,
    and an ``index.html`` that says it is partial (no aggregates over missing cells)."""
    from ..analysis import report as html
    from ..campaign.runner import recorded
    from ..files import write_atomic

    records = collect(runs, [recorded(s, out / SPEC_DIR / r.variant)
                             for s, r in zip(specs, runs, strict=True)])
    total = sum(len(s.runs) for s in specs)
    write_json({"partial": True, "setup": {**setup, "runs": total}, "runs": records},
               out / "study.json")
    text = (f"PARTIAL: the study was interrupted after {len(records)} of {total} runs. "
            "study.json holds the runs done; run the study again for the report.")
    write_atomic(out / "index.html", html.html_page(
        "auvcosim study (partial)", [("Interrupted", html.paragraph(text))]))


def run_study(output_dir: str | Path = DEFAULT_OUTPUT, *, stop_time: float | None = None,
              seeds: int | None = None, quick: bool = False, options: Any = None,
              client: Any = None, controllers: Sequence[Controller] = CONTROLLERS,
              engine: str = "native") -> StudyResult:
    """Run the study (module docstring). ``stop_time`` and ``seeds`` default to :data:`FULL`,
    or :data:`QUICK` with ``quick``; ``options`` (a
    :class:`~auvcosim.campaign.runner.CampaignOptions`) gives the ``workers`` or the
    ``scheduler`` and ``progress``; ``client`` is any ``distributed.Client``."""
    from ..campaign import CampaignOptions, load_spec

    o = options or CampaignOptions()
    workers, scheduler, progress = o.workers, o.scheduler, o.progress

    require("campaign", "the study")
    stop, n_seeds = QUICK if quick else FULL
    stop = stop if stop_time is None else stop_time
    n_seeds = n_seeds if seeds is None else seeds
    _check(stop, n_seeds, workers, scheduler, controllers, client)
    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise SettingError(f"--output-dir {out}: is not a folder")
    check_free(out)
    with tempfile.TemporaryDirectory(prefix="auvcosim-study-") as tmp:
        staged = Path(tmp)  # the system and specs, checked here before out is touched
        stage(staged / SYSTEM_DIR, controllers)
        runs = write_specs(staged, stop, n_seeds, engine, controllers)
        specs = [load_spec(r.spec) for r in runs]
        with contextlib.ExitStack() as stack:
            c = stack.enter_context(_client(client, workers, scheduler))
            stack.enter_context(hold(out))
            specs, runs = _move(staged, out, specs, runs)
            t0 = time.perf_counter()
            try:
                results = _execute(specs, runs, out, c, bool(progress))
            except (KeyboardInterrupt, RunInterrupted):
                _write_partial(out, specs, runs, {"stop_time": stop, "seeds": n_seeds,
                                                  "engine": engine, "quick": quick})
                raise
            wall = time.perf_counter() - t0
            setup = {"stop_time": stop, "seeds": n_seeds, "engine": engine, "quick": quick,
                     "runs": sum(len(s.runs) for s in specs), "wall_time_s": wall,
                     "workers": workers, "scheduler": scheduler}
            study = assemble(collect(runs, results), controllers, setup)
            write_json(study, out / "study.json")
            from .report import write_report

            write_report(study, out)
    return StudyResult(out, study)


def _move(staged: Path, out: Path, specs: Sequence[Any], runs: Sequence[Run]
          ) -> tuple[list[Any], list[Run]]:
    """The checked system and specs moved from ``staged`` into ``out`` (replacing a previous
    study's); the specs and runs point at their new places."""
    for name in (SYSTEM_DIR, SPEC_DIR):
        target = out / name
        if name == SPEC_DIR and target.is_dir():  # the campaigns' outputs stay until rerun
            for toml in (staged / name).glob("*.toml"):
                shutil.copyfile(toml, target / toml.name)
            continue
        if target.is_dir():
            shutil.rmtree(target)
        shutil.copytree(staged / name, target)
    moved = [dataclasses.replace(r, spec=out / r.spec.relative_to(staged)) for r in runs]
    where = {Path(r.spec): m.spec for r, m in zip(runs, moved, strict=True)}
    specs = [dataclasses.replace(s, path=where[Path(s.path)],
                                 inputs=[_moved(p, staged, out) for p in s.inputs])
             for s in specs]
    return specs, moved


def _moved(path: Path, staged: Path, out: Path) -> Path:
    try:
        return out / Path(path).relative_to(staged)
    except ValueError:
        return Path(path)


def count_runs(seeds: int, controllers: Sequence[Controller] = CONTROLLERS) -> int:
    """The study's number of runs with ``seeds`` per seeded scenario, by arithmetic (what
    :func:`~auvcosim.study.design.write_specs` expands to)."""
    per_seed, fixed = _shape(controllers)
    return per_seed * seeds + fixed


def max_seeds(controllers: Sequence[Controller] = CONTROLLERS) -> int:
    """The most seeds within :data:`~auvcosim.campaign.spec.DEFAULT_MAX_RUNS` runs."""
    per_seed, fixed = _shape(controllers)
    return max(0, (DEFAULT_MAX_RUNS - fixed) // max(per_seed, 1))


def _shape(controllers: Sequence[Controller]) -> tuple[int, int]:
    """(runs per seed over the seeded scenarios, runs of the unseeded ones)."""
    from ..scenarios.catalogue import SCENARIOS

    n = len(controllers)
    seeded = sum(1 for sc in SCENARIOS if seed_key(sc))
    return seeded * n, (len(SCENARIOS) - seeded) * n
