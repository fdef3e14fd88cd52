"""FMU builds: ``python build_fmus.py [--out DIR]``.

* :mod:`~auvcosim.build.pythonfmu`: the pythonfmu FMUs (the reference kind), from ``fmu_src/``;
* :mod:`~auvcosim.build.embed`: the private, versioned copy of :mod:`auvcosim.model` they carry;
* :mod:`~auvcosim.build.model_description`: what pythonfmu's model description lacks, from the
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

__all__ = ["MODELS", "DEFAULT_OUT", "DEFAULT_SOURCE_DIR", "build_fmus", "main"]

#: The FMUs, by model name (= script stem in ``fmu_src/`` = class name = model identifier).
MODELS: tuple[str, ...] = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory",
                           "Environment", "Sensor", "AdaptiveController")

DEFAULT_OUT = Path("build") / "fmus"
#: ``fmu_src/`` of a source checkout (``build_fmus.py`` passes its own).
DEFAULT_SOURCE_DIR = Path(__file__).resolve().parents[3] / "fmu_src"


def build_fmus(out_dir: Path = DEFAULT_OUT, source_dir: Path = DEFAULT_SOURCE_DIR,
               models: Sequence[str] = MODELS) -> dict[str, Path]:
    """Build ``models`` from ``source_dir/<Model>.py``; returns model name -> FMU path."""
    source_dir = Path(source_dir)
    with tempfile.TemporaryDirectory(prefix="auvcosim_model_") as tmp:
        embed.stage(Path(tmp))
        return {m: build_fmu(source_dir / f"{m}.py", out_dir, Path(tmp)) for m in models}


def main(argv: Sequence[str] | None = None, source_dir: Path = DEFAULT_SOURCE_DIR) -> int:
    """``build_fmus.py [--out DIR]``: 0 on success, 2 on a broken source (one-line message)."""
    parser = argparse.ArgumentParser(
        prog="build_fmus.py",
        description=f"Build the FMUs {', '.join(MODELS)}.")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output folder (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    try:
        built = build_fmus(args.out, source_dir)
    except BuildError as exc:
        print(f"build_fmus.py: error: {exc}", file=sys.stderr)
        return 2
    for path in built.values():
        print(path)
    return 0
