"""The C loop in a C++ host with no Python: Vico's ``ecos`` command line (issue 10's note).

    python benchmarks/ecos.py [--ecos PATH] [--stop-time 2] [--json out.json]

``ecos`` ships in the ``ecospy`` wheel (PyPI) and needs the TBB runtime (Debian ``libtbb12``);
neither is a dependency of auvcosim, so this script is not part of ``make test``: it says so and
exits 0 where ``ecos`` is missing. It builds the C FMUs and packs the C loop
(``build_fmus.py --kind c``, ``auvcosim pack --fmu-dir``) into a temporary folder, runs the
``.ssp`` with ``env -i ecos simulate`` (no Python, no ``PYTHONPATH``, no preload) at 1 ms, and
compares its CSV with our master's Jacobi and Gauss-Seidel runs of the same archive: the largest
difference of each plant output (relative to the column's largest value; ecos writes 6
significant digits, so 5e-7 is agreement to its print precision), and the wall time of both.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
STEP = 1e-3


def find_ecos(given: str | None) -> Path | None:
    if given:
        return Path(given)
    on_path = shutil.which("ecos")
    if on_path:
        return Path(on_path)
    try:
        import ecospy  # type: ignore[import-not-found]
    except ImportError:
        return None
    exe = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if not exe.is_file():
        return None
    if not os.access(exe, os.X_OK):  # the wheel ships it without the execute bit
        try:
            exe.chmod(exe.stat().st_mode | 0o111)
        except OSError:
            return None
    return exe


def read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    """``component::variable[REAL]`` columns as ``component.variable`` arrays."""
    with path.open(newline="") as f:
        rows = [r for r in csv.reader(f) if r]
    header = [h.strip() for h in rows[0]]
    out: dict[str, list[float]] = {}
    for i, name in enumerate(header):
        key = name.split("[")[0].replace("::", ".")
        try:
            out[key] = [float(r[i]) for r in rows[1:]]
        except (ValueError, IndexError):
            continue
    return {k: np.asarray(v) for k, v in out.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ecos", help="the ecos executable (default: PATH, then ecospy's)")
    parser.add_argument("--stop-time", type=float, default=2.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    ecos = find_ecos(args.ecos)
    if ecos is None:
        print("ecos not found (pip install ecospy; it needs Debian's libtbb12): nothing run")
        return 0
    from auvcosim.export.c import build_c_fmus
    from auvcosim.simulation import RunOptions, simulate
    from auvcosim.ssp.pack import pack

    report: dict = {"ecos": str(ecos), "stop_time": args.stop_time, "step": STEP}
    with tempfile.TemporaryDirectory(prefix="auvcosim_ecos_") as tmp:
        tmp_path = Path(tmp)
        fmus = build_c_fmus(tmp_path / "fmus-c", platforms=("linux64",))
        ssp = pack(tmp_path / "loop-c.ssp", Path(next(iter(fmus.values()))).parent,
                   REPO / "ssp")
        run_dir = tmp_path / "ecos"
        run_dir.mkdir()
        t0 = time.perf_counter()
        proc = subprocess.run(["env", "-i", str(ecos), "simulate", "--path", str(ssp),
                               "--stopTime", repr(args.stop_time), "--stepSize", repr(STEP),
                               "--noParallel"], cwd=run_dir, capture_output=True, text=True,
                              timeout=600)
        report["ecos_wall_s"] = time.perf_counter() - t0
        report["ecos_returncode"] = proc.returncode
        if proc.returncode != 0:
            print(proc.stdout[-2000:], proc.stderr[-2000:], sep="\n")
            print(f"ecos failed (exit {proc.returncode})")
            return 1
        (result,) = run_dir.glob("*.csv")
        got = read_ecos_csv(result)
        report["rows"] = len(got["time"])
        for algorithm in ("jacobi", "gauss-seidel"):
            t0 = time.perf_counter()
            ours = simulate(ssp, RunOptions(algorithm=algorithm, stop_time=args.stop_time,
                                            base_step=STEP))
            wall = time.perf_counter() - t0
            n = min(len(ours.data), len(got["time"]))
            diffs = {}
            for name in ours.names:
                if name.startswith("plant.") and name in got:
                    scale = max(1.0, float(np.max(np.abs(ours[name][:n]))))
                    diffs[name] = float(np.max(np.abs(got[name][:n] - ours[name][:n]))) / scale
            report[algorithm] = {"wall_s": wall, "rows_compared": n,
                                 "time_grid_equal": bool(np.array_equal(got["time"][:n],
                                                                        ours["time"][:n])),
                                 "max_relative_difference": max(diffs.values()),
                                 "worst": max(diffs, key=diffs.__getitem__)}
    print(json.dumps(report, indent=2))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
