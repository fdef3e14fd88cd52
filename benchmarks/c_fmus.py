"""The C FMUs against the pythonfmu FMUs, side by side in one run (issue 10).

    python benchmarks/c_fmus.py [--json out.json] [--repeat 5] [--stop-time 20] [--quick]

Builds both kinds from this checkout (``auvcosim.export.build_fmus`` and
``auvcosim.export.c.build_c_fmus``) into a temporary folder, packs each with the committed
``ssp/`` and measures, alternating the two kinds run by run:

* ``scenario``: the paper's scenario (``--stop-time`` s at 1 ms, Gauss-Seidel) in our master
  (the FMI engine) and in libcosim (libcosimpy, every output recorded), for the all-C loop and
  the all-pythonfmu loop: median wall time of the whole call (loading the archive and the FMUs
  included) and of the stepping alone, real-time factors, and the ratio pythonfmu / C;
* ``fmu_step``: one communication step (set inputs + get outputs + doStep, our master's calls)
  of each FMU of each kind, driven by the inputs recorded from the native run, and of the same
  numpy core in process (the master's floor);
* ``profile``: where the all-C loop's time goes in our master (cProfile, the top entries by
  own time), since with C FMUs the master itself dominates.

Nothing is asserted; the targets (all-C >= 60x real time in our master, >= 5x faster than the
pythonfmu loop) are printed with the measured values.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import run as common  # noqa: E402  (benchmarks/run.py: the shared drivers)

from auvcosim.export import MODELS, build_fmus  # noqa: E402
from auvcosim.export.c import build_c_fmus  # noqa: E402
from auvcosim.simulation import RunOptions, simulate, split_settings  # noqa: E402
from auvcosim.ssp import load_system  # noqa: E402
from auvcosim.ssp.pack import pack  # noqa: E402

LOOP = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory")
KINDS = ("c", "python")


def _build(scratch: Path) -> dict[str, Path]:
    """kind -> packed .ssp of the paper's loop (every model: the .ssp holds every variant)."""
    out = {}
    fmus = {"python": build_fmus(scratch / "fmus", common.REPO / "fmu_src", models=MODELS),
            "c": build_c_fmus(scratch / "fmus-c", models=MODELS, platforms=("linux64",))}
    for kind, built in fmus.items():
        folder = Path(next(iter(built.values()))).parent
        out[kind] = pack(scratch / f"loop-{kind}.ssp", folder, common.REPO / "ssp")
    return out


def bench_scenario(ssps: dict[str, Path], stop: float, repeat: int, skip: set) -> dict:
    engines = {"ours": lambda ssp: common._ours(ssp, "fmi", "gauss-seidel", stop)}
    if "libcosim" not in skip:
        engines["libcosim"] = lambda ssp: common._libcosim(ssp, stop, "time-series", None)
    out: dict = {"stop_time": stop}
    for engine, make in engines.items():
        times: dict[str, list[float]] = {k: [] for k in KINDS}
        loops: dict[str, list[float]] = {k: [] for k in KINDS}
        runs = {k: make(ssps[k]) for k in KINDS}
        for _ in range(repeat):
            for kind in KINDS:  # alternated, so load changes hit both kinds alike
                r = runs[kind]()
                times[kind].append(r["wall_s"])
                loops[kind].append(r["loop_s"])
                common._progress(f"{engine} {kind}: {times[kind][-1]:.2f} s "
                                 f"(stepping {loops[kind][-1]:.2f} s)")
        entry = {k: {"wall_s": statistics.median(v), "x_real_time": stop / statistics.median(v),
                     "loop_s": statistics.median(loops[k]),
                     "loop_x_real_time": stop / statistics.median(loops[k]), "runs": v}
                 for k, v in times.items()}
        entry["python_over_c"] = entry["python"]["wall_s"] / entry["c"]["wall_s"]
        out[engine] = entry
    return out


def bench_fmu_step(ssps: dict[str, Path], steps: int) -> dict:
    reference = simulate(ssps["c"], RunOptions(engine="native", stop_time=steps * 1e-3 + 0.01)).data
    out: dict = {"steps": steps}
    for kind in KINDS:
        spec = load_system(ssps[kind])
        settings = split_settings(spec, {})
        for name in spec.components:
            index, values = common._inputs_of(name, spec, reference)
            for engine in ("fmi", "native") if kind == "c" else ("fmi",):
                best = []
                for _ in range(3):
                    units = common._fresh_units(engine, spec, settings, {name})
                    try:
                        best.append(common._drive(units[name], index, values, steps, 1e-3))
                    finally:
                        for u in units.values():
                            u.terminate()
                label = "core" if engine == "native" else kind
                out.setdefault(name, {})[label] = 1e6 * min(best)
                common._progress(f"step {name} {label}: {1e6 * min(best):.2f} us")
    return out


def bench_profile(ssp: Path, stop: float) -> list[dict]:
    prof = cProfile.Profile()
    prof.enable()
    simulate(ssp, RunOptions(engine="fmi", stop_time=stop))
    prof.disable()
    stream = io.StringIO()
    stats = pstats.Stats(prof, stream=stream)
    total = sum(v[2] for v in stats.stats.values())  # type: ignore[attr-defined]
    rows = []
    for (file, line, func), (_, ncalls, tottime, _, _) in sorted(
            stats.stats.items(), key=lambda kv: -kv[1][2])[:12]:  # type: ignore[attr-defined]
        rows.append({"function": f"{Path(file).name}:{line}({func})", "calls": ncalls,
                     "own_s": tottime, "share": tottime / total})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--stop-time", type=float, default=20.0)
    parser.add_argument("--steps", type=int, default=5000, help="steps per FMU-step sample")
    parser.add_argument("--skip", action="append", default=[], choices=["libcosim"])
    parser.add_argument("--quick", action="store_true", help="a smoke size")
    args = parser.parse_args(argv)
    if args.quick:
        args.repeat, args.stop_time, args.steps = 1, 0.5, 200
    report: dict = {"versions": common._versions(), "git": common._git()}
    with tempfile.TemporaryDirectory(prefix="auvcosim_bench_c_") as tmp:
        t = time.perf_counter()
        ssps = _build(Path(tmp))
        report["build_s"] = time.perf_counter() - t
        report["scenario"] = bench_scenario(ssps, args.stop_time, args.repeat, set(args.skip))
        report["fmu_step"] = bench_fmu_step(ssps, args.steps)
        report["profile"] = bench_profile(ssps["c"], args.stop_time)
    ours = report["scenario"]["ours"]
    report["targets"] = [
        {"target": "all-C in our master >= 60x real time (the whole call)",
         "measured": ours["c"]["x_real_time"], "met": ours["c"]["x_real_time"] >= 60},
        {"target": "all-C in our master >= 60x real time (the stepping)",
         "measured": ours["c"]["loop_x_real_time"], "met": ours["c"]["loop_x_real_time"] >= 60},
        {"target": "all-C >= 5x faster than the pythonfmu loop (our master)",
         "measured": ours["python_over_c"], "met": ours["python_over_c"] >= 5},
    ]
    _print(report)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2, default=str))
    return 0


def _print(report: dict) -> None:
    sc = report["scenario"]
    print(f"\npaper scenario, {sc['stop_time']:g} s at 1 ms, Gauss-Seidel (median wall time)")
    print(f"{'engine':10} {'kind':8} {'wall [s]':>9} {'x real time':>12} {'stepping [s]':>13} "
          f"{'x real time':>12}")
    for engine in ("ours", "libcosim"):
        if engine in sc:
            for kind in KINDS:
                e = sc[engine][kind]
                print(f"{engine:10} {kind:8} {e['wall_s']:9.3f} {e['x_real_time']:12.1f} "
                      f"{e['loop_s']:13.3f} {e['loop_x_real_time']:12.1f}")
            print(f"{'':10} pythonfmu / C = {sc[engine]['python_over_c']:.2f}")
    print("\nper communication step [us] (set + get + doStep)")
    for name, e in report["fmu_step"].items():
        if isinstance(e, dict):
            print(f"  {name:24} " + "  ".join(f"{k} {v:7.2f}" for k, v in e.items()))
    print("\nall-C loop in our master, own time (cProfile)")
    for row in report["profile"]:
        print(f"  {row['share']:6.1%} {row['own_s']:7.3f} s {row['calls']:>9} {row['function']}")
    for t in report["targets"]:
        print(f"target: {t['target']}: {t['measured']:.3g} -> {'met' if t['met'] else 'MISSED'}")


if __name__ == "__main__":
    sys.exit(main())
