"""The one build step pyproject.toml cannot declare: the wheel's package data.

The FMU sources (``fmu_src/``) and the closed loop's system (``ssp/``) are kept once, at the top
of the repository. Building the wheel copies both into ``auvcosim/data/`` of the build folder,
where :mod:`auvcosim.packaged` reads them with ``importlib.resources``. An editable install
gets no copy: it reads them at the top of the checkout. Everything else is in pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA_FOLDERS = ("fmu_src", "ssp")


class BuildWithData(build_py):
    """``build_py``, then ``fmu_src/`` and ``ssp/`` copied into ``auvcosim/data/``."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        for name in DATA_FOLDERS:
            if not (ROOT / name).is_dir():
                raise FileNotFoundError(f"{ROOT / name}: missing (it is the wheel's package data)")
            target = Path(self.build_lib) / "auvcosim" / "data" / name
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(ROOT / name, target,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildWithData})
