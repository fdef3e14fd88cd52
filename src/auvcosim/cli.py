"""Command line: ``auvcosim pack | simulate | variants | verify | reproduce | campaign | study``.

Exit codes: 0 ok, 1 the run failed (results so far are written and marked) or, for ``verify``,
the verification failed (e.g. A_C not Hurwitz; the report is still written), 2 bad input.
Each command imports what it needs only when it runs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import InputError as BadInput

__all__ = ["main", "console_main", "BadInput"]

DEFAULT_SYSTEM = "ssp"
BANK_STUDY = "ssp/campaigns/bank_study.toml"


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


def _writable(path: str | None, flag: str) -> Path | None:
    """Check before a run that ``path`` can be written (its folder is created)."""
    if not path:
        return None
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"{flag} {path}: cannot create its folder ({exc.strerror})") from None
    if p.is_dir():
        raise BadInput(f"{flag} {path}: is a folder")
    existed = p.exists()
    try:
        with p.open("a"):
            pass
    except OSError as exc:
        raise BadInput(f"{flag} {path}: cannot write ({exc.strerror})") from None
    if not existed:
        p.unlink()
    return p


def _output_dir(path: str, flag: str = "--output-dir") -> Path:
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"{flag} {path}: cannot create it ({exc.strerror})") from None
    probe = p / ".auvcosim-write-check"
    try:
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise BadInput(f"{flag} {path}: not writable ({exc.strerror})") from None
    return p


def _parameter_sets(items: list[str]) -> dict[str, str]:
    from .simulation import parse_pairs

    return parse_pairs(items, "--parameter-set", "COMPONENT=FILE.ssv")


def _add_system_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="COMPONENT.NAME=VALUE",
                   help="set a parameter or the start value of an unconnected input")
    p.add_argument("--parameter-set", action="append", default=[], metavar="COMPONENT=FILE.ssv",
                   help="apply an SSV parameter set on top of the SSD's bindings")


def _progress_bar(enabled: bool) -> Callable[[int, int], None] | None:
    if not enabled:
        return None
    from tqdm import tqdm

    bars: list[Any] = []

    def update(k: int, n: int) -> None:
        if not bars:
            bars.append(tqdm(total=n, unit="step", mininterval=0.5, leave=False,
                             file=sys.stderr))
        bar = bars[0]
        if k % 500 == 0 or k == n:
            bar.update(k - bar.n)
        if k == n:
            bar.close()

    return update


def cmd_simulate(args) -> int:
    from .analysis.results import controller_component, summary, write_results, write_summary
    from .errors import RunFailure
    from .simulation import simulate

    if args.output_file and Path(args.output_file).suffix not in (".csv", ".mat"):
        raise BadInput(f"--output-file {args.output_file}: extension must be .csv or .mat")
    _writable(args.output_file, "--output-file")
    _writable(args.summary, "--summary")
    kwargs = dict(engine=args.engine, algorithm=args.algorithm, stop_time=args.stop_time,
                  base_step=args.base_step, steps=_steps(args.step), settings=args.settings,
                  parameter_sets=_parameter_sets(args.parameter_set),
                  progress=_progress_bar(not args.quiet and sys.stderr.isatty()))
    try:
        result = simulate(args.system, variant=args.variant, **kwargs)
        failure = None
    except RunFailure as exc:
        result, failure = exc.result, str(exc)
    if args.output_file:
        write_results(result.data, Path(args.output_file), failure)
    controller = controller_component(result.extra.get("models"))
    summ = summary(result.data, result.wall_time_s, controller=controller) \
        if len(result.data) > 1 else {}
    summ.update(engine=args.engine, algorithm=args.algorithm, steps=result.steps,
                variant=result.extra.get("variant"), complete=failure is None, failure=failure)
    if args.summary:
        write_summary(summ, Path(args.summary))
    if failure:
        print(f"auvcosim simulate: {failure}", file=sys.stderr)
        if args.output_file:
            print(f"auvcosim simulate: results up to the failure written to {args.output_file}",
                  file=sys.stderr)
        return 1
    if not args.quiet:
        bank = f"selected {summ.get('selected')}, {summ.get('n_switches')} switches" \
            if summ.get("selected") is not None else f"{controller}: no bank"
        print(f"{args.engine}/{args.algorithm}: {result.data['time'][-1]:g} s simulated in "
              f"{result.wall_time_s:.2f} s; {bank}, settle(0.1 m) "
              f"{summ.get('settle_time_0_1m')} s")
    return 0


def cmd_variants(args) -> int:
    from .ssp.read import load_system, variants

    for name in variants(args.system):
        spec = load_system(args.system, name)
        try:
            models = ", ".join(f"{n} ({c.model})" for n, c in spec.components.items())
            print(f"{name}: {spec.description}; {models}")
        finally:
            spec.close()
    return 0


def cmd_pack(args) -> int:
    from .ssp.pack import pack

    _writable(args.out, "--out")
    out = pack(Path(args.out), fmu_dir=Path(args.fmu_dir), system=Path(args.system))
    print(f"wrote {out}")
    return 0


def cmd_verify(args) -> int:
    from .analysis.verify import verify

    return verify(args.system, settings=args.settings,
                  parameter_sets=_parameter_sets(args.parameter_set),
                  output_dir=_output_dir(args.output_dir), q_diag=args.q_diag, q_scale=args.q_scale,
                  stop_time=args.stop_time, tail_start=args.tail_start)


def cmd_reproduce(args) -> int:
    from .analysis.reproduce import reproduce

    out = _output_dir(args.output_dir)
    bank_dir, failed = None, 0
    if args.bank_study:
        from .campaign import run

        bank_dir = out / "bank_study"
        result = run(args.bank_study, output_dir=bank_dir, workers=args.workers,
                     progress=sys.stderr.isatty())
        failed = len(result.failed)
        if failed:
            print(f"auvcosim reproduce: {failed} bank-study runs failed (see "
                  f"{bank_dir / 'runs.csv'})", file=sys.stderr)
    code = reproduce(out, system=args.system, paper_cost=args.paper_cost,
                     study=not args.no_study, beyond=not args.no_beyond,
                     bank_study=bank_dir)
    return code or (1 if failed else 0)


def cmd_campaign(args) -> int:
    from .campaign import run

    result = run(args.spec, output_dir=args.output_dir and _output_dir(args.output_dir),
                 workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                 keep_traces=args.keep_traces, progress=not args.quiet and sys.stderr.isatty())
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
    from .study import run_study

    result = run_study(_output_dir(args.output_dir), stop_time=args.stop_time, seeds=args.seeds,
                       quick=args.quick, workers=args.workers, scheduler=args.scheduler,
                       progress=not args.quiet)
    failed = len(result.failed)
    if not args.quiet:
        print(f"study: {len(result.study['runs'])} runs, {failed} failed; wrote "
              f"{result.output_dir / 'index.html'} and {result.output_dir / 'study.json'}")
    if failed:
        print(f"auvcosim study: {failed} runs failed; their messages are in "
              f"{result.output_dir / 'study.json'}", file=sys.stderr)
    return 1 if failed else 0


def _add_cluster_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per core; 1: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster, e.g. tcp://host:8786")


def _add_study_parser(sub) -> None:
    p = sub.add_parser("study", help="controllers x scenarios: index.html and study.json")
    p.add_argument("--output-dir", default="build/study")
    p.add_argument("--stop-time", type=float, default=None,
                   help="simulated time of every run (default 20 s; --quick: 2 s)")
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds per seeded scenario: current, waves, noise (default 10; "
                        "--quick: 2)")
    _add_cluster_options(p)
    p.add_argument("--quick", action="store_true", help="a smoke-size study (2 s, 2 seeds)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_study)


def _add_campaign_parser(sub) -> None:
    p = sub.add_parser("campaign", help="many runs of a TOML spec, on Dask")
    p.add_argument("spec", help="campaign spec (.toml)")
    p.add_argument("--output-dir", default=None,
                   help="where the table, the runs and index.html go "
                        "(default build/campaign/<spec name>)")
    _add_cluster_options(p)
    p.add_argument("--resume", action="store_true", help="run only what DIR is missing")
    p.add_argument("--keep-traces", action="store_true",
                   help="also write each run's result CSV to DIR/runs/<id>/results.csv")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_campaign)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="auvcosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("pack", help="pack the SSP archive with the built FMUs")
    p.add_argument("--out", default="build/AUVUnfalsified.ssp")
    p.add_argument("--fmu-dir", default="build/fmus", help="where build_fmus.py put the FMUs")
    p.add_argument("--system", default=DEFAULT_SYSTEM, help="folder with SystemStructure.ssd")
    p.set_defaults(func=cmd_pack)

    p = sub.add_parser("simulate", help="co-simulate a system")
    p.add_argument("system", help=".ssp archive, .ssd file or the ssp/ folder")
    p.add_argument("--variant", default=None, metavar="NAME",
                   help="one of the system's variants, <NAME>.ssd beside SystemStructure.ssd "
                        "(`auvcosim variants SYSTEM` lists them; default nominal)")
    p.add_argument("--engine", choices=("fmi", "native"), default="fmi")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    p.add_argument("--stop-time", type=float, default=None)
    p.add_argument("--base-step", type=float, default=None,
                   help="base step of the master (default: the SSD's baseStepSize)")
    p.add_argument("--step", action="append", default=[], metavar="COMPONENT=H",
                   help="communication step of one component, a multiple of the base step")
    _add_system_options(p)
    p.add_argument("--output-file", help="results .csv or .mat")
    p.add_argument("--summary", help="summary .json")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("variants", help="list the variants of a system (its SSDs)")
    p.add_argument("system", nargs="?", default=DEFAULT_SYSTEM)
    p.set_defaults(func=cmd_variants)

    p = sub.add_parser("verify", help="stability verification report (python-control)")
    p.add_argument("system", nargs="?", default=DEFAULT_SYSTEM)
    _add_system_options(p)
    p.add_argument("--output-dir", default="build/verify")
    p.add_argument("--q-diag", default=None, metavar="Q[,Q...]",
                   help="diagonal of the Lyapunov weight Q for zeta = [e; e_d]: 1 value (q I), "
                        "2 (q_e,q_ed) or 8; default identity")
    p.add_argument("--q-scale", type=float, default=1.0, help="factor on Q")
    p.add_argument("--stop-time", type=float, default=None)
    p.add_argument("--tail-start", type=float, default=None,
                   help="start of the tail on which ultimate bounds are checked")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("reproduce", help="the paper's tables, figures and claims")
    p.add_argument("--output-dir", default="build/reproduce")
    p.add_argument("--system", default=DEFAULT_SYSTEM)
    p.add_argument("--paper-cost", action="store_true",
                   help="also run with the paper's cost weighting alpha = 1e-8")
    p.add_argument("--no-study", action="store_true",
                   help="skip the study of the supervisor's step (16 runs)")
    p.add_argument("--no-beyond", action="store_true",
                   help="skip the section 'Beyond the paper' (the supervisor's modes and a "
                        "changing plant, about 30 runs)")
    p.add_argument("--bank-study", nargs="?", const=BANK_STUDY, default=None, metavar="SPEC",
                   help="also run the bank-size campaign (default spec "
                        f"{BANK_STUDY}: 60 runs) and add its section")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes for --bank-study (default: one per core)")
    p.set_defaults(func=cmd_reproduce)
    _add_campaign_parser(sub)
    _add_study_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    try:
        return args.func(args)
    except BadInput as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"auvcosim {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that could not be written or read after the checks
        print(f"auvcosim {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"auvcosim {args.command}: interrupted", file=sys.stderr)
        return 1


def console_main() -> None:
    sys.exit(main())
