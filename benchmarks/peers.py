"""Our master against its peers on the same C FMUs, side by side in one invocation (issue 23).

    python benchmarks/peers.py [--repeat 5] [--stop-time 20] [--json out.json] [--markdown out.md]

Builds the C FMUs (and the pythonfmu FMUs) of this checkout into a temporary folder, packs the
paper's loop, and measures, alternating the contestants run by run (medians of ``--repeat``):

* ``c_floor``: a plain C loop over the three C FMUs with no recording
  (``tests/c_host/host.c``, a plan without ``record`` lines), whole process;
* ``ecos``: Vico's ``ecos`` command line (the ``ecospy`` wheel's ``binaries/ecos``) with
  ``--noCsv --noParallel``, whole process, where it and the TBB runtime (Debian ``libtbb12``)
  exist (else reported absent);
* ``libcosim``: libcosim through libcosimpy, whole process (a Python that imports libcosimpy
  alone, loads the archive and runs it);
* ``api``: one run in this process, which has already imported auvcosim, as a campaign
  worker runs it (``prepare``, the units made, the run, the summary) in process and contained;
* ``cli`` and ``cli_csv``: ``auvcosim simulate C.ssp --summary`` without and with
  ``--output-file results.csv``, whole process; ``cli_me``: the same with the plant as Model
  Exchange (RK4);
* ``pythonfmu``: the pythonfmu loop in process under the Python loop and the C runner.

and prints the ratios against the targets, and the import time of the command line (numpy's
alone apart). Nothing is asserted (speed is not a test).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
STEP = 1e-3
LOOP = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory")

TARGETS = [  # (name, numerator, denominator, at most)
    ("stepping of the C loop / C floor", "api_stepping", "c_floor", 1.5),
    ("in-process run / ecos CLI", "api", "ecos", 0.5),
    ("in-process run / libcosim", "api", "libcosim", 0.2),
    ("CLI whole process / ecos CLI", "cli", "ecos", 1.5),
    ("CLI with --output-file results.csv / without", "cli_csv", "cli", 1.5),
    ("ME plant (RK4) / CS, CLI whole process", "cli_me", "cli", 1.3),
    ("ME plant (RK4) / CS, stepping", "me_stepping", "api_stepping", 1.3),
    ("pythonfmu loop: C runner / Python loop (stepping)", "pythonfmu_c", "pythonfmu_python",
     1.0),
]


# ------------------------------------------------------------------------ set-up


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _host(scratch: Path) -> Path | None:
    exe = scratch / "host"
    for cc in ([sys.executable, "-m", "ziglang", "cc"], ["gcc"]):
        proc = subprocess.run([*cc, "-O2", f"-I{_fmi_headers()}", "-o", str(exe),
                               str(REPO / "tests" / "c_host" / "host.c"), "-ldl"],
                              capture_output=True, text=True)
        if proc.returncode == 0:
            return exe
    return None


def _floor_plan(ssp: Path, fmus: dict[str, Path], where: Path, stop: float) -> Path:
    """The C host's plan of the loop in ``ssp`` (as tests/c/test_c_host.py writes it), with no
    ``record`` line."""
    from fmpy import read_model_description

    from auvcosim.cosim.algorithm import dependency_order
    from auvcosim.ssp import load_system

    spec = load_system(ssp)

    class _Unit:
        def __init__(self, feedthrough: bool):
            self.feedthrough = feedthrough

    mds = {n: read_model_description(str(fmus[c.model])) for n, c in spec.components.items()}
    order = dependency_order({n: _Unit(any(u.dependencies for u in md.outputs))
                              for n, md in mds.items()}, spec.connections)
    index = {name: i for i, name in enumerate(order)}
    lines = [f"step {STEP!r}", f"stop {stop!r}"]
    for name in order:
        md = mds[name]
        folder = where / name
        with zipfile.ZipFile(fmus[spec.components[name].model]) as z:
            z.extractall(folder)
        lib = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        lines.append(f"fmu {name} {lib} {md.guid} {(folder / 'resources').as_uri()}")
    for name in order:
        vrs = {v.name: v for v in mds[name].modelVariables}
        for pname, value in spec.components[name].parameters.items():
            v = vrs[pname]
            kind = {"Real": "real", "Integer": "integer"}.get(v.type, "string")
            text = repr(float(value)) if kind == "real" else (
                str(int(value)) if kind == "integer" else str(value))
            lines.append(f"{kind} {index[name]} {v.valueReference} {text}")
    for c in spec.connections:
        src = {v.name: v for v in mds[c.src].modelVariables}[c.src_var]
        dst = {v.name: v for v in mds[c.dst].modelVariables}[c.dst_var]
        lines.append(f"connect {index[c.src]} {src.valueReference} {index[c.dst]} "
                     f"{dst.valueReference}")
    spec.close()
    plan = where / "plan.txt"
    plan.write_text("\n".join(lines) + "\n")
    return plan


def _ecos() -> Path | None:
    """The ecos command line (on PATH, else the ecospy wheel's, made executable): the one
    lookup of benchmarks/ecos.py."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ecos import find_ecos

    return find_ecos(None)


def _tbb() -> bool:
    import ctypes.util

    if ctypes.util.find_library("tbb"):
        return True
    return any(Path(d).glob("libtbb.so.12*") for d in ("/usr/lib/x86_64-linux-gnu", "/usr/lib",
                                                         "/usr/lib64", "/usr/local/lib"))


# ------------------------------------------------------------------------ contestants


def _process(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=600)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed (exit {proc.returncode}): "
                           f"{(proc.stderr or proc.stdout)[-500:]}")
    return wall


_LIBCOSIM = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
execution = CosimExecution.from_ssp_file(sys.argv[1])
assert execution.simulate_until(int(round(float(sys.argv[2]) * 1e9)))
"""


def _api(ssp: Path, stop: float, contained: bool, **kw) -> tuple[float, float]:
    """One run as a campaign worker makes it: ``(whole call, stepping)`` in seconds."""
    from auvcosim.cosim.contained import scratch
    from auvcosim.results.summary import Summary
    from auvcosim.simulation import RunOptions, prepare, run_prepared

    t0 = time.perf_counter()
    with scratch():
        prepared = prepare(ssp, RunOptions(stop_time=stop, contained=contained, **kw))
        acc = Summary(prepared.spec.roles())
        result = run_prepared(prepared, consumer=acc)
        acc.result(result.wall_time_s)
    return time.perf_counter() - t0, result.wall_time_s


def _env(scratch: Path) -> dict[str, str]:
    """This checkout first on the path; byte code cached (in ``scratch``, not in the tree),
    as an installed package has it, even where ``PYTHONDONTWRITEBYTECODE`` is set."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), *filter(
        None, [os.environ.get("PYTHONPATH")])])
    env["PYTHONPYCACHEPREFIX"] = str(scratch / "pycache")
    return env


#: What ``auvcosim simulate`` imports, module by module (``python -X importtime``).
_SIMULATE_IMPORTS = ("import auvcosim.cli, auvcosim.simulation, auvcosim.cosim.contained, "
                     "auvcosim.results.writers, auvcosim.results.summary, "
                     "auvcosim.cosim.runner, auvcosim.cosim.fmi, auvcosim.cosim.me, "
                     "auvcosim.cosim.native, fmpy.fmi2")


def _import_times(env: dict[str, str]) -> dict[str, float]:
    """Seconds to import numpy alone, the command line, and what a simulate run imports, in
    a fresh process (median of 5), and the ten largest by ``-X importtime``."""
    out: dict[str, Any] = {}
    for what, code in (("python", "pass"), ("numpy", "import numpy"),
                       ("auvcosim.cli", "import auvcosim.cli"),
                       ("simulate", _SIMULATE_IMPORTS)):
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True, env=env)
            walls.append(time.perf_counter() - t0)
        out[what] = statistics.median(walls)
    proc = subprocess.run([sys.executable, "-X", "importtime", "-c", _SIMULATE_IMPORTS],
                          capture_output=True, text=True, env=env, check=True)
    rows = []
    for line in proc.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit():
            rows.append((int(parts[1]), parts[2].rstrip()))
    top = [(name.strip(), us / 1e6) for us, name in rows if not name.startswith("  ")]
    out["top_level"] = sorted(top, key=lambda x: -x[1])[:10]
    return out


# ------------------------------------------------------------------------ the invocation


def measure(stop: float, repeat: int, scratch: Path) -> dict:
    from auvcosim.export import build_fmus
    from auvcosim.export.c import build_c_fmus
    from auvcosim.ssp.pack import pack

    c_fmus = build_c_fmus(scratch / "fmus-c", platforms=("linux64",))
    py_fmus = build_fmus(scratch / "fmus", REPO / "fmu_src")
    ssp = pack(scratch / "loop-c.ssp", Path(next(iter(c_fmus.values()))).parent, REPO / "ssp")
    py_ssp = pack(scratch / "loop-py.ssp", Path(next(iter(py_fmus.values()))).parent,
                  REPO / "ssp")
    work = scratch / "work"
    work.mkdir()
    env = _env(scratch)
    cli = [sys.executable, "-c", "import sys; from auvcosim.cli import console_main; "
           "sys.argv[0] = 'auvcosim'; console_main()", "simulate", str(ssp), "--quiet",
           "--stop-time", repr(stop), "--summary", str(work / "s.json")]
    contestants = {
        "cli": lambda: _process(cli, work, env),
        "cli_csv": lambda: _process([*cli, "--output-file", str(work / "results.csv")], work,
                                    env),
        "cli_me": lambda: _process([*cli, "--interface", "plant=me"], work, env),
        "libcosim": lambda: _process([sys.executable, "-c", _LIBCOSIM, str(ssp), repr(stop)],
                                     work, env),
    }
    absent = {}
    host = _host(scratch)
    if host is not None:
        plan = _floor_plan(ssp, c_fmus, scratch / "floor", stop)
        contestants["c_floor"] = lambda: _process(["env", "-i", str(host), str(plan),
                                                   str(work / "floor.csv")], work)
    else:
        absent["c_floor"] = "no C compiler"
    ecos = _ecos()
    if ecos is None or not _tbb():
        absent["ecos"] = ("ecos not found (pip install ecospy)" if ecos is None else
                          "the TBB runtime (libtbb12) is missing")
    else:
        contestants["ecos"] = lambda: _process(
            ["env", "-i", str(ecos), "simulate", "--path", str(ssp), "--stopTime", repr(stop),
             "--stepSize", repr(STEP), "--noParallel", "--noCsv"], work)
    stepping: dict[str, list[float]] = {k: [] for k in (
        "api_stepping", "api_contained_stepping", "me_stepping", "pythonfmu_python",
        "pythonfmu_c")}

    def api(name: str, **kw) -> float:
        whole, step = _api(ssp, stop, **kw)
        stepping[name].append(step)
        return whole

    def pythonfmu(runner: str) -> float:
        whole, step = _api(py_ssp, stop / 4, contained=False, runner=runner)
        stepping[f"pythonfmu_{runner}"].append(step)
        return whole

    contestants.update({
        "api": lambda: api("api_stepping", contained=False),
        "api_contained": lambda: api("api_contained_stepping", contained=True),
        "api_me": lambda: api("me_stepping", contained=False, interfaces={"plant": "me"}),
        "api_python_runner": lambda: _api(ssp, stop, contained=False, runner="python")[0],
        "pythonfmu_python_whole": lambda: pythonfmu("python"),
        "pythonfmu_c_whole": lambda: pythonfmu("c"),
    })
    for name in ("api", "api_me", "pythonfmu_python_whole"):  # warm-up (page cache, compile)
        contestants[name]()
    for v in stepping.values():
        v.clear()
    walls: dict[str, list[float]] = {k: [] for k in contestants}
    for i in range(repeat):
        names = list(contestants)
        for name in names if i % 2 == 0 else names[::-1]:  # alternated
            walls[name].append(contestants[name]())
    medians = {k: statistics.median(v) for k, v in walls.items()}
    medians.update({k: statistics.median(v) for k, v in stepping.items() if v})
    report = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": _machine(), "stop_time": stop, "step": STEP, "repeat": repeat,
        "seconds": medians, "runs": walls, "absent": absent, "imports": _import_times(env),
        "ratios": [],
    }
    for name, num, den, limit in TARGETS:
        if num in medians and den in medians:
            r = medians[num] / medians[den]
            report["ratios"].append({"what": name, "ratio": r, "target": limit,
                                     "met": r <= limit})
        else:
            report["ratios"].append({"what": name, "ratio": None, "target": limit,
                                     "met": None, "why": absent.get(den) or absent.get(num)})
    return report


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, load {os.getloadavg()[0]:.2f}"
            if hasattr(os, "getloadavg") else cpu)


LABELS = {
    "c_floor": "plain C loop over the FMUs, no recording (tests/c_host/host.c), whole process",
    "ecos": "ecos command line (C++), --noCsv --noParallel, whole process",
    "libcosim": "libcosim through libcosimpy, whole process",
    "cli": "auvcosim simulate C.ssp --summary, whole process",
    "cli_csv": "auvcosim simulate C.ssp --summary --output-file results.csv, whole process",
    "cli_me": "auvcosim simulate C.ssp --summary --interface plant=me, whole process",
    "api": "Python API in process (prepare, units, run, summary), C runner",
    "api_contained": "Python API, the run contained (forked child), C runner",
    "api_python_runner": "Python API in process, --runner python",
    "api_me": "Python API in process, plant as Model Exchange (RK4 in C)",
    "api_stepping": "stepping (wall_time_s) of the C loop, C runner",
    "api_contained_stepping": "stepping (wall_time_s), contained",
    "me_stepping": "stepping (wall_time_s), plant as Model Exchange (RK4 in C)",
    "pythonfmu_python_whole": "pythonfmu loop (a quarter of the stop time), Python loop",
    "pythonfmu_c_whole": "pythonfmu loop (a quarter of the stop time), C runner",
    "pythonfmu_python": "stepping of the pythonfmu loop, Python loop",
    "pythonfmu_c": "stepping of the pythonfmu loop, C runner",
}


def markdown(report: dict) -> str:
    s = report["seconds"]
    lines = [f"Measured {report['date']} on {report['machine']}; {report['stop_time']:g} s "
             f"of the paper loop at {report['step'] * 1e3:g} ms, medians of "
             f"{report['repeat']}, alternated.", "", "| what | seconds |", "|---|---|"]
    for key, label in LABELS.items():
        if key in s:
            lines.append(f"| {label} | {s[key]:.4g} |")
    for key, why in report["absent"].items():
        lines.append(f"| {LABELS.get(key, key)} | absent: {why} |")
    lines += ["", "| ratio | measured | target | met |", "|---|---|---|---|"]
    for r in report["ratios"]:
        measured = "n/a" if r["ratio"] is None else f"{r['ratio']:.3g}"
        met = "n/a" if r["met"] is None else ("yes" if r["met"] else "**no**")
        lines.append(f"| {r['what']} | {measured} | <= {r['target']:g} | {met} |")
    imp = report["imports"]
    lines += ["", f"Import time (a fresh process, median of 5): an empty Python "
              f"{imp['python']:.3f} s; `import numpy` {imp['numpy']:.3f} s; "
              f"`import auvcosim.cli` {imp['auvcosim.cli']:.3f} s; everything `auvcosim "
              f"simulate` imports {imp['simulate']:.3f} s. Largest top-level imports of "
              "the latter (`-X importtime`, cumulative): "
              + ", ".join(f"{n} {t:.3f} s" for n, t in imp["top_level"]) + "."]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop-time", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--markdown", type=Path)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="auvcosim_peers_") as tmp:
        report = measure(args.stop_time, args.repeat, Path(tmp))
    text = markdown(report)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
