"""Benchmarks of auvcosim: the cost of co-simulation, side by side, in one process and one run.

    python benchmarks/run.py [--json out.json] [--quick] [--repeat N]

Measures (see ``--help``; nothing here is asserted, ``tests/cli/test_benchmarks.py`` only checks
that it runs and writes sane values):

* ``scenario``: the paper's scenario (20 s simulated, the archive's default steps, base step
  1 ms) on the native engine, the FMI engine (gauss-seidel and jacobi), fmpy's own
  ``fmpy.ssp.simulation.simulate_ssp`` and libcosim (libcosimpy) on the same packed ``.ssp``:
  median wall time, real-time factor and the ratio to the native engine. ``wall_s`` is the
  whole call (loading the archive and the FMUs included); ``loop_s`` the stepping alone.
* ``fmu_step``: the cost of one communication step (set inputs + doStep + get outputs) of each
  FMU through fmpy (the FMI engine's ``FmuUnit``), and of the same core in process.
* ``supervisor_scaling``: the supervisor's cost per step with 20, 100, 1000 and 5000 candidates
  (core in process and FMU), and the ratio to 20; and per mode of the supervisor (paper, per
  DOF, Gram joint / per DOF, refinement, continuous) with 20, 1000 and 5000 candidates (core in
  process), with the ratio to the paper's supervisor at the same size.
* ``memory``: peak memory of one run (tracemalloc and RSS), and the RSS over 200 consecutive
  short runs of the FMI engine in this process (sampled every 20 runs; slope per run).
* ``contained``: the paper's scenario run in process and contained (in a supervised child
  process, ``simulate(..., contained=True)``), alternated run by run, for both engines: with the
  result returned in memory, and as the CLI writes it (in process then ``write_csv`` at the
  end, as before issue 11, against the contained run streaming its CSV while it runs).
* ``targets``: the targets of issues 6 and 11, each with the measured value and whether it is
  met.

The FMUs are built from this checkout's ``fmu_src/`` into a temporary folder and packed with the
committed ``ssp/`` (what ``python build_fmus.py`` and ``auvcosim pack`` do), so the benchmark
measures the code it sits next to.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "src") not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO / "src"))

from auvcosim.cosim import native  # noqa: E402
from auvcosim.export import build_fmus  # noqa: E402
from auvcosim.model.supervisor import Supervisor  # noqa: E402
from auvcosim.model.variables import INTERFACES  # noqa: E402
from auvcosim.simulation import RunOptions, make_units, simulate, split_settings  # noqa: E402
from auvcosim.ssp import load_system  # noqa: E402
from auvcosim.ssp.pack import pack  # noqa: E402

CANDIDATES = (20, 100, 1000, 5000)
MODE_CANDIDATES = (20, 1000, 5000)
#: The supervisor's modes (issue 13), as core parameters.
SUPERVISOR_MODES = {
    "paper": {},
    "per DOF": {"selection": 1},
    "Gram, joint": {"cost_form": 1},
    "Gram, per DOF": {"cost_form": 1, "selection": 1},
    "Gram, per DOF, forgetting": {"cost_form": 1, "selection": 1, "forgetting": 3.0},
    "refinement, per DOF": {"cost_form": 1, "selection": 1, "refine_period": 0.5,
                            "refine_fraction": 0.5},
    "continuous, per DOF": {"cost_form": 1, "selection": 1, "continuous": 1},
}
SECTIONS = ("scenario", "fmu_step", "supervisor_scaling", "memory", "contained")

#: What ``--quick`` changes (a smoke test of the whole benchmark in a few seconds).
FULL = {"stop": 20.0, "repeat": 5, "external_repeat": 3, "unit_steps": 5000,
        "scaling_steps": 1000, "scaling_repeat": 5,
        "leak_runs": 200, "leak_every": 20, "leak_stop": 0.2}
QUICK = {"stop": 0.2, "repeat": 1, "external_repeat": 1, "unit_steps": 200,
         "scaling_steps": 30, "scaling_repeat": 1,
         "leak_runs": 10, "leak_every": 5, "leak_stop": 0.05}


# ------------------------------------------------------------------------------ helpers


def _rss_mib() -> float:
    """Current resident set size (Linux /proc; else the peak from getrusage)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return _maxrss_mib()


def _maxrss_mib() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 2**20 if sys.platform == "darwin" else r / 2**10


def _median(values):
    return float(statistics.median(values)) if values else None


def _versions() -> dict:
    out = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("fmpy", "pythonfmu", "libcosimpy", "scipy"):
        try:
            m = __import__(mod)
            out[mod] = getattr(m, "__version__", None)
            if out[mod] is None and mod == "libcosimpy":
                from libcosimpy.__about__ import __version__ as v

                out[mod] = v
        except Exception:  # noqa: BLE001 - a version is informative only
            out[mod] = None
    return out


def _git() -> dict:
    def git(*args):
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                              check=False).stdout.strip()

    return {"commit": git("rev-parse", "HEAD") or None,
            "dirty": bool(git("status", "--porcelain", "--", "src", "fmu_src", "benchmarks"))}


def _progress(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------ scenario


def _ours(ssp: Path, engine: str, algorithm: str, stop: float):
    def run():
        t = time.perf_counter()
        res = simulate(ssp, RunOptions(engine=engine, algorithm=algorithm, stop_time=stop))
        return {"wall_s": time.perf_counter() - t, "loop_s": res.wall_time_s, "result": res}
    return run


def _libcosim(ssp: Path, stop: float, observer: str, pin_cpu: int | None):
    from auvcosim.cosim import libcosim

    def run():
        t = time.perf_counter()
        res = libcosim.run(ssp, stop, None if observer == "time-series" else (),
                           observer=observer, pin_cpu=pin_cpu)
        return {"wall_s": time.perf_counter() - t, "loop_s": res.wall_time_s, "result": res}
    return run


def _fmpy_ssp(ssp: Path, stop: float, base: float):
    from fmpy.ssp.simulation import simulate_ssp

    def run():
        t = time.perf_counter()
        rows = simulate_ssp(str(ssp), stop_time=stop, step_size=base)
        wall = time.perf_counter() - t
        return {"wall_s": wall, "loop_s": None, "result": rows}
    return run


def _bindings_differing(ssp: Path) -> list[str]:
    """Bound parameter values (ParameterBindings) that differ from the FMU's start value."""
    spec = load_system(ssp)
    out = []
    for name, comp in spec.components.items():
        itf = INTERFACES.get(comp.model)
        for var, value in comp.parameters.items():
            start = itf[var].start if itf is not None else None
            try:
                same = float(start) == float(value)
            except (TypeError, ValueError):
                same = str(start) == str(value)
            if not same:
                out.append(f"{name}.{var}")
    return out


def _fmpy_checks(rows, reference, stop: float, base: float, ssp: Path) -> dict:
    """How fmpy's run relates to ours (it runs a different system; say how)."""
    n = len(rows)
    out = {"rows": n, "expected_rows": int(round(stop / base)) + 1,
           "first_time": float(rows["time"][0]), "last_time": float(rows["time"][-1])}
    # fmpy records after each step, labelled with the step's start time: row i is t_(i+1)
    ours = reference["plant.x"][1:n + 1]
    out["max_abs_diff_plant_x_vs_jacobi"] = float(np.max(np.abs(rows["plant.x"][: len(ours)]
                                                                - ours)))
    te = [f"plant.TE{d}" for d in ("x", "y", "z", "psi")]
    out["unconnected_TE_follow_supervisor_Tpsi"] = bool(
        all(np.array_equal(rows[c], rows["supervisor.Tpsi"]) for c in te)
        and np.any(rows["supervisor.Tpsi"] != 0))
    out["bindings_differing_from_start_values"] = _bindings_differing(ssp)
    return out


FMPY_NOTES = [
    "fmpy.ssp.simulation.simulate_ssp ignores ParameterBindings (the FMUs run on their start "
    "values; checks.bindings_differing_from_start_values lists where that matters here)",
    "fmpy 0.3.32's get_connections binds every unconnected input to the source of the "
    "connection found last (start_p left over from the previous loop iteration): the plant's "
    "disturbance inputs TEx..TEpsi are driven by supervisor.Tpsi, so it simulates a different "
    "system",
    "it sets and gets every variable with a separate FMI call, accumulates time (t += h), has "
    "no per-FMU step sizes and records after each step (no initial row)",
]


def bench_scenario(ssp: Path, cfg: dict, skip: set) -> dict:
    spec = load_system(ssp)
    stop, base = cfg["stop"], spec.base_step
    n_points = int(round(stop / base))
    contenders = {
        "native": _ours(ssp, "native", "gauss-seidel", stop),
        "fmi-gauss-seidel": _ours(ssp, "fmi", "gauss-seidel", stop),
        "fmi-jacobi": _ours(ssp, "fmi", "jacobi", stop),
    }
    external = {}
    if "fmpy" not in skip:
        external["fmpy-simulate_ssp"] = _fmpy_ssp(ssp, stop, base)
    if "libcosim" not in skip:
        from auvcosim.cosim import libcosim

        if libcosim.available():
            # like with like: every output recorded at every step, as our engines do
            external["libcosim"] = _libcosim(ssp, stop, "time-series", None)
            external["libcosim-no-observer"] = _libcosim(ssp, stop, "none", None)
            external["libcosim-one-cpu"] = _libcosim(ssp, stop, "time-series", 0)
        else:
            external["libcosim"] = None
    samples: dict[str, list] = {k: [] for k in list(contenders) + list(external)}
    kept: dict[str, object] = {}
    errors: dict[str, str] = {}

    def one(name, fn):
        if fn is None or name in errors:
            return
        try:
            out = fn()
        except Exception as exc:  # noqa: BLE001 - report what happens, keep measuring the rest
            errors[name] = f"{type(exc).__name__}: {exc}"
            return
        kept.setdefault(name, out["result"])
        samples[name].append((out["wall_s"], out["loop_s"]))

    # round robin, so that load changes on the shared machine hit every contender alike
    for i in range(max(cfg["repeat"], cfg["external_repeat"])):
        for name, fn in contenders.items():
            if i < cfg["repeat"]:
                _progress(f"scenario {name} run {i + 1}")
                one(name, fn)
        for name, fn in external.items():
            if i < cfg["external_repeat"]:
                _progress(f"scenario {name} run {i + 1}")
                one(name, fn)
        gc.collect()

    runs = {}
    for name in samples:
        walls = [w for w, _ in samples[name]]
        loops = [lp for _, lp in samples[name] if lp is not None]
        entry = {"status": "ok" if walls else ("unavailable" if name not in errors else "failed"),
                 "runs": len(walls), "wall_s": _median(walls), "loop_s": _median(loops),
                 "best_wall_s": min(walls) if walls else None,
                 "wall_samples_s": walls, "loop_samples_s": loops}
        if name in errors:
            entry["error"] = errors[name]
        if walls:
            entry["real_time_factor"] = stop / entry["wall_s"]
            entry["step_us"] = 1e6 * (entry["loop_s"] or entry["wall_s"]) / n_points
        runs[name] = entry
    nat = runs["native"]
    for entry in runs.values():
        if entry.get("wall_s") and nat.get("wall_s"):
            entry["ratio_to_native"] = entry["wall_s"] / nat["wall_s"]
            entry["best_ratio_to_native"] = entry["best_wall_s"] / nat["best_wall_s"]
            if entry.get("loop_s") and nat.get("loop_s"):
                entry["loop_ratio_to_native"] = entry["loop_s"] / nat["loop_s"]

    reference = kept.get("fmi-jacobi")
    if "fmpy-simulate_ssp" in runs:
        entry = runs["fmpy-simulate_ssp"]
        entry["notes"] = FMPY_NOTES
        if "fmpy-simulate_ssp" in kept and reference is not None:
            entry["status"] = "ran (different system, see notes)"
            entry["checks"] = _fmpy_checks(kept["fmpy-simulate_ssp"], reference, stop, base,
                                           ssp)
    for name in ("libcosim", "libcosim-no-observer", "libcosim-one-cpu"):
        if name in kept and reference is not None:
            lc = kept[name]
            entry = runs[name]
            entry["observer"] = {"libcosim": "time-series, all outputs",
                                 "libcosim-no-observer": "none",
                                 "libcosim-one-cpu": "time-series, all outputs, "
                                                     "threads pinned to one CPU"}[name]
            entry["load_s"] = lc.load_time_s
            if "plant.x" in lc.samples:
                steps, _, values = lc.samples["plant.x"]
                entry["max_abs_diff_plant_x_vs_jacobi"] = float(
                    np.max(np.abs(reference["plant.x"][steps] - values)))
    return {"stop_time": stop, "base_step": base, "n_points": n_points,
            "steps": {n: (c.step if c.step is not None else base)
                      for n, c in spec.components.items()},
            "runs": runs}


# ------------------------------------------------------------------------------ per FMU step


def _inputs_of(unit_name: str, spec, data) -> tuple[np.ndarray, np.ndarray]:
    """(index of connected inputs, their recorded values per point) for one component."""
    inputs = INTERFACES[spec.components[unit_name].model].input_names
    pairs = sorted((inputs.index(c.dst_var), f"{c.src}.{c.src_var}") for c in spec.connections
                   if c.dst == unit_name)
    index = np.array([i for i, _ in pairs], dtype=np.intp)
    values = np.column_stack([data[col] for _, col in pairs]) if pairs else \
        np.zeros((len(data), 0))
    return index, np.ascontiguousarray(values)


def _drive(unit, index, values, n: int, h: float, split: bool = False):
    """Step ``unit`` ``n`` times (set + get + doStep, the master's order); seconds per step, or
    the median microseconds of each call when ``split``."""
    has_inputs = len(index) > 0
    t_set, t_get, t_step = [], [], []
    pc = time.perf_counter_ns
    t0 = time.perf_counter()
    for k in range(n):
        t = k * h
        if split:
            a = pc()
            if has_inputs:
                unit.set_inputs(index, values[k])
            b = pc()
            unit.get_outputs()
            c = pc()
            unit.do_step(t, h)
            d = pc()
            t_set.append(b - a)
            t_get.append(c - b)
            t_step.append(d - c)
        else:
            if has_inputs:
                unit.set_inputs(index, values[k])
            unit.get_outputs()
            unit.do_step(t, h)
    total = (time.perf_counter() - t0) / n
    if split:
        return {"set_us": statistics.median(t_set) / 1e3 if has_inputs else 0.0,
                "get_us": statistics.median(t_get) / 1e3,
                "do_step_us": statistics.median(t_step) / 1e3}
    return total


def _fresh_units(engine: str, spec, settings, names=None) -> dict:
    units = make_units(spec, settings, engine)
    for u in units.values():
        u.enter_initialization(spec.start_time)
    for u in units.values():
        u.exit_initialization()
    for name in list(units):
        if names is not None and name not in names:
            units.pop(name).terminate()
    return units


def bench_fmu_step(ssp: Path, reference, cfg: dict) -> dict:
    spec = load_system(ssp)
    settings = split_settings(spec, {})
    h = spec.base_step
    n = min(cfg["unit_steps"], len(reference) - 1)
    out = {"steps": n, "inputs": "recorded from the native run of the scenario"}
    for name in spec.components:
        index, values = _inputs_of(name, spec, reference)
        entry = {}
        for engine in ("fmi", "native"):
            totals, split = [], None
            for rep in range(3):
                units = _fresh_units(engine, spec, settings, {name})
                try:
                    if rep == 2:
                        split = _drive(units[name], index, values, n, h, split=True)
                    else:
                        totals.append(_drive(units[name], index, values, n, h))
                finally:
                    for u in units.values():
                        u.terminate()
            entry[engine] = {"step_us": 1e6 * min(totals), **split}
        entry["fmi_overhead_us"] = entry["fmi"]["step_us"] - entry["native"]["step_us"]
        entry["ratio"] = entry["fmi"]["step_us"] / entry["native"]["step_us"]
        entry["n_inputs_set"] = int(len(index))
        out[name] = entry
        _progress(f"fmu step {name}: fmi {entry['fmi']['step_us']:.1f} us, native "
                  f"{entry['native']['step_us']:.1f} us")
    return out


# ------------------------------------------------------------------------------ supervisor


def bench_supervisor(ssp: Path, reference, cfg: dict) -> dict:
    """The supervisor alone (core in process and FMU), driven by the recorded measurements,
    for each bank size; the sizes take turns over the repetitions (best of them is kept), so
    that a change of load on the machine does not bend the curve."""
    spec = load_system(ssp)
    h = spec.base_step
    index, values = _inputs_of("supervisor", spec, reference)
    n = min(cfg["scaling_steps"], len(reference) - 1)
    settings = split_settings(spec, {})
    params = {k: v for k, v in settings["supervisor"].items()
              if k in Supervisor.interface.defaults()}
    times: dict[tuple[int, str], list[float]] = {}
    for _ in range(cfg["scaling_repeat"]):
        for size in CANDIDATES:
            unit = native.CoreUnit("supervisor", Supervisor({**params, "n_candidates": size}))
            unit.enter_initialization(0.0)
            times.setdefault((size, "native"), []).append(_drive(unit, index, values, n, h))
            sets = {k: dict(v) for k, v in settings.items()}
            sets["supervisor"]["n_candidates"] = size
            units = _fresh_units("fmi", spec, sets, {"supervisor"})
            try:
                times.setdefault((size, "fmi"), []).append(
                    _drive(units["supervisor"], index, values, n, h))
            finally:
                units["supervisor"].terminate()
    out = {"steps": n, "repeat": cfg["scaling_repeat"], "sizes": {}}
    for size in CANDIDATES:
        entry = {"native_us": 1e6 * min(times[(size, "native")]),
                 "fmi_us": 1e6 * min(times[(size, "fmi")])}
        out["sizes"][str(size)] = entry
        _progress(f"supervisor {size} candidates: native {entry['native_us']:.1f} us, "
                  f"fmi {entry['fmi_us']:.1f} us")
    base = out["sizes"][str(CANDIDATES[0])]
    for entry in out["sizes"].values():
        entry["native_ratio_to_20"] = entry["native_us"] / base["native_us"]
        entry["fmi_ratio_to_20"] = entry["fmi_us"] / base["fmi_us"]
    # growth: least-squares line of the core's cost in the candidate count
    xs = np.array(CANDIDATES, dtype=float)
    ys = np.array([out["sizes"][str(s)]["native_us"] for s in CANDIDATES])
    slope, intercept = np.polyfit(xs, ys, 1)
    out["native_fit"] = {"us_per_candidate": float(slope), "fixed_us": float(intercept)}
    out["modes"] = _bench_modes(params, index, values, n, h, cfg["scaling_repeat"])
    return out


def _bench_modes(params: dict, index, values, n: int, h: float, repeat: int) -> dict:
    """Core cost per step of each supervisor mode and bank size; modes and sizes take turns
    over the repetitions (best kept). With refinement the steps include its redraws."""
    times: dict[tuple[str, int], list[float]] = {}
    for _ in range(repeat):
        for size in MODE_CANDIDATES:
            for mode, extra in SUPERVISOR_MODES.items():
                core = Supervisor({**params, **extra, "n_candidates": size})
                unit = native.CoreUnit("supervisor", core)
                unit.enter_initialization(0.0)
                times.setdefault((mode, size), []).append(_drive(unit, index, values, n, h))
    out: dict = {}
    for mode in SUPERVISOR_MODES:
        out[mode] = {}
        for size in MODE_CANDIDATES:
            us = 1e6 * min(times[(mode, size)])
            out[mode][str(size)] = {"us": us, "ratio_to_paper": us / (
                1e6 * min(times[("paper", size)]))}
        _progress(f"supervisor mode {mode}: " + ", ".join(
            f"{s}: {out[mode][str(s)]['us']:.1f} us" for s in MODE_CANDIDATES))
    return out


# ------------------------------------------------------------------------------ memory


_PEAK_SCRIPT = """
import json, sys
import fmpy.fmi2, auvcosim.cosim.fmi, auvcosim.cosim.native  # imported before the first reading
from auvcosim.simulation import RunOptions, simulate

def status(key):  # kB; VmHWM is the peak of this process image (getrusage keeps the parent's
    with open("/proc/self/status") as f:  # peak across fork and exec)
        return next(int(line.split()[1]) for line in f if line.startswith(key + ":"))

before = status("VmRSS")
simulate(sys.argv[1], RunOptions(engine=sys.argv[2], stop_time=float(sys.argv[3])))
print(json.dumps({"before": before, "peak": status("VmHWM")}))
"""


def _fresh_process_peak(ssp: Path, engine: str, stop: float) -> dict:
    """Peak RSS of one run in a new interpreter (Linux): the peak, and its rise over the RSS
    after the imports."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO / "src"), *filter(None, [os.environ.get("PYTHONPATH")])]))
    proc = subprocess.run([sys.executable, "-c", _PEAK_SCRIPT, str(ssp), engine, str(stop)],
                          capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]}
    d = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"peak_rss_mib": d["peak"] / 1024, "run_rise_mib": (d["peak"] - d["before"]) / 1024}


def _open_fds() -> int | None:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:
        return None


def _mapped_fmu_binaries() -> int | None:
    try:
        with open("/proc/self/maps") as f:
            return len({line.split(None, 5)[5].strip() for line in f
                        if len(line.split(None, 5)) == 6 and "/binaries/" in line})
    except OSError:
        return None


def bench_memory(ssp: Path, cfg: dict, scratch: Path) -> dict:
    out = {}
    gc.collect()
    rss_before = _rss_mib()
    tracemalloc.start()
    tracemalloc.reset_peak()
    res = simulate(ssp, RunOptions(engine="fmi", stop_time=cfg["stop"]))
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    out["run"] = {"engine": "fmi-gauss-seidel", "stop_time": cfg["stop"],
                  "tracemalloc_peak_mib": peak / 2**20,
                  "result_mib": res.data.nbytes / 2**20,
                  "rss_before_mib": rss_before, "rss_after_mib": _rss_mib(),
                  "ru_maxrss_mib": _maxrss_mib(),
                  "fresh_process": {e: _fresh_process_peak(ssp, e, cfg["stop"])
                                    for e in ("native", "fmi")}}
    del res
    gc.collect()

    # the repeated runs extract into a private temporary folder: what is left there is theirs
    runs, every, stop = cfg["leak_runs"], cfg["leak_every"], cfg["leak_stop"]
    private = scratch / "leak_tmp"
    private.mkdir()
    saved, tempfile.tempdir = tempfile.tempdir, str(private)
    fds_before, maps_before = _open_fds(), _mapped_fmu_binaries()
    samples = [(0, _rss_mib())]
    t0 = time.perf_counter()
    try:
        for i in range(1, runs + 1):
            simulate(ssp, RunOptions(engine="fmi", stop_time=stop))
            if i % every == 0:
                gc.collect()
                samples.append((i, _rss_mib()))
                _progress(f"leak run {i}: rss {samples[-1][1]:.1f} MiB")
    finally:
        tempfile.tempdir = saved
    wall = time.perf_counter() - t0
    xs = np.array([i for i, _ in samples[1:]], dtype=float)
    ys = np.array([r for _, r in samples[1:]])
    slope = float(np.polyfit(xs, ys, 1)[0]) if len(xs) >= 2 else 0.0
    out["repeated_runs"] = {
        "engine": "fmi-gauss-seidel", "runs": runs, "stop_time": stop, "sample_every": every,
        "rss_mib": [[i, r] for i, r in samples],
        "slope_kib_per_run": slope * 1024,  # fitted after the first sample (warm-up excluded)
        "growth_mib": float(ys[-1] - ys[0]) if len(ys) else 0.0,
        "temp_entries_left": len(os.listdir(private)),
        "open_fds": [fds_before, _open_fds()],
        "mapped_fmu_binaries": [maps_before, _mapped_fmu_binaries()],
        "wall_s": wall,
    }
    return out


# ------------------------------------------------------------------------------ report


def _contained_pair(ssp: Path, engine: str, stop: float, out: Path, to_file: bool):
    """(in process, contained) run functions returning their wall time."""
    from auvcosim.results.summary import write_csv
    from auvcosim.results.writers import CsvWriter

    def inline():
        t = time.perf_counter()
        res = simulate(ssp, RunOptions(engine=engine, stop_time=stop))
        if to_file:
            write_csv(res.data, out)
        return time.perf_counter() - t

    def contained():
        t = time.perf_counter()
        writer = CsvWriter(out) if to_file else None
        simulate(ssp, RunOptions(engine=engine, stop_time=stop, contained=True), consumer=writer)
        if writer is not None:
            writer.finish()
        return time.perf_counter() - t

    return inline, contained


def bench_contained(ssp: Path, cfg: dict, scratch: Path) -> dict:
    """Contained against in-process runs, alternated so that both see the same machine."""
    out = {"stop_time": cfg["stop"], "runs": cfg["repeat"], "cases": {}}
    for engine in ("native", "fmi"):
        for to_file in (False, True):
            name = f"{engine}{'-csv' if to_file else ''}"
            _progress(f"contained vs in process: {name}")
            inline, contained = _contained_pair(ssp, engine, cfg["stop"],
                                                scratch / f"{name}.csv", to_file)
            times: dict[str, list[float]] = {"in_process_s": [], "contained_s": []}
            for _ in range(cfg["repeat"]):
                times["in_process_s"].append(inline())
                times["contained_s"].append(contained())
            med = {k: _median(v) for k, v in times.items()}
            out["cases"][name] = {**med, "ratio": med["contained_s"] / med["in_process_s"],
                                  "overhead_pct": 100 * (med["contained_s"]
                                                         / med["in_process_s"] - 1)}
    return out


def targets(report: dict) -> list[dict]:
    out = []

    def add(name, value, target, met, unit=""):
        out.append({"target": name, "value": value, "goal": target, "unit": unit,
                    "met": None if value is None else bool(met)})

    if "scenario" in report:
        runs = report["scenario"]["runs"]
        stop = report["scenario"]["stop_time"]
        gs = runs.get("fmi-gauss-seidel", {})
        r = gs.get("ratio_to_native")
        add("FMI engine (gauss-seidel) / native engine, paper's scenario", r, "<= 1.5",
            r is not None and r <= 1.5, "x")
        rtf = gs.get("real_time_factor")
        add(f"real-time factor of the FMI engine ({stop:g} s simulated)", rtf, ">= 20",
            rtf is not None and rtf >= 20, "x real time")
        lc = runs.get("libcosim", {})
        if lc.get("wall_s") and gs.get("wall_s"):
            v = lc["wall_s"] / gs["wall_s"]
            add("libcosim / FMI engine (gauss-seidel), same .ssp, every output recorded", v,
                ">= 5", v >= 5, "x")
            jac = runs.get("fmi-jacobi", {})
            if jac.get("wall_s"):
                v = lc["wall_s"] / jac["wall_s"]
                add("libcosim / FMI engine (jacobi, libcosim's algorithm)", v, ">= 5", v >= 5,
                    "x")
        else:
            add("libcosim / FMI engine (gauss-seidel)", None, ">= 5", False, "x")
    if "supervisor_scaling" in report:
        sizes = report["supervisor_scaling"]["sizes"]
        v = sizes.get("1000", {}).get("native_ratio_to_20")
        add("supervisor step, 1000 / 20 candidates (core)", v, "< 3", v is not None and v < 3,
            "x")
        v = sizes.get("1000", {}).get("fmi_ratio_to_20")
        add("supervisor step, 1000 / 20 candidates (FMU)", v, "< 3", v is not None and v < 3,
            "x")
    if "contained" in report:
        for name, e in report["contained"]["cases"].items():
            add(f"contained / in-process run ({name})", e["ratio"], "< 1.05",
                e["ratio"] < 1.05, "x")
    if "memory" in report:
        rep = report["memory"]["repeated_runs"]
        v = rep["slope_kib_per_run"]
        add(f"RSS growth over {rep['runs']} runs (fitted slope)", v, "~0 (< 16 KiB/run)",
            abs(v) < 16, "KiB/run")
    return out


def _fmt(v, spec=".3g"):
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def print_table(report: dict, file=sys.stdout) -> None:
    p = lambda *a: print(*a, file=file)  # noqa: E731
    sc = report.get("scenario")
    if sc:
        p(f"\nScenario: {sc['stop_time']:g} s simulated, base step {sc['base_step']:g} s, "
          f"{sc['n_points']} points (median of the runs)")
        p(f"{'engine':<22}{'runs':>5}{'wall s':>9}{'best s':>9}{'loop s':>9}{'x real':>9}"
          f"{'/native':>9}{'us/step':>9}  status")
        for name, e in sc["runs"].items():
            p(f"{name:<22}{e['runs']:>5}{_fmt(e.get('wall_s')):>9}{_fmt(e.get('best_wall_s')):>9}"
              f"{_fmt(e.get('loop_s')):>9}{_fmt(e.get('real_time_factor')):>9}"
              f"{_fmt(e.get('ratio_to_native')):>9}{_fmt(e.get('step_us'), '.1f'):>9}  "
              f"{e['status']}" + (f" ({e['error']})" if e.get("error") else ""))
        p("(wall: median of the runs, loading included; best: fastest run; loop: stepping "
          "alone; x real and /native from the medians)")
    fs = report.get("fmu_step")
    if fs:
        p(f"\nOne communication step per FMU (set + get + doStep, {fs['steps']} steps, us)")
        p(f"{'FMU':<12}{'fmi':>8}{'set':>7}{'get':>7}{'step':>7}{'native':>9}{'set':>7}"
          f"{'get':>7}{'step':>7}{'FMI cost':>10}{'ratio':>7}")
        for name in ("plant", "supervisor", "trajectory"):
            e = fs.get(name)
            if not e:
                continue
            f, n = e["fmi"], e["native"]
            p(f"{name:<12}{f['step_us']:>8.1f}{f['set_us']:>7.1f}{f['get_us']:>7.1f}"
              f"{f['do_step_us']:>7.1f}{n['step_us']:>9.1f}{n['set_us']:>7.1f}"
              f"{n['get_us']:>7.1f}{n['do_step_us']:>7.1f}{e['fmi_overhead_us']:>10.1f}"
              f"{e['ratio']:>7.2f}")
    ss = report.get("supervisor_scaling")
    if ss:
        p(f"\nSupervisor step vs candidates ({ss['steps']} steps, us)")
        p(f"{'candidates':>10}{'core':>10}{'/20':>7}{'FMU':>10}{'/20':>7}")
        for size, e in ss["sizes"].items():
            p(f"{size:>10}{e['native_us']:>10.1f}{e['native_ratio_to_20']:>7.2f}"
              f"{e['fmi_us']:>10.1f}{e['fmi_ratio_to_20']:>7.2f}")
        p(f"\nSupervisor step per mode (core, {ss['steps']} steps, us; in brackets: / paper at "
          "the same size)")
        p(f"{'mode':<28}" + "".join(f"{s:>18}" for s in MODE_CANDIDATES))
        for mode, e in ss["modes"].items():
            p(f"{mode:<28}" + "".join(
                f"{e[str(s)]['us']:>10.1f} ({e[str(s)]['ratio_to_paper']:4.2f})"
                for s in MODE_CANDIDATES))
    m = report.get("memory")
    if m:
        r, rr = m["run"], m["repeated_runs"]
        p(f"\nMemory: one FMI run ({r['stop_time']:g} s): tracemalloc peak "
          f"{r['tracemalloc_peak_mib']:.1f} MiB (result {r['result_mib']:.1f} MiB), RSS "
          f"{r['rss_before_mib']:.0f} -> {r['rss_after_mib']:.0f} MiB, peak RSS "
          f"{r['ru_maxrss_mib']:.0f} MiB")
        fp = r.get("fresh_process", {})
        p("  peak RSS of one run in a fresh process: " + ", ".join(
            f"{e} {v['peak_rss_mib']:.0f} MiB (+{v['run_rise_mib']:.0f} MiB for the run)"
            for e, v in fp.items() if "peak_rss_mib" in v))
        p(f"{rr['runs']} runs of {rr['stop_time']:g} s: RSS "
          + " ".join(f"{i}:{v:.1f}" for i, v in rr["rss_mib"])
          + f" MiB; slope {rr['slope_kib_per_run']:.2f} KiB/run; temp entries left "
            f"{rr['temp_entries_left']}; open fds {rr['open_fds'][0]} -> {rr['open_fds'][1]}; "
            f"FMU binaries mapped {rr['mapped_fmu_binaries'][0]} -> "
            f"{rr['mapped_fmu_binaries'][1]}")
    ct = report.get("contained")
    if ct:
        p(f"\nContained runs ({ct['stop_time']:g} s simulated, median of {ct['runs']}, "
          "alternated)")
        p(f"{'case':<14}{'in process s':>14}{'contained s':>13}{'ratio':>8}{'overhead':>10}")
        for name, e in ct["cases"].items():
            p(f"{name:<14}{e['in_process_s']:>14.3f}{e['contained_s']:>13.3f}"
              f"{e['ratio']:>8.3f}{e['overhead_pct']:>9.1f}%")
        p("(-csv: in process then write_csv at the end, as before, against the contained run "
          "streaming its CSV as it goes)")
    p("\nTargets")
    for t in report["targets"]:
        mark = {True: "met", False: "MISSED", None: "n/a"}[t["met"]]
        p(f"  {mark:<7}{t['target']}: {_fmt(t['value'])} {t['unit']} (goal {t['goal']})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="benchmarks/run.py", description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file")
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes (0.2 s scenario, one run each): a smoke test")
    parser.add_argument("--repeat", type=int, help="runs per engine (median); default 5")
    parser.add_argument("--external-repeat", type=int,
                        help="runs of fmpy.simulate_ssp and libcosim; default 3")
    parser.add_argument("--stop-time", type=float, help="simulated time of the scenario")
    parser.add_argument("--skip", action="append", default=[], choices=["fmpy", "libcosim"],
                        help="leave out an external engine")
    parser.add_argument("--only", action="append", choices=SECTIONS,
                        help="run only these sections (default: all; the JSON then lacks the "
                             "others)")
    args = parser.parse_args(argv)
    cfg = dict(QUICK if args.quick else FULL)
    if args.repeat:
        cfg["repeat"] = args.repeat
    if args.external_repeat:
        cfg["external_repeat"] = args.external_repeat
    if args.stop_time:
        cfg["stop"] = args.stop_time

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="auvcosim_bench_") as tmp:
        tmp = Path(tmp)
        _progress("building the FMUs and packing the archive")
        fmus = build_fmus(tmp / "fmus", REPO / "fmu_src")
        ssp = pack(tmp / "AUVUnfalsified.ssp", fmu_dir=fmus["AuvPlant"].parent,
                   system=REPO / "ssp")
        report = {"meta": {"command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
                           "quick": args.quick, "config": cfg, "cpus": os.cpu_count(),
                           "platform": platform.platform(), "versions": _versions(),
                           "git": _git(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}}
        only = set(args.only or SECTIONS)
        if "scenario" in only:
            report["scenario"] = bench_scenario(ssp, cfg, set(args.skip))
        reference = simulate(ssp, RunOptions(engine="native", stop_time=cfg["stop"])).data
        if "fmu_step" in only:
            report["fmu_step"] = bench_fmu_step(ssp, reference, cfg)
        if "supervisor_scaling" in only:
            report["supervisor_scaling"] = bench_supervisor(ssp, reference, cfg)
        if "memory" in only:
            report["memory"] = bench_memory(ssp, cfg, tmp)
        if "contained" in only:
            report["contained"] = bench_contained(ssp, cfg, tmp)
    report["targets"] = targets(report)
    report["meta"]["benchmark_wall_s"] = time.perf_counter() - t_start
    print_table(report)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
        print(f"\nwrote {args.json}")
    return 0


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(type(obj).__name__)


if __name__ == "__main__":
    sys.exit(main())
