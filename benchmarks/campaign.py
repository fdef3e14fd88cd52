"""Benchmark of campaigns: N runs of the paper scenario as a plain loop, on 1 worker, on 2.

    python benchmarks/campaign.py [--runs 40] [--stop-time 10] [--engine fmi|native]
                                  [--json out.json] [--quick]

Side by side in one process and one invocation (the machine's load affects all alike):

* ``loop``: ``simulate`` + ``summary`` for each seed, one after the other, in this process (what
  a user would write by hand);
* ``campaign_1``: ``auvcosim.campaign.run(spec, CampaignOptions(workers=1))``: the same runs
  in this process,
  through the campaign (spec checks, payload, journal, tables, report included), each run
  contained (a forked child, as every campaign run is);
* ``campaign_1_uncontained``: the same with the runs in this process itself
  (``auvcosim.campaign.execute.CONTAINED = False``), to measure what containment costs;
* ``campaign_2``: on a ``LocalCluster`` of 2 single-threaded worker processes, timed once with
  the cluster already up (``client=``) and once including its start-up (``workers=2``).

Figures: each wall time, the speed-up over the loop, and the per-task overhead, that is the
extra time per run over the loop's mean run: ``(T_1 - T_loop) / N`` for one worker and
``(2 T_2 - T_loop) / N`` for two (the share of a worker's time that is not the run), as a
percentage of the mean run; and the cost of containment per run,
``(T_1 - T_1,uncontained) / N`` as a percentage of the mean run. Targets: 2 workers at least
1.8x the loop; overhead below 5 %; containment below 5 %.
The spec is one factor, ``supervisor.seed`` = 1..N, so every run is different.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "src") not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO / "src"))

from auvcosim.campaign import CampaignOptions, execute, load_spec, run  # noqa: E402
from auvcosim.campaign.report import write_report  # noqa: E402
from auvcosim.export import build_fmus  # noqa: E402
from auvcosim.results.summary import summary  # noqa: E402
from auvcosim.simulation import RunOptions, simulate  # noqa: E402
from auvcosim.ssp.pack import pack  # noqa: E402


def _spec(folder: Path, ssp: Path, n: int, stop: float, engine: str) -> Path:
    path = folder / "bench.toml"
    seeds = ", ".join(str(s) for s in range(1, n + 1))
    path.write_text(f'system = "{ssp}"\nengine = "{engine}"\nstop_time = {stop}\n'
                    f'[grid]\n"supervisor.seed" = [{seeds}]\n')
    return path


def _loop(ssp: Path, n: int, stop: float, engine: str) -> float:
    t0 = time.perf_counter()
    for seed in range(1, n + 1):
        res = simulate(ssp, RunOptions(engine=engine, stop_time=stop,
                                       settings=[f"supervisor.seed={seed}"]))
        summary(res.data, res.wall_time_s)
    return time.perf_counter() - t0


def _campaign(spec: Path, out: Path, client: object = None,
              **options) -> tuple[float, list, object]:
    """Wall time of a campaign without its report (timed apart: a fixed cost per campaign,
    not per task); ``options`` are :class:`CampaignOptions` fields."""
    kept = []
    t0 = time.perf_counter()
    result = run(spec, CampaignOptions(**options), client=client, output_dir=out,
                 report=kept.append)
    wall = time.perf_counter() - t0
    if result.failed or not result.complete:
        raise SystemExit(f"campaign in {out}: {len(result.failed)} runs failed")
    return wall, result.rows, result


def _same(a: list, b: list) -> bool:
    """Two tables equal but for their timing columns."""
    def strip(rows: list) -> list:
        return [{k: v for k, v in r.items() if k not in ("wall_time_s", "worker")} for r in rows]
    return strip(a) == strip(b)


def measure(n: int, stop: float, engine: str, scratch: Path) -> dict:
    from distributed import Client, LocalCluster

    fmus = scratch / "fmus"
    build_fmus(fmus, REPO / "fmu_src")
    ssp = pack(scratch / "AUVUnfalsified.ssp", fmu_dir=fmus, system=REPO / "ssp")
    spec = _spec(scratch, ssp, n, stop, engine)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    load_spec(spec)
    spec_s = time.perf_counter() - t0
    print(f"{n} runs of {stop:g} s ({engine}): loop ...", file=sys.stderr, flush=True)
    loop = _loop(ssp, n, stop, engine)
    print("campaign on 1 worker (in process) ...", file=sys.stderr, flush=True)
    one, rows1, result1 = _campaign(spec, scratch / "c1", workers=1)
    print("campaign on 1 worker, runs not contained ...", file=sys.stderr, flush=True)
    execute.CONTAINED = False
    try:
        one_unc, rows1u, _ = _campaign(spec, scratch / "c1u", workers=1)
    finally:
        execute.CONTAINED = True
    t0 = time.perf_counter()
    write_report(result1)
    report_s = time.perf_counter() - t0
    print("campaign on 2 workers ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        client.wait_for_workers(2)
        startup = time.perf_counter() - t0
        two, rows2, _ = _campaign(spec, scratch / "c2", client=client)
    two_cold, _, _ = _campaign(spec, scratch / "c3", workers=2)
    run_mean = loop / n
    in_task = sum(r["wall_time_s"] for r in rows2) / n
    in_task_1 = sum(r["wall_time_s"] for r in rows1) / n
    return {
        "meta": {"runs": n, "stop_time": stop, "engine": engine, "cpus": os.cpu_count(),
                 "spec_check_s": spec_s, "report_s": report_s,
                 "loadavg_1min_start": load0, "loadavg_1min_end": os.getloadavg()[0]},
        "loop_s": loop, "campaign_1_s": one, "campaign_1_uncontained_s": one_unc,
        "campaign_2_s": two,
        "campaign_2_with_startup_s": two_cold, "cluster_startup_s": startup,
        "mean_run_s": run_mean, "mean_task_on_2_workers_s": in_task,
        "mean_task_on_1_worker_s": in_task_1,
        # what the campaign adds around the runs themselves, per run, against the time a run
        # took there (independent of how much CPU the machine's other load left the workers)
        "dispatch_1_pct": 100 * (one - n * in_task_1) / n / in_task_1,
        "dispatch_2_pct": 100 * (2 * two - n * in_task) / n / in_task,
        "speedup_2": loop / two, "speedup_2_with_startup": loop / two_cold,
        "speedup_1": loop / one,
        "overhead_1_pct": 100 * (one - loop) / n / run_mean,
        "overhead_2_pct": 100 * (2 * two - loop) / n / run_mean,
        "containment_pct": 100 * (one - one_unc) / n / run_mean,
        "tables_equal_contained_or_not": _same(rows1, rows1u),
        "tables_equal": [{k: v for k, v in r.items() if k not in ("wall_time_s", "worker")}
                         for r in rows1] == [{k: v for k, v in r.items()
                                              if k not in ("wall_time_s", "worker")}
                                             for r in rows2],
    }


def print_report(r: dict) -> None:
    m = r["meta"]
    print(f"Campaign benchmark: {m['runs']} runs x {m['stop_time']:g} s, {m['engine']} engine, "
          f"{m['cpus']} cpus")
    rows = [("plain loop (simulate + summary)", r["loop_s"], 1.0),
            ("campaign, 1 worker (in process)", r["campaign_1_s"], r["speedup_1"]),
            ("campaign, 1 worker, runs not contained", r["campaign_1_uncontained_s"],
             r["loop_s"] / r["campaign_1_uncontained_s"]),
            ("campaign, 2 workers (cluster up)", r["campaign_2_s"], r["speedup_2"]),
            ("campaign, 2 workers (with start-up)", r["campaign_2_with_startup_s"],
             r["speedup_2_with_startup"])]
    print(f"  {'':40s} {'wall [s]':>9s} {'x loop':>7s}")
    for name, wall, speed in rows:
        print(f"  {name:40s} {wall:9.2f} {speed:7.2f}")
    print(f"  mean run {r['mean_run_s']:.3f} s (loop); mean task on 2 workers "
          f"{r['mean_task_on_2_workers_s']:.3f} s; cluster start-up {r['cluster_startup_s']:.2f} s;"
          f" spec check {r['meta']['spec_check_s']:.3f} s; report (once per campaign, not in the"
          f" walls above) {r['meta']['report_s']:.2f} s")
    print(f"  per-task overhead against the loop's run: 1 worker {r['overhead_1_pct']:.1f} %, "
          f"2 workers {r['overhead_2_pct']:.1f} %; of it, containment (contained - not, per "
          f"run) {r['containment_pct']:.1f} %")
    print(f"  campaign time around the runs (wall x workers - time in the runs), per run: "
          f"1 worker {r['dispatch_1_pct']:.1f} %, 2 workers {r['dispatch_2_pct']:.1f} % of a run")
    print(f"  load average (1 min) {m['loadavg_1min_start']:.2f} at start, "
          f"{m['loadavg_1min_end']:.2f} at end, on {m['cpus']} cpus")
    print(f"  targets: 2 workers >= 1.8x the loop: {'met' if r['speedup_2'] >= 1.8 else 'missed'}"
          f" ({r['speedup_2']:.2f}x); overhead < 5 %: "
          f"{'met' if max(r['overhead_1_pct'], r['overhead_2_pct']) < 5 else 'missed'}")
    print(f"  tables of 1 and 2 workers equal (timing aside): {r['tables_equal']}; contained "
          f"and not: {r['tables_equal_contained_or_not']}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--stop-time", type=float, default=10.0)
    parser.add_argument("--engine", choices=("fmi", "native"), default="fmi")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument("--quick", action="store_true", help="4 runs of 0.5 s (a smoke run)")
    args = parser.parse_args(argv)
    n, stop = (4, 0.5) if args.quick else (args.runs, args.stop_time)
    with tempfile.TemporaryDirectory(prefix="auvcosim-bench-campaign-") as tmp:
        report = measure(n, stop, args.engine, Path(tmp))
    report["meta"]["quick"] = args.quick
    print_report(report)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
