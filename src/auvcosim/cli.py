"""Command line: ``auvcosim build-fmus | pack | simulate | plot | variants | verify | reproduce |
campaign | study``.

Exit codes: 0 ok, 1 the run failed (results so far are written and marked) or, for ``verify``,
the verification failed (e.g. A_C not Hurwitz; the report is still written), 2 bad input,
130 / 143 interrupted by SIGINT / SIGTERM (results so far written and marked). ``simulate``
runs the co-simulation in a supervised child process (:mod:`auvcosim.cosim.contained`) and
streams its rows to the output file (:mod:`auvcosim.results.writers`); every message is one
line.
A command that takes a SYSTEM uses the packaged one (:func:`auvcosim.packaged.system`) when
none is given, never the current folder.
Each command imports what it needs only when it runs.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import InputError as BadInput
from .errors import one_line as _one_line

__all__ = ["main", "console_main", "BadInput", "build_parser", "run_options"]

#: The top-level help (plain text: no docstring markup).
DESCRIPTION = """\
FMI co-simulation of an AUV with an adaptive unfalsified controller: pack the SSP system,
simulate it (FMUs or the native cores), plot results, verify stability, reproduce the
paper, run campaigns and the controllers x scenarios study.

exit codes: 0 ok, 1 the run or verification failed (results so far are written and
marked), 2 bad input (nothing changed), 130 / 143 interrupted by SIGINT / SIGTERM
(partial outputs kept and marked)."""

EPILOG = """\
examples:
  auvcosim pack --out build/AUVUnfalsified.ssp
  auvcosim simulate build/AUVUnfalsified.ssp --output-file results.csv
  auvcosim plot results.csv 'plant.*' --out results.png
  auvcosim verify --output-dir build/verify

'auvcosim COMMAND --help' describes each command, with examples."""

#: Seconds one FMI call may take before ``simulate`` stops the run (``--step-timeout``).
DEFAULT_STEP_TIMEOUT = 60.0
#: ``campaign --max-runs`` and ``study``: the most runs, counted before any is made (the value
#: of :data:`auvcosim.campaign.spec.DEFAULT_MAX_RUNS`, kept here so ``--help`` imports nothing).
DEFAULT_MAX_RUNS = 100_000
#: ``--workers`` at most this many per core (:data:`auvcosim.campaign.runner.MAX_WORKERS_PER_CORE`).
MAX_WORKERS_PER_CORE = 4


def _system(value: str | None) -> str | Path:
    """SYSTEM as given, else the packaged system."""
    from .packaged import system

    return system() if value is None else value


def _steps(items: list[str]) -> dict[str, float]:
    from .model.parameters import finite_float
    from .simulation import parse_pairs

    steps = {}
    for comp, value in parse_pairs(items, "--step", "COMPONENT=SECONDS").items():
        try:
            steps[comp] = finite_float(value)
        except ValueError as exc:
            raise BadInput(f"--step {comp}={value}: expected COMPONENT=SECONDS ({exc})") \
                from None
    return steps


def _nearest_folder(p: Path) -> Path:
    """The nearest existing ancestor of ``p`` (where its missing folders would be made)."""
    for parent in p.absolute().parents:
        if parent.exists():
            return parent
    return Path(p.absolute().anchor)


def _probe(folder: Path) -> str | None:
    """Why files cannot be written in ``folder`` (None if they can): a real probe file, so it
    also holds for root and read-only file systems."""
    if not folder.is_dir():
        return f"{folder} is not a folder"
    try:
        fd, name = tempfile.mkstemp(prefix=".auvcosim-write-check.", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(name)
    return None


def _writable(path: str | None, flag: str, suffixes: tuple[str, ...] = ()) -> Path | None:
    """Check before a run that ``path`` can be written, without creating anything (its
    folders are made when the file is)."""
    if not path:
        return None
    p = Path(path)
    if suffixes and p.suffix not in suffixes:
        raise BadInput(f"{flag} {path}: extension must be {' or '.join(suffixes)}")
    if p.is_dir():
        raise BadInput(f"{flag} {path}: is a folder")
    folder = p.parent if p.parent.exists() else _nearest_folder(p)
    why = _probe(folder)
    if why is not None:
        raise BadInput(f"{flag} {path}: cannot write ({why})")
    return p


def _output_dir(path: str, flag: str = "--output-dir") -> Path:
    """Check that the report folder can be made and written, without making it (the report
    makes it once its input has been checked)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise BadInput(f"{flag} {path}: is not a folder")
    why = _probe(p if p.is_dir() else _nearest_folder(p))
    if why is not None:
        raise BadInput(f"{flag} {path}: cannot write ({why})")
    return p


def _not_inputs(outputs: dict[str, Path | None], inputs: list[Path]) -> None:
    """Refuse an output that is a file the run reads, or another output."""
    seen: dict[Path, str] = {}
    for flag, out in outputs.items():
        if out is None:
            continue
        key = out.resolve()
        if key in seen:
            raise BadInput(f"{flag} {out}: is also given as {seen[key]}")
        seen[key] = flag
        if not out.exists():
            continue
        for p in inputs:
            if os.path.samefile(out, p):
                raise BadInput(f"{flag} {out}: is an input of this run ({p}); it would be "
                               "overwritten")


def _parameter_sets(items: list[str]) -> dict[str, str]:
    from .simulation import parse_pairs

    return parse_pairs(items, "--parameter-set", "COMPONENT=FILE.ssv")


def _add_system_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="COMPONENT.NAME=VALUE",
                   help="set a parameter or the start value of an unconnected input")
    p.add_argument("--parameter-set", action="append", default=[], metavar="COMPONENT=FILE.ssv",
                   help="apply an SSV parameter set on top of the SSD's bindings")
    _add_archive_options(p)


def _add_archive_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--archive-max-size", type=float, default=None, metavar="BYTES",
                   help="largest total uncompressed size of an .ssp or .fmu archive "
                        "(default 2 GiB)")
    p.add_argument("--archive-max-ratio", type=float, default=None, metavar="R",
                   help="largest expansion of one archive entry over 1 MiB (default 200)")


def _progress_bar(enabled: bool, desc: str = "simulating and writing",
                  unit: str = "row") -> Callable[[int, int], None] | None:
    """``update(k, n)``: k of n done (rows simulated and written); ``update(-1, -1)`` closes."""
    if not enabled:
        return None
    from tqdm import tqdm

    bars: list[Any] = []

    def update(k: int, n: int) -> None:
        if k < 0:
            if bars:
                bars[0].close()
            return
        if not bars:
            bars.append(tqdm(total=n, unit=unit, desc=desc, mininterval=0.5, leave=False,
                             file=sys.stderr))
        bar = bars[0]
        if k - bar.n >= 500 or k == n:
            bar.update(k - bar.n)
        if k == n:
            bar.close()

    return update


def _seconds(value: float | None, flag: str) -> float | None:
    if value is None or value == 0:
        return None
    if not (math.isfinite(value) and value > 0):
        raise BadInput(f"{flag} {value}: must be a number of seconds > 0 (0: no limit)")
    return value


def run_options(args: argparse.Namespace) -> Any:
    """The :class:`~auvcosim.simulation.RunOptions` of ``simulate``'s arguments, one field per
    option (the CLI's runs are always contained)."""
    from .simulation import MeOptions, RunOptions

    return RunOptions(
        engine=args.engine, algorithm=args.algorithm, stop_time=args.stop_time,
        base_step=args.base_step, steps=_steps(args.step), settings=args.settings,
        parameter_sets=_parameter_sets(args.parameter_set), variant=args.variant,
        interfaces=args.interface, me=MeOptions(args.me_solver, args.me_rtol, args.me_h_int),
        contained=True, timeout=_seconds(args.timeout, "--timeout"),
        step_timeout=_seconds(args.step_timeout, "--step-timeout"),
        output_interval=args.output_interval, output_variables=tuple(args.output_variables),
        runner=args.runner)


def cmd_simulate(args) -> int:
    from .cosim.contained import scratch
    from .simulation import input_files, prepare

    out = _writable(args.output_file, "--output-file", (".csv", ".mat"))
    summary_path = _writable(args.summary, "--summary", (".json",))
    options = run_options(args)
    args.on_interrupt = f"{out} is marked incomplete" if out else ""
    with scratch():
        prepared = prepare(_system(args.system), options)
        _not_inputs({"--output-file": out, "--summary": summary_path}, input_files(prepared))
        _fits_on_disk(out, prepared)
        return _run_and_write(args, prepared, out, summary_path)


#: Bytes per value in a result file, roughly (a CSV ``repr``; a ``.mat`` and its spill file).
_BYTES_PER_VALUE = {".csv": 20, ".mat": 16}


def _fits_on_disk(out: Path | None, prepared) -> None:
    """Refuse a run whose result file would not fit on the disk (a huge ``--stop-time``)."""
    import shutil

    from .model.variables import INTERFACES
    from .simulation import output_every

    if out is None:
        return
    models = [c.model for c in prepared.spec.components.values()]
    columns = 1 + sum(len(INTERFACES[m].output_names) if m in INTERFACES else 1 for m in models)
    rows = (prepared.stop - prepared.start) / prepared.base_step / output_every(prepared) + 1
    need = rows * columns * _BYTES_PER_VALUE[out.suffix]
    free = shutil.disk_usage(out.parent if out.parent.exists() else _nearest_folder(out)).free
    if need > free:
        raise BadInput(f"--stop-time {prepared.stop:g}: about {need / 1e9:.3g} GB of results "
                       f"({rows:.3g} rows x {columns} columns), more than the "
                       f"{free / 1e9:.3g} GB free for {out}")


def _run_and_write(args, prepared, out: Path | None, summary_path: Path | None) -> int:
    """The contained run, its rows streamed to ``out`` (the rows and columns that
    ``--output-interval`` and ``--output-variables`` select; Integer and Boolean outputs as
    integers) and the summary (from every row); the exit code."""
    from .cosim.contained import signals_recorded
    from .cosim.sink import Tee
    from .errors import OutputWriteError, RunFailure, RunInterrupted
    from .results.summary import Summary, write_summary
    from .results.writers import partial_pattern, writer_for
    from .simulation import column_types, output_selection, run_prepared

    acc = Summary(prepared.spec.roles())
    writer = writer_for(out, column_types(prepared)) if out else None
    consumer = Tee(acc, output_selection(prepared, writer)) if writer else acc
    bar = _progress_bar(not args.quiet and sys.stderr.isatty())
    failure, code, result = None, 0, None
    try:
        result = run_prepared(prepared, consumer=consumer, progress=bar,
                              cleanup=[partial_pattern(out)] if out else [])
    except RunInterrupted as exc:
        result, failure, code = exc.result, str(exc), 128 + exc.signal
    except RunFailure as exc:
        result, failure, code = exc.result, str(exc), 1
    except OutputWriteError as exc:  # writing the results failed (a full disk)
        failure, code = str(exc), 1
    except BaseException:
        if writer is not None:
            writer.discard()
        raise
    finally:
        if bar is not None:
            bar(-1, -1)
    with signals_recorded() as late:  # the files are finished whatever arrives now
        written = _finish_output(writer, failure, bar is not None)
        summ = acc.result(result.wall_time_s if result is not None else None)
        summ.update(engine=args.engine, algorithm=args.algorithm, steps=prepared.steps,
                    runner=(result.extra.get("runner") if result is not None else None),
                    interfaces=dict(prepared.interfaces),
                    variant=prepared.spec.variant, roles=prepared.spec.roles(),
                    complete=failure is None, failure=failure)
        if summary_path is not None:
            write_summary(summ, summary_path)
    if late and not failure:
        import signal

        print(f"auvcosim simulate: interrupted by {signal.Signals(late[0]).name} after the run; "
              "its files are complete", file=sys.stderr)
        return 128 + late[0]
    if failure:
        where = f"; the results up to there are in {out}" if written else (
            f"; {out} was not changed" if out is not None else "")
        print(f"auvcosim simulate: {_one_line(failure)}{where}", file=sys.stderr)
        return code
    if not args.quiet:
        wall = result.wall_time_s if result is not None else 0.0
        controller = prepared.spec.roles().get("controller")
        bank = f"selected {summ.get('selected')}, {summ.get('n_switches')} switches" \
            if summ.get("selected") is not None else f"{controller or 'no controller'}: no bank"
        print(f"{args.engine}/{args.algorithm}: {summ.get('final_time', 0):g} s simulated in "
              f"{wall:.2f} s; {bank}, settle(0.1 m) {summ.get('settle_time_0_1m')} s")
        files = [str(p) for p in (out, summary_path) if p is not None]
        print(f"wrote {' and '.join(files)}" if files else
              "wrote no file (--output-file and --summary write the results)")
    return 0


def cmd_variants(args) -> int:
    from .ssp.read import load_system, variants

    system = _system(args.system)
    lines = []  # every variant read (safely, within the limits) before any line is printed
    for name in variants(system):
        spec = load_system(system, name)
        try:
            models = ", ".join(f"{n} ({c.model})" for n, c in spec.components.items())
            lines.append(_one_line(f"{name}: {spec.description}; {models}"))
        finally:
            spec.close()
    print("\n".join(lines))
    return 0


def _finish_output(writer, failure: str | None, show: bool) -> bool:
    """Rename the written file into place (marked if the run failed); after a write error,
    keep what fits. True if the target now holds this run's rows."""
    if writer is None or not writer.started:
        return False
    marker = failure if failure else None
    try:
        if show and marker is None and hasattr(writer, "blocks"):
            bar = _progress_bar(True, "writing .mat", "column")
            return bool(writer.finish(None, progress=bar))
        return bool(writer.finish(marker))  # False: no row, the target left as it was
    except OSError as exc:
        return writer.salvage(f"{failure or 'cannot write'}; then {exc.strerror or exc}")


def cmd_pack(args) -> int:
    from .simulation import parse_pairs
    from .ssp.pack import pack

    _writable(args.out, "--out")
    fmus = parse_pairs(args.fmu, "--fmu", "COMPONENT=FILE.fmu")
    out = pack(Path(args.out), fmu_dir=Path(args.fmu_dir), system=Path(_system(args.system)),
               fmus=fmus)
    print(f"wrote {out}")
    return 0


def verify_options(args: argparse.Namespace) -> Any:
    """The :class:`~auvcosim.analysis.verify.VerifyOptions` of ``verify``'s arguments, one field
    per option."""
    from .analysis.verify import VerifyOptions

    return VerifyOptions(
        settings=args.settings, parameter_sets=_parameter_sets(args.parameter_set),
        q_diag=args.q_diag, q_scale=args.q_scale, stop_time=args.stop_time,
        tail_start=args.tail_start, te_bound=args.te_bound, current_bound=args.current_bound)


def cmd_verify(args) -> int:
    from .analysis.verify import verify

    out = _output_dir(args.output_dir)
    args.on_interrupt = f"no report written ({out} is as it was)"
    return verify(_system(args.system), verify_options(args), output_dir=out)


def cmd_reproduce(args) -> int:
    from .analysis.reproduce import reproduce

    out = _output_dir(args.output_dir)
    args.on_interrupt = f"{out / 'index.html'} is marked partial"
    bank_dir, failed = None, 0
    if args.bank_study is not None:
        from .campaign import CampaignOptions, run
        from .packaged import bank_study_spec

        bank_dir = out / "bank_study"
        args.on_interrupt = (f"the bank-study runs done so far are in "
                             f"{bank_dir / 'runs.csv'}")
        result = run(args.bank_study or bank_study_spec(),
                     CampaignOptions(workers=args.workers, progress=True), output_dir=bank_dir)
        args.on_interrupt = f"{out / 'index.html'} is marked partial"
        failed = len(result.failed)
        if failed:
            print(f"auvcosim reproduce: {failed} bank-study runs failed (see "
                  f"{bank_dir / 'runs.csv'})", file=sys.stderr)
    code = reproduce(out, system=_system(args.system), paper_cost=args.paper_cost,
                     study=not args.no_study, beyond=not args.no_beyond,
                     bank_study=bank_dir)
    return code or (1 if failed else 0)


def campaign_options(args: argparse.Namespace) -> Any:
    """The :class:`~auvcosim.campaign.runner.CampaignOptions` of ``campaign``'s arguments."""
    from .campaign import CampaignOptions

    return CampaignOptions(workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                           keep_traces=args.keep_traces, progress=not args.quiet,
                           timeout=_seconds(args.timeout, "--timeout"),
                           step_timeout=_seconds(args.step_timeout, "--step-timeout"),
                           max_runs=args.max_runs)


def cmd_build_fmus(args) -> int:
    from .export import build

    for path in build(args.kind, args.out and Path(args.out), args.platform,
                      args.source_dir and Path(args.source_dir)).values():
        if not args.quiet:
            print(path)
    return 0


def cmd_campaign(args) -> int:
    from .campaign import run
    from .campaign.runner import DEFAULT_OUTPUT, check_cluster, check_max_runs
    from .campaign.spec import load_spec

    options = campaign_options(args)
    check_cluster(options.workers, options.scheduler)  # by arithmetic, before the spec
    check_max_runs(options.max_runs)
    spec = load_spec(args.spec, options.max_runs)
    out = _output_dir(args.output_dir) if args.output_dir else DEFAULT_OUTPUT / spec.path.stem
    args.on_interrupt = (f"the runs done so far are in {out / 'runs.csv'} and "
                         f"{out / 'index.html'} (--resume runs the rest)")
    result = run(spec, options, output_dir=out)
    failed = len(result.failed)
    if not args.quiet:
        print(f"campaign {result.spec.title}: {len(result.rows)} of {len(result.spec.runs)} runs "
              f"({result.executed} run now, {result.skipped} already done), {failed} failed; "
              f"wrote {result.output_dir / 'index.html'}")
    if failed:
        print(f"auvcosim campaign: {failed} runs failed; their messages are in "
              f"{result.output_dir / 'runs.csv'}", file=sys.stderr)
    return 1 if failed or not result.complete else 0


def cmd_study(args) -> int:
    from .campaign import CampaignOptions
    from .study import run_study

    out = _output_dir(args.output_dir)
    args.on_interrupt = (f"{out / 'study.json'} holds the runs done so far and "
                         f"{out / 'index.html'} is marked partial")
    result = run_study(out, stop_time=args.stop_time, seeds=args.seeds, quick=args.quick,
                       options=CampaignOptions(workers=args.workers, scheduler=args.scheduler,
                                               progress=not args.quiet))
    failed = len(result.failed)
    if not args.quiet:
        print(f"study: {len(result.study['runs'])} runs, {failed} failed; wrote "
              f"{result.output_dir / 'index.html'} and {result.output_dir / 'study.json'}")
    if failed:
        print(f"auvcosim study: {failed} runs failed; their messages are in "
              f"{result.output_dir / 'study.json'}", file=sys.stderr)
    return 1 if failed else 0


def cmd_plot(args) -> int:
    from .results.plot import plot_result

    out = _writable(args.out, "--out", (".png", ".pdf", ".svg")) if args.out else None
    path = plot_result(Path(args.result), args.variables, out)
    if not args.quiet:
        print(f"wrote {path}")
    return 0


def _add_cluster_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per core; 1: in this process; "
                        f"at most {MAX_WORKERS_PER_CORE} per core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster, e.g. tcp://host:8786")


def _add_quiet(p: argparse.ArgumentParser, what: str = "progress and the summary line") -> None:
    p.add_argument("--quiet", action="store_true", help=f"print no {what} (errors still go "
                                                        "to stderr)")


def _command(sub, name: str, summary: str, description: str, examples: list[str]
             ) -> argparse.ArgumentParser:
    """A subcommand with its one-line ``summary`` (the top-level list), a ``description`` and
    ``examples`` (its ``--help``)."""
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    return sub.add_parser(name, help=summary, description=description, epilog=epilog,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _add_build_fmus_parser(sub) -> None:
    from .export.c import PLATFORMS

    p = _command(sub, "build-fmus", "build the FMUs from the packaged sources", """\
Build the FMUs of the plant, the supervisor, the trajectory and the scenario models from
the sources shipped with the package: the pythonfmu kind (needs Python and numpy in the
host) and/or the C kind (any FMI host; Co-Simulation, and Model Exchange for the plant and
the trajectory; needs the 'c' extra). Prints the path of each FMU it wrote.""", [
        "auvcosim build-fmus",
        "auvcosim build-fmus --kind c --platform linux64 --out build/fmus-c",
        "auvcosim build-fmus --kind c --platform aarch64-linux win64"])
    p.add_argument("--kind", choices=("python", "c", "all"), default="all",
                   help="python: the pythonfmu FMUs into DIR (default build/fmus); c: the C "
                        "FMUs into DIR (default build/fmus-c); all (default): the pythonfmu "
                        "FMUs into DIR and the C FMUs into DIR-c")
    p.add_argument("--platform", nargs="+", choices=tuple(PLATFORMS), default=None,
                   metavar="PLATFORM",
                   help=f"binaries of the C FMUs, of {', '.join(PLATFORMS)} (default "
                        "linux64 win64 darwin64; aarch64-linux is outside FMI 2.0's list)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default build/fmus, or build/fmus-c for --kind c)")
    p.add_argument("--source-dir", default=None, metavar="DIR",
                   help="FMU sources: <Model>.py and c/ (default: the packaged fmu_src/)")
    _add_quiet(p, "progress and the paths of the FMUs written")
    p.set_defaults(func=cmd_build_fmus)


def _add_study_parser(sub) -> None:
    p = _command(sub, "study", "controllers x scenarios: index.html and study.json", """\
Run every controller (the paper's supervisor, its modes, fixed-gain baselines) in every
scenario (nominal, current, waves, sensor noise, a changing plant), seeded scenarios with
several seeds, as campaigns on Dask; write study.json and the report index.html.
Progress: one line (or a bar on a terminal) per run. Interrupted, study.json holds the
runs done and index.html says the study is partial.""", [
        "auvcosim study --quick --output-dir build/study-quick",
        "auvcosim study --seeds 5 --workers 2",
        "auvcosim study --scheduler tcp://host:8786"])
    p.add_argument("--output-dir", default="build/study",
                   help="where study.json, index.html and the campaigns go (default %(default)s)")
    p.add_argument("--stop-time", type=float, default=None,
                   help="simulated time of every run (default 20 s; --quick: 2 s)")
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds per seeded scenario: current, waves, noise (default 10; "
                        "--quick: 2)")
    _add_cluster_options(p)
    p.add_argument("--quick", action="store_true", help="a smoke-size study (2 s, 2 seeds)")
    _add_quiet(p)
    p.set_defaults(func=cmd_study)


def _add_campaign_parser(sub) -> None:
    p = _command(sub, "campaign", "many runs of a TOML spec, on Dask", """\
Run every run of a campaign spec (a system, fixed settings, a grid or random samples of
factors) on a Dask LocalCluster, an existing scheduler, or in this process (--workers 1).
Each run is contained: a crashing or hanging FMU fails its run, not the campaign. Writes
runs.csv, runs.parquet, each run's summary and index.html. Progress: one line (or a bar on
a terminal) per run. Interrupted, the table holds the runs done (--resume runs the rest).""", [
        "auvcosim campaign ssp/campaigns/bank_study.toml --output-dir build/bank_study",
        "auvcosim campaign spec.toml --workers 1 --keep-traces",
        "auvcosim campaign spec.toml --scheduler tcp://host:8786 --resume"])
    p.add_argument("spec", help="campaign spec (.toml)")
    p.add_argument("--output-dir", default=None,
                   help="where the table, the runs and index.html go "
                        "(default build/campaign/<spec name>)")
    _add_cluster_options(p)
    p.add_argument("--resume", action="store_true",
                   help="keep what the output folder holds and run only what it is missing")
    p.add_argument("--max-runs", type=int, default=DEFAULT_MAX_RUNS, metavar="N",
                   help="refuse a spec of more runs, before any is made "
                        f"(default {DEFAULT_MAX_RUNS})")
    p.add_argument("--keep-traces", action="store_true",
                   help="also write each run's result CSV to DIR/runs/<id>/results.csv")
    _add_watchdog_options(p, "of each run")
    _add_archive_options(p)
    _add_quiet(p)
    p.set_defaults(func=cmd_campaign)


def _add_watchdog_options(p: argparse.ArgumentParser, what: str = "") -> None:
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help=f"wall-clock limit of the whole run{' ' + what if what else ''} "
                        "(default: none)")
    p.add_argument("--step-timeout", type=float, default=DEFAULT_STEP_TIMEOUT,
                   metavar="SECONDS",
                   help="wall-clock limit of one FMI call (or one point of a native run); "
                        f"0: none (default {DEFAULT_STEP_TIMEOUT:g})")


def _add_interface_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", action="append", default=[], metavar="COMPONENT=cs|me",
                   help="run a component's FMU as Co-Simulation (cs, the default when it "
                        "offers both) or Model Exchange (me: integrated by our master inside "
                        "each step)")
    p.add_argument("--me-solver", choices=("rk4", "cvode"), default="rk4",
                   help="integrator of the Model Exchange components: fixed-step RK4 or "
                        "fmpy's CVode (default rk4)")
    p.add_argument("--me-rtol", type=float, default=None, metavar="RTOL",
                   help="CVode's relative tolerance (default 1e-6)")
    p.add_argument("--me-h-int", type=float, default=None, metavar="SECONDS",
                   help="RK4 step of the Model Exchange components (default: the FMU's own "
                        "h_int parameter if it has one, else the communication step)")


def _add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--output-file", metavar="FILE",
                   help="results .csv (time, then component.variable; Integer and Boolean "
                        "outputs as integers) or .mat (one N x 1 column per variable)")
    p.add_argument("--output-interval", type=float, default=None, metavar="SECONDS",
                   help="write a row every SECONDS (a multiple of the base step; default: "
                        "every step)")
    p.add_argument("--output-variables", nargs="+", default=[], metavar="PATTERN",
                   help="write only the variables matching these shell patterns on "
                        "component.variable, e.g. 'plant.*' supervisor.selected (time is "
                        "always written; the summary uses every variable)")
    p.add_argument("--summary", metavar="FILE.json",
                   help="summary .json: selected candidate, estimates, settle times, "
                        "steady errors, peak forces")


def _add_simulate_parser(sub) -> None:
    p = _command(sub, "simulate", "co-simulate a system", """\
Co-simulate a system (an .ssp archive, an .ssd file or the ssp/ folder) with its FMUs
(--engine fmi) or the numpy cores they wrap (--engine native, bit for bit the same as
Gauss-Seidel FMI). The run is contained in a child process: a crashing or hanging FMU
ends it with a one-line message naming the component and the time, and the rows so far
are written to the output file, marked incomplete.""", [
        "auvcosim simulate build/AUVUnfalsified.ssp --output-file results.csv",
        "auvcosim simulate ssp --engine native --stop-time 5 --set plant.TEx=50",
        "auvcosim simulate build/AUVUnfalsified.ssp --variant waves --summary s.json",
        "auvcosim simulate build/AUVUnfalsified-c.ssp --interface plant=me",
        "auvcosim simulate ssp --engine native --output-file r.mat --output-interval 0.01 "
        "--output-variables 'plant.*' supervisor.selected"])
    p.add_argument("system", nargs="?", default=None,
                   help=".ssp archive, .ssd file or the ssp/ folder (default: the packaged "
                        "system, run natively or from FMUs in build/fmus)")
    p.add_argument("--variant", default=None, metavar="NAME",
                   help="one of the system's variants, <NAME>.ssd beside SystemStructure.ssd "
                        "('auvcosim variants SYSTEM' lists them; default nominal)")
    p.add_argument("--engine", choices=("fmi", "native"), default="fmi",
                   help="fmi: run the FMUs; native: the numpy cores in process "
                        "(default %(default)s)")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="master algorithm (default %(default)s)")
    p.add_argument("--stop-time", type=float, default=None, metavar="SECONDS",
                   help="stop time (default: the SSD's)")
    p.add_argument("--base-step", type=float, default=None, metavar="SECONDS",
                   help="base step of the master (default: the SSD's baseStepSize)")
    p.add_argument("--step", action="append", default=[], metavar="COMPONENT=H",
                   help="communication step of one component, a multiple of the base step")
    p.add_argument("--runner", choices=("python", "c", "auto"), default="auto",
                   help="who steps the points: the Python loop (the reference), the compiled "
                        "plan runner (the same rows, bit for bit), or auto: C when every unit "
                        "can run in it (default)")
    _add_interface_options(p)
    _add_system_options(p)
    _add_output_options(p)
    _add_watchdog_options(p)
    _add_quiet(p, "progress, summary line or names of the files written")
    p.add_argument("--verbose", action="store_true",
                   help="print the FMUs' log messages and the Model Exchange solver's on "
                        "stderr as they arrive (one line each, named by component)")
    p.set_defaults(func=cmd_simulate)


def _add_plot_parser(sub) -> None:
    p = _command(sub, "plot", "plot variables of a result file", """\
Plot variables of a result file (.csv or .mat, as simulate writes them) against time, one
panel per variable, into a PNG (or .pdf, .svg). VARIABLE is a name or a shell pattern on
component.variable; without one, the positions (*.x *.y *.z *.psi) are plotted.""", [
        "auvcosim plot results.csv",
        "auvcosim plot results.csv plant.x trajectory.x_des --out x.png",
        "auvcosim plot results.mat 'supervisor.T*' --out forces.png"])
    p.add_argument("result", help="result file (.csv or .mat)")
    p.add_argument("variables", nargs="*", metavar="VARIABLE",
                   help="variables or shell patterns (default: the positions)")
    p.add_argument("--out", default=None, metavar="FILE.png",
                   help="the figure (default: RESULT with the extension .png)")
    _add_quiet(p, "name of the file written")
    p.set_defaults(func=cmd_plot)


def _add_verify_parser(sub) -> None:
    p = _command(sub, "verify", "stability verification report (python-control)", """\
Check the error dynamics A_C (Hurwitz), solve the Lyapunov equation, compute the ultimate
bounds and check them against a simulation of the system; write verification.json and
index.html. Exit 1 when the verification fails (the report says why).""", [
        "auvcosim verify",
        "auvcosim verify build/AUVUnfalsified.ssp --output-dir build/verify",
        "auvcosim verify --set supervisor.Lambda1=10 --q-diag 1,2"])
    p.add_argument("system", nargs="?", default=None,
                   help=".ssp archive, .ssd file or the ssp/ folder (default: the packaged "
                        "system)")
    _add_system_options(p)
    p.add_argument("--output-dir", default="build/verify",
                   help="where verification.json and index.html go (default %(default)s)")
    p.add_argument("--q-diag", default=None, metavar="Q[,Q...]",
                   help="diagonal of the Lyapunov weight Q for zeta = [e; e_d]: 1 value (q I), "
                        "2 (q_e,q_ed) or 8; default identity")
    p.add_argument("--q-scale", type=float, default=1.0, help="factor on Q (default 1)")
    p.add_argument("--stop-time", type=float, default=None, metavar="SECONDS",
                   help="stop time of the simulation checked (default: the SSD's)")
    p.add_argument("--tail-start", type=float, default=None, metavar="SECONDS",
                   help="start of the tail on which ultimate bounds are checked")
    p.add_argument("--te-bound", default=None, metavar="B[,B,B,B]",
                   help="bound on the disturbance |T_E - T_E0| per DOF (N, N m) for the certified "
                        "bound; default: from the Environment's parameters (waves), else 0")
    p.add_argument("--current-bound", default=None, metavar="C[,C,C]",
                   help="bound on the current's deviation from its mean (m/s) for the certified "
                        "bound; default: 4 standard deviations of the Environment's current")
    p.set_defaults(func=cmd_verify)


def _add_reproduce_parser(sub) -> None:
    p = _command(sub, "reproduce", "the paper's tables, figures and claims", """\
Run the paper's experiment (20 candidates, 20 s, the working cost), optionally with the
paper's own cost weighting, the study of the supervisor's step and the section "Beyond
the paper"; write index.html with the tables, figures and claims against measurements.
Progress: one line (or a bar on a terminal) per section. Interrupted, index.html lists
the sections done and says it is partial.""", [
        "auvcosim reproduce --output-dir build/reproduce",
        "auvcosim reproduce --paper-cost --no-beyond",
        "auvcosim reproduce --bank-study --workers 2"])
    p.add_argument("--output-dir", default="build/reproduce",
                   help="where index.html, the figures and the numbers go "
                        "(default %(default)s)")
    p.add_argument("--system", default=None, help="the system (default: the packaged one)")
    p.add_argument("--paper-cost", action="store_true",
                   help="also run with the paper's cost weighting alpha = 1e-8")
    p.add_argument("--no-study", action="store_true",
                   help="skip the study of the supervisor's step (16 runs)")
    p.add_argument("--no-beyond", action="store_true",
                   help="skip the section 'Beyond the paper' (the supervisor's modes and a "
                        "changing plant, about 30 runs)")
    p.add_argument("--bank-study", nargs="?", const="", default=None, metavar="SPEC",
                   help="also run the bank-size campaign (default: the packaged spec "
                        "ssp/campaigns/bank_study.toml, 60 runs) and add its section")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes for --bank-study (default: one per core)")
    _add_quiet(p, "progress")
    p.set_defaults(func=cmd_reproduce)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="auvcosim", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"auvcosim {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    _add_build_fmus_parser(sub)
    p = _command(sub, "pack", "pack the SSP archive with the built FMUs", """\
Pack the system (SystemStructure.ssd, its variants, parameter sets and resources) with the
built FMUs into one .ssp archive that the master and third-party tools load.""", [
        "auvcosim pack --out build/AUVUnfalsified.ssp",
        "auvcosim pack --fmu-dir build/fmus-c --out build/AUVUnfalsified-c.ssp",
        "auvcosim pack --fmu plant=build/fmus-c/AuvPlant.fmu --out build/mixed.ssp"])
    p.add_argument("--out", default="build/AUVUnfalsified.ssp",
                   help="the archive to write (default %(default)s)")
    p.add_argument("--fmu-dir", default="build/fmus",
                   help="where build-fmus put the FMUs (build/fmus-c: the C FMUs; "
                        "default %(default)s)")
    p.add_argument("--fmu", action="append", default=[], metavar="COMPONENT=FILE.fmu",
                   help="this FMU for a component instead of --fmu-dir's, e.g. "
                        "plant=build/fmus-c/AuvPlant.fmu (a mixed loop)")
    p.add_argument("--system", default=None,
                   help="folder with SystemStructure.ssd (default: the packaged system)")
    p.set_defaults(func=cmd_pack)

    _add_simulate_parser(sub)
    _add_plot_parser(sub)

    p = _command(sub, "variants", "list the variants of a system (its SSDs)", """\
List the variants of a system (the SSDs beside SystemStructure.ssd): name, description and
the components with their models.""", ["auvcosim variants",
                                        "auvcosim variants build/AUVUnfalsified.ssp"])
    p.add_argument("system", nargs="?", default=None,
                   help=".ssp archive, .ssd file or the ssp/ folder (default: the packaged "
                        "system)")
    _add_archive_options(p)
    p.set_defaults(func=cmd_variants)

    _add_verify_parser(sub)
    _add_reproduce_parser(sub)
    _add_campaign_parser(sub)
    _add_study_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit code (see the module docstring). SIGINT and SIGTERM end any
    command with one line on stderr, its partial outputs kept (what they are is the command's
    ``args.on_interrupt``), and no process of it left behind (:mod:`auvcosim.interrupt`)."""
    from . import interrupt, progress
    from .errors import RunInterrupted

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    from .cosim import fmilog

    progress.set_quiet(getattr(args, "quiet", False))
    fmilog.set_echo(getattr(args, "verbose", False))
    args.on_interrupt = ""
    with interrupt.handled() as got:
        try:
            try:
                with _limits(args):
                    return int(args.func(args))
            except RunInterrupted as exc:
                signum = got.first or exc.signal
            except KeyboardInterrupt:
                signum = got.first or signal_number("SIGINT")
            finally:
                progress.set_quiet(False)
                fmilog.set_echo(False)
        except BadInput as exc:
            msg = _one_line(str(exc)) if str(exc) else type(exc).__name__
            print(f"auvcosim {args.command}: error: {msg}", file=sys.stderr)
            return 2
        except OSError as exc:  # a file that could not be written or read after the checks
            print(f"auvcosim {args.command}: error: {_one_line(str(exc))}", file=sys.stderr)
            return 1
        interrupt.hold()  # the clean-up below runs to its end
        interrupt.quiet_dask()
        interrupt.stop_descendants()
        name = signal_name(signum)
        note = f"; {args.on_interrupt}" if args.on_interrupt else ""
        print(f"auvcosim {args.command}: interrupted by {name}{note}", file=sys.stderr,
              flush=True)
        return 128 + signum


def signal_number(name: str) -> int:
    import signal

    return int(signal.Signals[name])


def signal_name(signum: int) -> str:
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _limits(args):
    """The archive limits of ``--archive-max-size`` and ``--archive-max-ratio``."""
    from .files import archive_limits

    size, ratio = getattr(args, "archive_max_size", None), getattr(args, "archive_max_ratio",
                                                                   None)
    for flag, v in (("--archive-max-size", size), ("--archive-max-ratio", ratio)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise BadInput(f"{flag} {v}: must be a number > 0")
    return archive_limits(None if size is None else int(size), ratio)


def console_main() -> None:
    sys.exit(main())
