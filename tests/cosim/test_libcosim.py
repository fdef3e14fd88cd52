"""libcosim (the Open Simulation Platform's engine, through libcosimpy) as an independent second
master: it loads the packed ``.ssp`` on its own (SSD, ParameterBindings, OSP step-size
annotations, FMUs) and must agree with our ``jacobi`` run, which is meant to be its algorithm."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from auvcosim.model.variables import PLANT
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp import write_ssd
from auvcosim.ssp.pack import pack

pytest.importorskip("libcosimpy")

from auvcosim.cosim.libcosim import run_columns as run_libcosim  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
# the plant's state outputs (to 1e-9) and the forces, commanded and applied (to rounding)
PLANT_OUTPUTS = [f"plant.{n}" for n in PLANT.output_names if not n.endswith("_applied")]
FORCES = [f"{c}.T{d}{s}" for c, s in (("supervisor", ""), ("plant", "_applied"))
          for d in ("x", "y", "z", "psi")]


@pytest.fixture(scope="module")
def archive(built_fmus, tmp_path_factory) -> Path:
    """The archive ``auvcosim pack`` writes from the committed ``ssp/`` and the built FMUs."""
    return pack(tmp_path_factory.mktemp("ssp") / "AUVUnfalsified.ssp",
                fmu_dir=built_fmus["AuvPlant"].parent, system=REPO / "ssp")


@pytest.mark.slow
def test_libcosim_runs_the_packed_archive_and_agrees_with_jacobi(archive):
    """The paper's scenario (20 s, default steps): every plant output to 1e-9, the forces to
    rounding, the same candidate at every step."""
    columns = PLANT_OUTPUTS + FORCES + ["supervisor.selected", "trajectory.x_des"]
    lc = run_libcosim(archive, 20.0, columns)
    ours = simulate(archive, RunOptions(engine="fmi", algorithm="jacobi"))
    steps, times, _ = lc["plant.x"]
    np.testing.assert_array_equal(steps, np.arange(20001))  # initial values and every step
    np.testing.assert_allclose(times, ours["time"], rtol=0, atol=1e-12)
    for col in PLANT_OUTPUTS + ["trajectory.x_des"]:
        np.testing.assert_allclose(ours[col][lc[col][0]], lc[col][2], rtol=0, atol=1e-9,
                                   err_msg=col)
    for col in FORCES:
        np.testing.assert_allclose(ours[col][lc[col][0]], lc[col][2], rtol=1e-9, atol=1e-6,
                                   err_msg=col)
    np.testing.assert_array_equal(ours["supervisor.selected"], lc["supervisor.selected"][2])
    # the comparison has teeth: Gauss-Seidel (no lag of the feedthrough) is not libcosim
    gs = simulate(archive, RunOptions(engine="fmi", stop_time=1.0))
    assert np.max(np.abs(gs["plant.x"] - lc["plant.x"][2][:1001])) > 1e-6


@pytest.mark.parametrize("steps", [
    {"plant": 0.01, "supervisor": 0.01, "trajectory": 0.001},
    {"plant": 0.002, "supervisor": 0.003, "trajectory": 0.001},  # neither divides the other
])
def test_libcosim_honours_step_size_hints_and_parameter_bindings(steps, built_fmus, tmp_path):
    """An SSD with per-component ``osp:StepSizeHint`` and a changed plant parameter set:
    libcosim steps each FMU at its hint (samples only at its communication points), applies
    the ParameterBinding, and still agrees with our jacobi run of the same archive."""
    system = tmp_path / "system"
    shutil.copytree(REPO / "ssp", system)
    write_ssd(system / "SystemStructure.ssd", steps=steps)
    ssv = system / "resources" / "plant_nominal.ssv"
    text = ssv.read_text()
    for name, old, new in (("x0", "1.0", "2.0"), ("M11", "100.0", "150.0")):
        anchor = f'<ssv:Parameter name="{name}">\n      <ssv:Real value="{old}" />'
        assert anchor in text
        text = text.replace(anchor, anchor.replace(f'"{old}"', f'"{new}"'))
    ssv.write_text(text)
    archive = pack(tmp_path / "multi.ssp", fmu_dir=built_fmus["AuvPlant"].parent, system=system)

    stop = 1.2
    columns = PLANT_OUTPUTS + FORCES + ["supervisor.selected"]
    lc = run_libcosim(archive, stop, columns)
    ours = simulate(archive, RunOptions(engine="fmi", algorithm="jacobi", stop_time=stop))
    assert ours.steps == steps
    for comp, h in steps.items():
        col = next(c for c in columns + ["trajectory.x_des"] if c.startswith(comp + "."))
        if col in lc:
            m = int(round(h / 1e-3))
            np.testing.assert_array_equal(lc[col][0], np.arange(0, round(stop / h) + 1) * m)
    assert lc["plant.x"][2][0] == 2.0  # the binding reached libcosim's plant
    for col in PLANT_OUTPUTS:
        np.testing.assert_allclose(ours[col][lc[col][0]], lc[col][2], rtol=0, atol=1e-9,
                                   err_msg=col)
    for col in FORCES:
        np.testing.assert_allclose(ours[col][lc[col][0]], lc[col][2], rtol=1e-9, atol=1e-6,
                                   err_msg=col)
