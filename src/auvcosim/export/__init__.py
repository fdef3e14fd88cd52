"""FMU builds: ``auvcosim build-fmus [--kind python|c|all] [--platform ...] [--out DIR]``
(:func:`build`; ``python build_fmus.py`` at the top of the repository is a thin wrapper of it).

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

import tempfile
from collections.abc import Sequence
from pathlib import Path

from ..errors import BuildError
from ..packaged import fmu_sources, require
from . import embed
from .c import DEFAULT_PLATFORMS, PLATFORMS, build_c_fmus
from .pythonfmu import build_fmu

__all__ = ["MODELS", "KINDS", "DEFAULT_OUT", "c_out_dir", "build_fmus", "build"]

#: The FMUs, by model name (= script stem in ``fmu_src/`` = class name = model identifier).
MODELS: tuple[str, ...] = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory",
                           "Environment", "Sensor", "AdaptiveController")

DEFAULT_OUT = Path("build") / "fmus"
#: Kinds of FMU ``auvcosim build-fmus --kind`` builds.
KINDS: tuple[str, ...] = ("python", "c", "all")


def build_fmus(out_dir: Path = DEFAULT_OUT, source_dir: Path | None = None,
               models: Sequence[str] = MODELS) -> dict[str, Path]:
    """Build the pythonfmu FMUs of ``models`` from ``source_dir/<Model>.py`` (default: the
    packaged ``fmu_src/``); returns model name -> FMU path."""
    source_dir = fmu_sources() if source_dir is None else Path(source_dir)
    with tempfile.TemporaryDirectory(prefix="auvcosim_model_") as tmp:
        embed.stage(Path(tmp))
        return {m: build_fmu(source_dir / f"{m}.py", out_dir, Path(tmp)) for m in models}


def c_out_dir(out: Path, kind: str) -> Path:
    """Where ``--kind c`` or ``all`` puts the C FMUs for ``--out out``: ``out`` itself for
    ``c``; the sibling ``<out>-c`` for ``all`` (``build/fmus`` -> ``build/fmus-c``)."""
    out = Path(out)
    return out if kind == "c" else out.with_name(out.name + "-c")


def build(kind: str = "all", out: Path | None = None, platforms: Sequence[str] | None = None,
          source_dir: Path | None = None) -> dict[tuple[str, str], Path]:
    """``auvcosim build-fmus``: build the FMUs of ``kind`` from ``source_dir`` (default: the
    packaged ``fmu_src/``); returns (kind, model) -> FMU path.

    ``python`` puts the pythonfmu FMUs into ``out`` (default ``build/fmus``); ``c`` the C FMUs,
    with binaries for ``platforms`` (default :data:`~auvcosim.export.c.DEFAULT_PLATFORMS`), into
    ``out`` (default ``build/fmus-c``); ``all`` both, the C FMUs into the sibling ``<out>-c``.
    A missing ``c`` extra or an unknown kind, platform or source folder is refused before
    anything is written; a source that does not build is refused naming its file (both
    :class:`~auvcosim.errors.InputError`).
    """
    if kind not in KINDS:
        raise BuildError(f"--kind {kind}: expected one of {', '.join(KINDS)}")
    if platforms and kind == "python":
        raise BuildError("--platform: applies to the C FMUs only (--kind c or all)")
    unknown = [p for p in platforms or () if p not in PLATFORMS]
    if unknown:
        raise BuildError(f"--platform {unknown[0]}: expected one of {', '.join(PLATFORMS)}")
    if kind != "python":
        require("c", "building the C FMUs")
    source = fmu_sources() if source_dir is None else Path(source_dir)
    if not source.is_dir():
        raise BuildError(f"--source-dir {source}: no such folder")
    out = Path(out) if out is not None else (c_out_dir(DEFAULT_OUT, "all") if kind == "c"
                                             else DEFAULT_OUT)
    built: dict[tuple[str, str], Path] = {}
    if kind in ("python", "all"):
        built.update({("python", m): p for m, p in build_fmus(out, source).items()})
    if kind in ("c", "all"):
        built.update({("c", m): p for m, p in build_c_fmus(
            c_out_dir(out, kind), platforms=tuple(platforms or DEFAULT_PLATFORMS),
            source_dir=source / "c").items()})
    return built
