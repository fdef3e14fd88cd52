"""FMU builds: ``python build_fmus.py [--kind python|c|all] [--out DIR]``.

* :mod:`~auvcosim.export.pythonfmu`: the pythonfmu FMUs (the reference kind), from ``fmu_src/``;
* :mod:`~auvcosim.export.c`: the C FMUs (any FMI host, Co-Simulation and, for the plant and the
  trajectory, Model Exchange), from ``fmu_src/c/``, with binaries for linux64, win64 and
  darwin64 (the zig toolchain of the ``ziglang`` package);
* :mod:`~auvcosim.export.embed`: the private, versioned copy of :mod:`auvcosim.model` they carry;
* :mod:`~auvcosim.export.model_description`: what pythonfmu's model description lacks, from the
  variable tables, and the content-derived guid.

Builds are reproducible: the same sources give byte-identical ``.fmu`` files.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from ..errors import BuildError
from . import embed
from .pythonfmu import build_fmu

__all__ = ["MODELS", "KINDS", "DEFAULT_OUT", "c_out_dir", "DEFAULT_SOURCE_DIR", "build_fmus",
           "main"]

#: The FMUs, by model name (= script stem in ``fmu_src/`` = class name = model identifier).
MODELS: tuple[str, ...] = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory",
                           "Environment", "Sensor", "AdaptiveController")

DEFAULT_OUT = Path("build") / "fmus"
#: Kinds of FMU ``build_fmus.py --kind`` builds.
KINDS: tuple[str, ...] = ("python", "c", "all")
#: ``fmu_src/`` of a source checkout (``build_fmus.py`` passes its own).
DEFAULT_SOURCE_DIR = Path(__file__).resolve().parents[3] / "fmu_src"


def build_fmus(out_dir: Path = DEFAULT_OUT, source_dir: Path = DEFAULT_SOURCE_DIR,
               models: Sequence[str] = MODELS) -> dict[str, Path]:
    """Build ``models`` from ``source_dir/<Model>.py``; returns model name -> FMU path."""
    source_dir = Path(source_dir)
    with tempfile.TemporaryDirectory(prefix="auvcosim_model_") as tmp:
        embed.stage(Path(tmp))
        return {m: build_fmu(source_dir / f"{m}.py", out_dir, Path(tmp)) for m in models}


def c_out_dir(out: Path, kind: str) -> Path:
    """Where ``--kind c`` or ``all`` puts the C FMUs for ``--out out``: ``out`` itself for
    ``c``; the sibling ``<out>-c`` for ``all`` (``build/fmus`` -> ``build/fmus-c``)."""
    out = Path(out)
    return out if kind == "c" else out.with_name(out.name + "-c")


def main(argv: Sequence[str] | None = None, source_dir: Path = DEFAULT_SOURCE_DIR) -> int:
    """``build_fmus.py [--kind python|c|all] [--out DIR]``: 0 on success, 2 on a broken source
    (one-line message)."""
    parser = argparse.ArgumentParser(
        prog="build_fmus.py",
        description=f"Build the FMUs {', '.join(MODELS)}: the pythonfmu kind (needs Python and "
                    "numpy in the host) and/or the C kind (any FMI host; linux64, win64, "
                    "darwin64 binaries and sources).")
    parser.add_argument("--kind", choices=KINDS, default="all",
                        help="python: the pythonfmu FMUs into DIR (default build/fmus); c: the "
                             "C FMUs into DIR (default build/fmus-c); all (default): the "
                             "pythonfmu FMUs into DIR and the C FMUs into DIR-c (default "
                             "build/fmus and build/fmus-c)")
    parser.add_argument("--out", type=Path, default=None,
                        help=f"output folder (default {DEFAULT_OUT}, or {DEFAULT_OUT}-c for "
                             "--kind c)")
    args = parser.parse_args(argv)
    out = args.out if args.out is not None else (
        c_out_dir(DEFAULT_OUT, "all") if args.kind == "c" else DEFAULT_OUT)
    try:
        built = {}
        if args.kind in ("python", "all"):
            built.update({("python", m): p for m, p in build_fmus(out, source_dir).items()})
        if args.kind in ("c", "all"):
            from .c import build_c_fmus

            built.update({("c", m): p for m, p in build_c_fmus(
                c_out_dir(out, args.kind), source_dir=Path(source_dir) / "c").items()})
    except BuildError as exc:
        print(f"build_fmus.py: error: {exc}", file=sys.stderr)
        return 2
    for path in built.values():
        print(path)
    return 0
