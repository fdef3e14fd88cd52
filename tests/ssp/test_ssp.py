"""The SSP files against the SSP 1.0 XML schema, and ``auvcosim pack``."""

import importlib.util
import shutil
import zipfile
from pathlib import Path

import pytest
from lxml import etree

from auvcosim.cli import main
from auvcosim.scenarios.catalogue import PARAMETER_SETS, available
from auvcosim.ssp import load_system, write_system_folder
from auvcosim.ssp.pack import pack

REPO = Path(__file__).resolve().parents[2]
SCHEMA_DIR = Path(next(iter(importlib.util.find_spec("fmpy").submodule_search_locations))) \
    / "ssp" / "schema"


def _schema(name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(SCHEMA_DIR / name)))


def _assert_valid(schema: etree.XMLSchema, doc) -> None:
    assert schema.validate(doc), [f"{e.line}: {e.message}" for e in schema.error_log]


def test_written_files_are_valid_ssp_1_0(tmp_path):
    """Checked with lxml directly against the normative schema (not through our loader): every
    variant's SSD at the root and every parameter set."""
    write_system_folder(tmp_path)
    ssds = sorted(tmp_path.glob("*.ssd"))
    assert {p.name for p in ssds} == {v.file for v in available().values()}
    assert "SystemStructure.ssd" in {p.name for p in ssds} and len(ssds) >= 10
    names = set()
    for ssd in ssds:
        doc = etree.parse(str(ssd))
        _assert_valid(_schema("SystemStructureDescription.xsd"), doc)
        names.add(doc.getroot().get("name"))
    assert len(names) == len(ssds)  # SSP: the root SSDs' names are unique
    ssvs = sorted((tmp_path / "resources").glob("*.ssv"))
    assert {p.name for p in ssvs} == {f for f, s in PARAMETER_SETS.items() if not s.missing}
    for ssv in ssvs:
        _assert_valid(_schema("SystemStructureParameterValues.xsd"), etree.parse(str(ssv)))


def test_ssd_uses_the_literal_prefixes_libcosim_reads():
    """libcosim parses the SSD with boost::property_tree, which matches element names with
    their prefixes (``ssd:Component``, ``osp:StepSizeHint``), not namespaces."""
    text = (REPO / "ssp" / "SystemStructure.ssd").read_text()
    for tag in ("<ssd:SystemStructureDescription", "<ssd:Component", "<ssd:Connector ",
                "<ssc:Real", "<ssd:ParameterBinding ", '<ssc:Annotation type="com.opensim',
                "<osp:StepSizeHint value=", "<osp:FixedStepAlgorithm baseStepSize="):
        assert tag in text, tag


def test_pack_lays_out_the_archive_as_ssp_says(built_fmus, tmp_path):
    out = pack(tmp_path / "out" / "AUV.ssp", fmu_dir=next(iter(built_fmus.values())).parent,
               system=REPO / "ssp")
    assert out == tmp_path / "out" / "AUV.ssp"
    with zipfile.ZipFile(out) as z:
        names = set(z.namelist())
        assert "SystemStructure.ssd" in names
        spec = load_system(REPO / "ssp")
        for comp in spec.components.values():
            assert comp.source in names  # resources/<Model>.fmu, where the SSD says
            assert z.read(comp.source) == built_fmus[comp.model].read_bytes()
        for ssv in (REPO / "ssp" / "resources").glob("*.ssv"):
            assert z.read(f"resources/{ssv.name}") == ssv.read_bytes()
        sources = set()
        for ssd in (REPO / "ssp").glob("*.ssd"):  # every variant, at the root
            assert z.read(ssd.name) == ssd.read_bytes()
            variant = load_system(ssd)
            sources |= {c.source for c in variant.components.values()}
        assert sources == {f"resources/{m}.fmu" for m in built_fmus}
        assert names == {p.name for p in (REPO / "ssp").glob("*.ssd")} \
            | {f"resources/{p.name}" for p in (REPO / "ssp" / "resources").glob("*.ssv")} \
            | sources
        _assert_valid(_schema("SystemStructureDescription.xsd"),
                      etree.fromstring(z.read("SystemStructure.ssd")))
    packed = load_system(out)
    try:
        assert packed.connections == spec.connections
        assert {n: c.parameters for n, c in packed.components.items()} == \
            {n: c.parameters for n, c in spec.components.items()}
        assert packed.base_step == spec.base_step and packed.stop_time == spec.stop_time
    finally:
        packed._tmp.cleanup()


def test_cli_pack_missing_fmu_names_the_file(tmp_path, capsys):
    (tmp_path / "fmus").mkdir()
    out = tmp_path / "AUV.ssp"
    rc = main(["pack", "--out", str(out), "--fmu-dir", str(tmp_path / "fmus"),
               "--system", str(REPO / "ssp")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "FMU not found" in err and "AuvPlant.fmu" in err
    assert not out.exists()


def _system_copy(tmp_path: Path) -> Path:
    folder = tmp_path / "ssp"
    shutil.copytree(REPO / "ssp", folder)
    return folder


def _pack(tmp_path, system, fmu_dir, capsys) -> tuple[int, str]:
    rc = main(["pack", "--out", str(tmp_path / "x.ssp"), "--fmu-dir", str(fmu_dir),
               "--system", str(system)])
    return rc, capsys.readouterr().err.strip()


def test_cli_pack_rejects_a_schema_invalid_ssd(built_fmus, tmp_path, capsys):
    system = _system_copy(tmp_path)
    ssd = system / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('kind="output"', 'kind="outlet"', 1))
    rc, err = _pack(tmp_path, system, built_fmus["AuvPlant"].parent, capsys)
    assert rc == 2 and len(err.splitlines()) == 1
    assert "SystemStructure.ssd" in err and "schema" in err and "outlet" in err


def test_cli_pack_rejects_a_malformed_ssv(built_fmus, tmp_path, capsys):
    system = _system_copy(tmp_path)
    (system / "resources" / "supervisor_paper_cost.ssv").write_text("<ssv:ParameterSet>")
    rc, err = _pack(tmp_path, system, built_fmus["AuvPlant"].parent, capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and "supervisor_paper_cost.ssv" in err


def test_cli_pack_rejects_an_fmu_that_does_not_match_the_ssd(built_fmus, tmp_path, capsys):
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for p in built_fmus.values():
        shutil.copy(p, fmus / p.name)
    shutil.copy(built_fmus["UnfalsifiedSupervisor"], fmus / "AuvPlant.fmu")
    rc, err = _pack(tmp_path, REPO / "ssp", fmus, capsys)
    assert rc == 2 and len(err.splitlines()) == 1
    assert "plant" in err and "AuvPlant.fmu" in err and "connector" in err


def test_cli_pack_rejects_a_missing_system(tmp_path, capsys):
    rc, err = _pack(tmp_path, tmp_path / "nowhere", tmp_path, capsys)
    assert rc == 2 and "nowhere" in err


def test_pack_out_must_be_an_ssp(built_fmus, tmp_path, capsys):
    rc = main(["pack", "--out", str(tmp_path / "x.zip"), "--fmu-dir",
               str(built_fmus["AuvPlant"].parent)])
    assert rc == 2 and ".ssp" in capsys.readouterr().err


@pytest.mark.parametrize("broken", ["<ssd:SystemStructureDescription", ""])
def test_loading_a_malformed_ssd_is_bad_input(broken, tmp_path, capsys):
    system = _system_copy(tmp_path)
    (system / "SystemStructure.ssd").write_text(broken)
    rc = main(["simulate", str(system), "--engine", "native", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "SystemStructure.ssd" in err


def test_an_ssp_that_is_not_a_zip_is_bad_input(tmp_path, capsys):
    (tmp_path / "x.ssp").write_text("no zip")
    assert main(["simulate", str(tmp_path / "x.ssp"), "--quiet"]) == 2
    assert "x.ssp" in capsys.readouterr().err
