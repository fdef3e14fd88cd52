"""Release metadata: the version is defined once (``auvcosim.model.__version__``); the package
metadata reads it there, and the citation file and the changelog's top entry must agree."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from auvcosim import __version__

REPO = Path(__file__).resolve().parents[2]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def test_the_version_is_read_from_one_place():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "auvcosim.model.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", __version__)


def test_the_citation_file_cites_this_version_and_the_paper():
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == __version__
    paper = cff["preferred-citation"]
    assert paper["title"].startswith("Data-Driven Approach for Parameter Estimation")
    assert [a["family-names"] for a in paper["authors"]] == ["Rasul", "Mukherjee"]


def test_the_changelog_starts_with_this_version():
    text = (REPO / "CHANGELOG.md").read_text()
    first = re.search(r"^## \[([^\]]+)\]", text, re.MULTILINE)
    assert first is not None and first.group(1) == __version__


def test_the_release_metadata_is_complete():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["authors"]
    assert {"Homepage", "Source", "Issues", "Changelog"} <= set(project["urls"])
    assert any(c.startswith("Programming Language :: Python :: 3.") for c in
               project["classifiers"])
    extras = project["optional-dependencies"]
    assert extras["c"] == ["ziglang>=0.11"]
    assert sorted(re.split("[<>=\\[]", r)[0] for r in extras["campaign"]) == ["dask", "pyarrow"]
    assert extras["all"] == ["auvcosim[c,campaign]"]
    heavy = [r for r in project["dependencies"] if re.match("(ziglang|dask|pyarrow)", r)]
    assert not heavy, heavy
