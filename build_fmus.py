"""Build the FMUs: ``python build_fmus.py [--kind python|c|all] [--out build/fmus]``.

``--kind all`` (the default) puts the pythonfmu FMUs into ``--out`` (``build/fmus``) and the C
FMUs into the sibling ``<out>-c`` (``build/fmus-c``); ``--kind c`` puts the C FMUs into
``--out`` itself (default ``build/fmus-c``).

Thin on purpose: the build lives in :mod:`auvcosim.export`; this script only points it at the
``fmu_src/`` folder next to it. Exit code 0 on success, 2 on a broken source.
"""

import sys
from pathlib import Path

from auvcosim.export import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], source_dir=Path(__file__).resolve().parent / "fmu_src"))
