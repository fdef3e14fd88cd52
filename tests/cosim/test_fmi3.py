"""FMI 3.0 co-simulation FMUs in the master: third parties' FMUs against fmpy's own simulation,
closed forms, loops that mix FMI 2.0 and 3.0 units, typed outputs, and refusals.

The third-party FMUs are the Modelica Association's Reference-FMUs, built here from their
sources with CMake (``cmake -DFMI_VERSION=3``, and ``=2`` for the FMI 2.0 side of mixed loops).
The sources are not part of this repository: point ``AUVCOSIM_REFERENCE_FMUS`` at a checkout of
``modelica/Reference-FMUs`` (default ``~/.cache/auvcosim/Reference-FMUs``); without one, or
without ``cmake`` and a C compiler, these tests skip with a message.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_bad_input

from auvcosim.cli import main
from auvcosim.results.summary import read_csv
from auvcosim.simulation import MeOptions, RunOptions, simulate

SOURCES = Path(os.environ.get("AUVCOSIM_REFERENCE_FMUS",
                              Path.home() / ".cache" / "auvcosim" / "Reference-FMUs"))
FMI3_MODELS = ("BouncingBall", "Dahlquist", "Feedthrough", "VanDerPol")
FMI2_MODELS = ("Feedthrough",)


def _cmake() -> str | None:
    found = shutil.which("cmake")
    if found:
        return found
    local = Path(sys.executable).with_name("cmake")  # the test extra's cmake wheel
    return str(local) if local.exists() else None


def _build(version: int, models: tuple[str, ...], where: Path) -> dict[str, Path]:
    cmake = _cmake()
    if not (SOURCES / "CMakeLists.txt").is_file():
        pytest.skip(f"no Reference-FMUs sources at {SOURCES} (set AUVCOSIM_REFERENCE_FMUS)")
    if cmake is None or shutil.which("cc") is None:
        pytest.skip("building the Reference-FMUs needs cmake and a C compiler")
    build = where / f"fmi{version}"
    for cmd in ([cmake, "-S", str(SOURCES), "-B", str(build), f"-DFMI_VERSION={version}",
                 "-DCMAKE_BUILD_TYPE=Release"],
                [cmake, "--build", str(build), "--target", *models, "-j2"]):
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode:
            pytest.fail(f"{' '.join(cmd[:2])} ...: {r.stdout[-1500:]}{r.stderr[-1500:]}")
    return {m: build / "fmus" / f"{m}.fmu" for m in models}


@pytest.fixture(scope="session")
def ref3(tmp_path_factory) -> dict[str, Path]:
    """The FMI 3.0 Reference-FMUs, model name -> ``.fmu``."""
    return _build(3, FMI3_MODELS, tmp_path_factory.mktemp("reference-fmus"))


@pytest.fixture(scope="session")
def ref2(tmp_path_factory) -> dict[str, Path]:
    """The FMI 2.0 Reference-FMUs of the mixed loops."""
    return _build(2, FMI2_MODELS, tmp_path_factory.mktemp("reference-fmus-2"))


def _system(folder: Path, components: list[tuple[str, Path, list[tuple[str, str]]]],
            connections: list[tuple[str, str, str, str]] = (), stop: float = 1.0) -> Path:
    """A system folder: ``components`` ``(name, fmu, [(connector, kind)])`` (Real connectors),
    the FMUs copied into ``resources/``."""
    (folder / "resources").mkdir(parents=True)
    comps = []
    for name, fmu, connectors in components:
        shutil.copy(fmu, folder / "resources" / f"{name}.fmu")
        conns = "".join(f'<ssd:Connector name="{c}" kind="{k}"><ssc:Real/></ssd:Connector>'
                        for c, k in connectors)
        comps.append(f'<ssd:Component name="{name}" source="resources/{name}.fmu">'
                     + (f"<ssd:Connectors>{conns}</ssd:Connectors>" if conns else "")
                     + "</ssd:Component>")
    links = "".join(f'<ssd:Connection startElement="{a}" startConnector="{b}" '
                    f'endElement="{c}" endConnector="{d}"/>' for a, b, c, d in connections)
    (folder / "SystemStructure.ssd").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription version="1.0" name="fmi3" '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">'
        f'<ssd:System name="fmi3"><ssd:Elements>{"".join(comps)}</ssd:Elements>'
        + (f"<ssd:Connections>{links}</ssd:Connections>" if links else "")
        + f'</ssd:System><ssd:DefaultExperiment startTime="0" stopTime="{stop}"/>'
        "</ssd:SystemStructureDescription>\n")
    return folder


@pytest.mark.parametrize(("model", "outputs", "h", "stop"), [
    ("Dahlquist", ("x",), 0.1, 5.0),
    ("VanDerPol", ("x0", "x1"), 0.01, 5.0),
    ("BouncingBall", ("h", "v"), 0.01, 3.0),
])
def test_a_reference_fmu_runs_as_in_fmpy(ref3, tmp_path, model, outputs, h, stop):
    """One FMI 3.0 FMU alone: our master and ``fmpy.simulate_fmu`` (a second host) make the same
    calls at the same communication points, so every output agrees bit for bit."""
    from fmpy import simulate_fmu

    system = _system(tmp_path / "sys", [(model.lower(), ref3[model], [])], stop=stop)
    ours = simulate(system, RunOptions(engine="fmi", stop_time=stop, steps={model.lower(): h},
                                       base_step=h))
    theirs = simulate_fmu(str(ref3[model]), stop_time=stop, step_size=h, output_interval=h,
                          fmi_type="CoSimulation", output=list(outputs))
    np.testing.assert_allclose(ours["time"], theirs["time"], rtol=0, atol=1e-12)
    for name in outputs:
        np.testing.assert_array_equal(ours[f"{model.lower()}.{name}"], theirs[name],
                                      err_msg=name)


def test_dahlquist_with_a_parameter_set_follows_forward_euler(ref3, tmp_path):
    """A Float64 parameter set through ``--set``: the Reference-FMUs' Dahlquist co-simulation
    steps x' = -k x with forward Euler at its fixed solver step (h = 0.1 s, the default
    experiment's step), so at communication steps of h: x_n = (1 - k h)^n."""
    system = _system(tmp_path / "sys", [("d", ref3["Dahlquist"], [])], stop=2.0)
    out = tmp_path / "r.csv"
    assert main(["simulate", str(system), "--step", "d=0.1", "--base-step", "0.1",
                 "--set", "d.k=3", "--output-file", str(out), "--quiet"]) == 0
    data = read_csv(out)
    n = np.rint(data["time"] / 0.1)
    assert len(n) == 21
    np.testing.assert_allclose(data["d.x"], (1 - 3 * 0.1) ** n, rtol=1e-12, atol=0)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_loop_mixes_fmi2_and_fmi3_units(ref3, ref2, tmp_path, algorithm):
    """Dahlquist (FMI 3.0) drives the FMI 2.0 Feedthrough's Float64 input: its output is x of
    the same row under Gauss-Seidel (direct feedthrough, propagated in order) and of the
    previous row under Jacobi (every unit on the values of the previous point)."""
    system = _system(tmp_path / "sys", [
        ("d", ref3["Dahlquist"], [("x", "output")]),
        ("f", ref2["Feedthrough"], [("Float64_continuous_input", "input"),
                                    ("Float64_continuous_output", "output")])],
        [("d", "x", "f", "Float64_continuous_input")], stop=1.0)
    res = simulate(system, RunOptions(engine="fmi", algorithm=algorithm, base_step=0.1,
                                      steps={"d": 0.1, "f": 0.1}))
    x, y = res["d.x"], res["f.Float64_continuous_output"]
    assert np.all(np.diff(x) < 0)  # x decays: the rows differ, so a lag would show
    if algorithm == "gauss-seidel":
        np.testing.assert_array_equal(y, x)
    else:
        np.testing.assert_array_equal(y[1:], x[:-1])


def test_typed_outputs_of_an_fmi3_fmu_are_recorded(ref3, tmp_path):
    """The FMI 3.0 Feedthrough's outputs of every scalar type (Float32, Int8 .. UInt64, Boolean,
    Enumeration) are read with their own fmi3Get calls and recorded, each its input's start."""
    system = _system(tmp_path / "sys", [("f", ref3["Feedthrough"], [])], stop=0.2)
    settings = ["f.Float64_continuous_input=2.5", "f.Int32_input=-7", "f.UInt16_input=65535",
                "f.Boolean_input=true", "f.Enumeration_input=2",
                "f.Float32_continuous_input=0.5"]
    res = simulate(system, RunOptions(engine="fmi", base_step=0.1, steps={"f": 0.1},
                                      settings=settings))
    expected = {"Float64_continuous_output": 2.5, "Int32_output": -7, "UInt16_output": 65535,
                "Boolean_output": 1, "Enumeration_output": 2, "Float32_continuous_output": 0.5}
    for name, value in expected.items():
        np.testing.assert_array_equal(res[f"f.{name}"], value, err_msg=name)


def test_fmi3_model_exchange_with_rk4_is_rk4s_closed_form(ref3, tmp_path):
    """Dahlquist as FMI 3.0 Model Exchange, integrated by our master with RK4 at h_int = h:
    on x' = -k x one RK4 step multiplies x by 1 - kh + (kh)^2/2 - (kh)^3/6 + (kh)^4/24."""
    system = _system(tmp_path / "sys", [("d", ref3["Dahlquist"], [])], stop=2.0)
    res = simulate(system, RunOptions(engine="fmi", base_step=0.05, steps={"d": 0.05},
                                      settings=["d.k=2"], interfaces={"d": "me"},
                                      me=MeOptions(h_int=0.05)))
    z = 2 * 0.05
    g = 1 - z + z**2 / 2 - z**3 / 6 + z**4 / 24
    n = np.rint(res["time"] / 0.05)
    np.testing.assert_allclose(res["d.x"], g ** n, rtol=1e-13, atol=0)


def test_fmi3_model_exchange_with_cvode_follows_solve_ivp(ref3, tmp_path):
    """VanDerPol as FMI 3.0 Model Exchange with CVode (rtol 1e-10) against scipy's solve_ivp
    (rtol 1e-11) on the same equations, x0'' = mu (1 - x0^2) x0' - x0."""
    from scipy.integrate import solve_ivp

    system = _system(tmp_path / "sys", [("v", ref3["VanDerPol"], [])], stop=3.0)
    res = simulate(system, RunOptions(engine="fmi", base_step=0.01, steps={"v": 0.01},
                                      interfaces={"v": "me"},
                                      me=MeOptions(solver="cvode", rtol=1e-10)))
    ref = solve_ivp(lambda t, x: [x[1], (1 - x[0] ** 2) * x[1] - x[0]], (0, 3.0), [2.0, 0.0],
                    t_eval=res["time"], rtol=1e-11, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(res["v.x0"], ref.y[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(res["v.x1"], ref.y[1], rtol=0, atol=1e-6)


def test_fmi3_model_exchange_state_events_bounce_the_ball(ref3, tmp_path):
    """BouncingBall (FMI 3.0 ME, a state event at h = 0): RK4 is exact on free fall, and the
    master locates the crossing by bisection, so the ball first lands at sqrt(2 h0 / g) and
    rises to e^2 h0 (energy times e^2), sampled at 10 ms (peak within g dt^2 / 8)."""
    system = _system(tmp_path / "sys", [("b", ref3["BouncingBall"], [])], stop=1.2)
    res = simulate(system, RunOptions(engine="fmi", base_step=0.01, steps={"b": 0.01},
                                      interfaces={"b": "me"}, me=MeOptions(h_int=0.001)))
    t, h, v = res["time"], res["b.h"], res["b.v"]
    assert np.all(h > -1e-9)
    land = np.sqrt(2 * 1.0 / 9.81)
    first_up = t[np.argmax(v > 0)]
    assert land < first_up <= land + 0.01 + 1e-9
    after = t > land
    assert abs(np.max(h[after]) - 0.7**2 * 1.0) < 9.81 * 0.01**2 / 8 + 1e-9


def test_an_unknown_fmi_version_is_refused_in_one_line(ref3, tmp_path, capsys):
    import zipfile

    fmu = tmp_path / "v4.fmu"
    with zipfile.ZipFile(ref3["Dahlquist"]) as src, zipfile.ZipFile(fmu, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'fmiVersion="3.0"', b'fmiVersion="4.0"')
            dst.writestr(item, data)
    system = _system(tmp_path / "sys", [("d", fmu, [])], stop=0.5)
    assert_bad_input(main(["simulate", str(system), "--quiet"]), capsys,
                     "FMI 4.0 is not supported by this engine")
