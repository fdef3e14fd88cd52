"""The packaged data and the extras, seen from the command line.

Every test runs in an empty folder (conftest), so a command that looked for ``ssp`` in the
current folder would fail here: with no SYSTEM they use the packaged one. A command whose
extra is missing (simulated: ``importlib.util.find_spec`` answers None for its modules) is
refused with one line naming the extra, exit 2, and nothing written.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from conftest import REPO, assert_bad_input

from auvcosim import packaged
from auvcosim.cli import main
from auvcosim.results.summary import read_csv
from auvcosim.scenarios.catalogue import DEFAULT_FILE, NOMINAL_VARIANT
from auvcosim.simulation import RunOptions, simulate


def test_the_packaged_data_is_the_checkouts_top_level_folders():
    """In a checkout the package reads ``fmu_src/`` and ``ssp/`` at the top (a wheel carries
    copies: tests/export/test_package.py)."""
    assert packaged.system() == REPO / "ssp"
    assert packaged.fmu_sources() == REPO / "fmu_src"
    assert (packaged.c_sources() / "fmi2.c").is_file()
    assert packaged.bank_study_spec().is_file()
    with pytest.raises(ValueError, match="not package data"):
        packaged.data_folder("tests")


def test_variants_with_no_system_lists_the_packaged_variants(capsys):
    assert main(["variants"]) == 0
    listed = [line.split(":")[0] for line in capsys.readouterr().out.splitlines()]
    assert sorted(listed) == sorted(NOMINAL_VARIANT if p.name == DEFAULT_FILE else p.stem
                                    for p in (REPO / "ssp").glob("*.ssd"))


def test_simulate_with_no_system_runs_the_packaged_one(tmp_path, capsys):
    out = tmp_path / "r.csv"
    assert main(["simulate", "--engine", "native", "--stop-time", "0.3", "--quiet",
                 "--output-file", str(out)]) == 0
    ref = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=0.3)).data
    got = read_csv(out)
    for name in ("plant.x", "plant.y", "supervisor.Tx"):
        assert list(got[name]) == list(ref[name]), name


def test_pack_with_no_system_packs_the_packaged_one(built_fmus, tmp_path, capsys):
    import zipfile

    out = tmp_path / "a.ssp"
    assert main(["pack", "--fmu-dir", str(built_fmus["AuvPlant"].parent), "--out",
                 str(out)]) == 0
    names = zipfile.ZipFile(out).namelist()
    assert {p.name for p in (REPO / "ssp").glob("*.ssd")} <= set(names)


def test_verify_with_no_system_verifies_the_packaged_one(tmp_path, capsys):
    assert main(["verify", "--stop-time", "1", "--output-dir", str(tmp_path / "v")]) == 0
    report = json.loads((tmp_path / "v" / "verification.json").read_text())
    assert report["exit_code"] == 0


def _without(monkeypatch, *modules: str) -> None:
    real = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        return None if name in modules else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


@pytest.mark.parametrize("args, modules, extra", [
    (["build-fmus", "--kind", "c", "--out", "fmus"], ("ziglang",), "c"),
    (["build-fmus", "--out", "fmus"], ("ziglang",), "c"),
    (["campaign", "{spec}", "--output-dir", "out"], ("pyarrow",), "campaign"),
    (["campaign", "{spec}", "--output-dir", "out", "--workers", "1"], ("distributed",),
     "campaign"),
    (["study", "--quick", "--output-dir", "out"], ("distributed", "pyarrow"), "campaign"),
    (["reproduce", "--bank-study", "--output-dir", "out"], ("pyarrow",), "campaign"),
])
def test_a_missing_extra_is_named_in_one_line_and_nothing_is_written(args, modules, extra,
                                                                     monkeypatch, capsys):
    spec = REPO / "ssp" / "campaigns" / "bank_study.toml"
    _without(monkeypatch, *modules)
    rc = main([a.format(spec=spec) for a in args])
    err = assert_bad_input(rc, capsys, f"pip install 'auvcosim[{extra}]'")
    assert all(m in err for m in modules), err
    assert list(Path.cwd().iterdir()) == []


def test_python_fmus_need_no_extra(monkeypatch, capsys):
    _without(monkeypatch, "ziglang", "distributed", "pyarrow")
    assert main(["build-fmus", "--kind", "python", "--out", "fmus"]) == 0
    assert sorted(p.name for p in Path("fmus").iterdir()) == sorted(
        f"{m}.fmu" for m in ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory",
                             "Environment", "Sensor", "AdaptiveController"))


@pytest.mark.parametrize("args, match", [
    (["build-fmus", "--kind", "python", "--platform", "win64"], "C FMUs only"),
    (["build-fmus", "--source-dir", "/nonexistent/fmu_src"], "/nonexistent/fmu_src"),
])
def test_build_fmus_refuses_bad_options(args, match, capsys):
    assert_bad_input(main(args), capsys, match)
    assert list(Path.cwd().iterdir()) == []


def test_the_cli_choices_are_the_builders():
    from auvcosim.cli import build_parser
    from auvcosim.export import KINDS
    from auvcosim.export.c import PLATFORMS

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    build = sub.choices["build-fmus"]
    choices = {a.dest: tuple(a.choices) for a in build._actions if a.choices}
    assert choices == {"kind": KINDS, "platform": tuple(PLATFORMS)}
