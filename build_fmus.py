"""Build the FMUs: ``python build_fmus.py [--kind python|c|all] [--platform ...] [--out DIR]``.

A thin wrapper of ``auvcosim build-fmus`` (see ``auvcosim build-fmus --help``) that builds from
the ``fmu_src/`` folder next to it (unless ``--source-dir`` is given). ``--kind all`` (the
default) puts the pythonfmu FMUs into ``--out`` (``build/fmus``) and the C FMUs into the
sibling ``<out>-c`` (``build/fmus-c``). Exit code 0 on success, 2 on a broken source.
"""

import sys
from pathlib import Path

from auvcosim.cli import main

if __name__ == "__main__":
    argv = sys.argv[1:]
    if not any(a == "--source-dir" or a.startswith("--source-dir=") for a in argv):
        argv += ["--source-dir", str(Path(__file__).resolve().parent / "fmu_src")]
    sys.exit(main(["build-fmus", *argv]))
