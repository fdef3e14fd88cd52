"""The closed loop's variants (one archive, several SSDs at its root): every variant runs in our
master on both engines and in libcosim, and they agree; the CLI and the Python API pick them."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_bad_input

from auvcosim.cli import main
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER
from auvcosim.model.variables import INTERFACES, PLANT
from auvcosim.scenarios.catalogue import PAYLOAD, VARIANTS, available
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp import load_system, variants
from auvcosim.ssp.pack import pack

REPO = Path(__file__).resolve().parents[2]
AVAILABLE = sorted(available())
STOP = 0.3
#: The payload variants change the plant at 10 s; within the short horizon of the agreement test
#: they change at this time instead (inside a 1 ms step: the step is integrated in two pieces),
#: set the same way in our master (``--set``) and in the unpacked SSV that libcosim reads.
CHANGE_EARLY = 0.1505


def _settings(variant: str) -> list[str]:
    return [f"plant.change_time={CHANGE_EARLY}"] if variant.startswith("payload") else []


@pytest.fixture(scope="module")
def archive(built_fmus, tmp_path_factory) -> Path:
    return pack(tmp_path_factory.mktemp("ssp") / "AUVUnfalsified.ssp",
                fmu_dir=built_fmus["AuvPlant"].parent, system=REPO / "ssp")


@pytest.fixture(scope="module")
def unpacked(archive, tmp_path_factory) -> Path:
    """The archive extracted: libcosim runs a variant as ``<folder>/<variant>.ssd``."""
    folder = tmp_path_factory.mktemp("unpacked")
    with zipfile.ZipFile(archive) as z:
        z.extractall(folder)
    ssv = folder / "resources" / "plant_payload.ssv"
    text = ssv.read_text()
    old = f'<ssv:Parameter name="change_time">\n      <ssv:Real value="{PAYLOAD["change_time"]}" />'
    assert text.count(old) == 1
    ssv.write_text(text.replace(old, old.replace(str(PAYLOAD["change_time"]), str(CHANGE_EARLY))))
    return folder


def test_the_archive_holds_every_variant_at_its_root(archive):
    assert variants(archive) == AVAILABLE
    assert "nominal" in AVAILABLE and "waves_baseline" in AVAILABLE and len(AVAILABLE) == 12
    assert {"payload", "payload_baseline"} <= set(AVAILABLE)
    with zipfile.ZipFile(archive) as z:
        roots = {n for n in z.namelist() if "/" not in n}
    assert roots == {VARIANTS[v].file for v in AVAILABLE}


def test_variants_compose_the_scenario_and_the_controller(archive):
    for name in AVAILABLE:
        spec = load_system(archive, name)
        try:
            models = {c.model for c in spec.components.values()}
            assert spec.variant == name
            assert ("AdaptiveController" in models) == name.endswith("_baseline")
            assert ("UnfalsifiedSupervisor" in models) != name.endswith("_baseline")
            assert ("Environment" in models) == name.startswith(("current", "waves"))
            assert ("Sensor" in models) == name.startswith("noise")
            plant = spec.components["plant"].parameters
            assert (plant["T_max_y"] > 0) == name.startswith("saturation")
            assert (plant["change_time"] >= 0) == name.startswith("payload")
        finally:
            spec.close()
    nominal = load_system(archive)
    assert set(nominal.components) == {"plant", "supervisor", "trajectory"}  # the paper's loop
    nominal.close()


def _columns(spec) -> list[str]:
    """Every Real output of every component."""
    return [f"{n}.{v.name}" for n, c in spec.components.items()
            for v in INTERFACES[c.model].outputs if v.type == "Real"]


@pytest.mark.slow
@pytest.mark.parametrize("variant", AVAILABLE)
def test_every_variant_agrees_in_our_master_on_both_engines_and_in_libcosim(
        variant, archive, unpacked):
    """Our Jacobi run of the archive's variant against libcosim running the unpacked
    ``<variant>.ssd``: every output of every component to 1e-9 (forces: 1e-9 relative);
    the FMI and native engines (Gauss-Seidel) to 1e-9 (the FMUs run the cores)."""
    pytest.importorskip("libcosimpy")
    from auvcosim.cosim.libcosim import run_columns

    settings = _settings(variant)
    jacobi = simulate(archive, RunOptions(engine="fmi", algorithm="jacobi", stop_time=STOP,
                                          variant=variant, settings=settings))
    spec = load_system(unpacked, variant)
    columns = _columns(spec)
    lc = run_columns(unpacked / VARIANTS[variant].file, STOP, columns)
    for col in columns:
        steps, _, values = lc[col]
        np.testing.assert_array_equal(steps, np.arange(len(jacobi.data)))
        scale = 1e-9 * max(1.0, float(np.max(np.abs(values))))
        np.testing.assert_allclose(jacobi[col], values, rtol=0, atol=scale, err_msg=col)
    native = simulate(archive, RunOptions(engine="native", stop_time=STOP, variant=variant,
                                          settings=settings))
    fmi = simulate(archive, RunOptions(engine="fmi", stop_time=STOP, variant=variant,
                                       settings=settings))
    assert native.names == fmi.names
    for col in columns:
        scale = 1e-9 * max(1.0, float(np.max(np.abs(native[col]))))
        np.testing.assert_allclose(fmi[col], native[col], rtol=0, atol=scale, err_msg=col)
    if not variant.startswith("nominal"):  # not the nominal loop under another name
        base = simulate(archive, RunOptions(
            engine="native", stop_time=STOP,
            variant="nominal_baseline" if "baseline" in variant else "nominal"))
        assert any(np.max(np.abs(native[c] - base[c])) > 1e-9
                   for c in [f"plant.{n}" for n in PLANT.output_names])


@pytest.mark.slow
def test_libcosim_runs_the_default_variant_of_a_multi_ssd_archive(archive):
    """libcosim reads only SystemStructure.ssd from an .ssp (SSP 1.0: a tool without variants
    ignores the other SSDs): the nominal loop."""
    pytest.importorskip("libcosimpy")
    from auvcosim.cosim.libcosim import run

    result = run(archive, 0.01, None)
    assert {c.split(".")[0] for c in result.columns} == {"plant", "supervisor", "trajectory"}


def test_cli_simulate_picks_a_variant_and_the_summary_its_controller(archive, tmp_path, capsys):
    out, summ = tmp_path / "r.csv", tmp_path / "s.json"
    rc = main(["simulate", str(archive), "--variant", "waves_baseline", "--engine", "native",
               "--stop-time", "0.2", "--output-file", str(out), "--summary", str(summ),
               "--quiet"])
    assert rc == 0, capsys.readouterr().err
    header = out.read_text().splitlines()[0].split(",")
    assert "environment.TEx" in header and "controller.Tx" in header
    assert not any(h.startswith("supervisor.") for h in header)
    s = json.loads(summ.read_text())
    assert s["variant"] == "waves_baseline" and s["selected"] is None and s["n_switches"] == 0
    assert s["peak_force"]["x"] > 0 and set(s["estimates"]) == {"M11", "D11", "M22", "D22",
                                                               "M33", "D33", "M44", "D44"}


def test_cli_variants_lists_them(archive, capsys):
    assert main(["variants", str(archive)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split(":")[0] for ln in lines] == AVAILABLE
    assert any("environment (Environment)" in ln for ln in lines)


@pytest.mark.parametrize("system", ["archive", "folder", "ssd"])
def test_a_variant_is_found_in_an_archive_a_folder_or_beside_an_ssd(system, archive):
    target = {"archive": archive, "folder": REPO / "ssp",
              "ssd": REPO / "ssp" / "SystemStructure.ssd"}[system]
    spec = load_system(target, "noise")
    try:
        assert spec.variant == "noise" and "sensor" in spec.components
    finally:
        spec.close()


def test_an_unknown_variant_is_bad_input_naming_what_there_is(archive, capsys):
    rc = main(["simulate", str(archive), "--variant", "storm", "--quiet"])
    err = assert_bad_input(rc, capsys, "no variant 'storm'")
    assert "waves" in err and "nominal" in err


def test_the_payload_variant_binds_the_plant_s_change_parameters():
    """The payload variants bind ``change_time`` and ``M11_after .. D44_after`` (no longer
    waiting for them): a 10 kg payload taken on at 10 s, inside the bounds of Tables 1 and 2,
    the damping unchanged; the nominal plant never changes."""
    assert not VARIANTS["payload"].missing and (REPO / "ssp" / "payload.ssd").exists()
    for name in ("payload", "payload_baseline"):
        spec = load_system(REPO / "ssp", name)
        try:
            plant = spec.components["plant"].parameters
        finally:
            spec.close()
        assert plant["change_time"] == 10.0
        for p in PARAMETER_ORDER:
            added = {"M11": 10.0, "M22": 10.0, "M33": 10.0, "M44": 10.0 * 0.5 ** 2}.get(p, 0.0)
            assert plant[f"{p}_after"] == pytest.approx(NOMINAL[p] + added, rel=1e-15)
            assert BOUNDS[p][0] <= plant[f"{p}_after"] <= BOUNDS[p][1]
    nominal = load_system(REPO / "ssp")
    try:
        assert nominal.components["plant"].parameters["change_time"] < 0
    finally:
        nominal.close()


@pytest.mark.slow
def test_the_payload_variant_changes_the_plant_at_ten_seconds():
    """Until 10 s the payload run is the nominal run bit for bit; from the step ending after
    10 s on the plant moves differently (its acceleration is the heavier plant's)."""
    stop = 10.1
    runs = [simulate(REPO / "ssp", RunOptions(engine="native", stop_time=stop, variant=v))
            for v in ("nominal", "payload")]
    t = runs[0]["time"]
    before, after = t <= 10.0 + 1e-12, t > 10.0 + 1e-12
    for col in ("plant.x", "plant.x_ddot", "supervisor.Tx"):
        np.testing.assert_array_equal(runs[1][col][before], runs[0][col][before])
    assert np.all(runs[1]["plant.x_ddot"][after][:1] != runs[0]["plant.x_ddot"][after][:1])


def test_the_docs_have_a_generated_table_of_every_fmu():
    """The variable tables of the documentation are generated from the variable tables (a
    mkdocs hook, docs/hooks.py); the FMU page asks for one of every FMU, so none can be left
    out. tests/cli/test_docs.py checks that the built page names every variable."""
    page = (REPO / "docs" / "fmus.md").read_text()
    for model in INTERFACES:
        assert f"<!-- generated: variables {model} -->" in page, model
