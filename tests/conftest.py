"""Shared fixtures.

``built_fmus``
    The three FMUs, built once per test session into a temporary folder by
    :func:`auvcosim.build.build_fmus` (what ``python build_fmus.py`` runs) from this checkout's
    ``fmu_src/``. A dict model name -> ``Path`` of the ``.fmu``::

        def test_something(built_fmus):
            plant = built_fmus["AuvPlant"]            # also "UnfalsifiedSupervisor",
            ...                                       # "ReferenceTrajectory"

    The files are shared by every test of the session: read them, copy them, extract them,
    but do not modify or delete them. Building takes well under a second.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """Model name -> path of the freshly built FMU (see the module docstring)."""
    from auvcosim.build import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"), REPO / "fmu_src")
