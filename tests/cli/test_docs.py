"""The documentation: the site builds with no warning, its generated pages hold what the code
declares, and the README stays a door (at most 200 lines, its links resolve)."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("material") is None:
        pytest.skip("mkdocs-material is not installed (pip install -e '.[docs]'): the site "
                    "is not built")
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1",
               PYTHONPATH=f"{REPO / 'src'}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(out), "--config-file", str(REPO / "mkdocs.yml")],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("WARNING")]
    assert not warnings, warnings
    return out


@pytest.mark.slow
def test_variable_tables_hold_every_variable(site):
    from auvcosim.model.variables import INTERFACES

    page = (site / "fmus" / "index.html").read_text()
    for itf in INTERFACES.values():
        for v in itf.variables:
            assert f"<code>{v.name}</code>" in page, (itf.model, v.name)


@pytest.mark.slow
def test_cli_reference_holds_every_option(site):
    from auvcosim.cli import build_parser

    page = (site / "cli" / "index.html").read_text()
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    for name, p in sub.choices.items():
        assert f"auvcosim {name}" in page, name
        for action in p._actions:
            for flag in action.option_strings:
                if flag not in ("-h", "--help"):
                    assert f"<code>{flag}</code>" in page, (name, flag)


@pytest.mark.slow
def test_api_reference_is_generated(site):
    page = (site / "api-reference" / "index.html").read_text()
    for name in ("auvcosim.simulation.simulate", "auvcosim.errors.RunFailure",
                 "auvcosim.campaign.run", "auvcosim.study.run_study"):
        assert f'id="{name}"' in page, name


def test_readme_is_a_door():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    assert "make demo" in text and "make test" in text
    for target in re.findall(r"\]\(([^)#\s]+)", text):
        if not re.match(r"[a-z]+://", target):
            assert (REPO / target).exists(), target
