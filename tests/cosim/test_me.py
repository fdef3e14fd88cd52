"""Model Exchange FMUs in our master (:mod:`auvcosim.cosim.me`).

Third-party-style ME FMUs written in C for this test (``tests/me_fmus/me_model.c``, compiled
here with the C compiler against fmpy's FMI 2.0 headers) are checked against closed forms: a
bouncing ball (state events, terminateSimulation) and a linear oscillator driven by a held
force (a time event, inputs held over the step). With the C plant (``fmu_src/c/plant.c``,
built by ``auvcosim.export.c``) the closed loop with the plant as ME is checked against the
same loop with the plant as CS. The CLI's and the API's ``--interface`` errors are checked on
the pythonfmu FMUs (Co-Simulation only).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, assert_bad_input

from auvcosim.cli import main
from auvcosim.cosim import algorithm as master
from auvcosim.cosim.me import MeUnit
from auvcosim.errors import FmuError, RunFailure, SettingError

HEADERS = Path(__import__("fmpy").__file__).parent / "c-code"
SOURCE = REPO / "tests" / "me_fmus" / "me_model.c"
G, E, H0 = 9.81, 0.7, 1.0  # the ball's start values
W, X0, V0 = 2.0, 1.0, 0.0  # the oscillator's


def _var(name: str, vr: int, causality: str, variability: str, body: str,
         initial: str | None = None) -> str:
    init = f' initial="{initial}"' if initial else ""
    return (f'<ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
            f'variability="{variability}"{init}>{body}</ScalarVariable>')


def _md(name: str, guid: str, n_z: int, variables: list[str], outputs: str,
        derivatives: str) -> str:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid}" '
            f'numberOfEventIndicators="{n_z}">'
            f'<ModelExchange modelIdentifier="{name.lower()}"/>'
            f'<ModelVariables>{"".join(variables)}</ModelVariables>'
            f"<ModelStructure><Outputs>{outputs}</Outputs><Derivatives>{derivatives}"
            "</Derivatives></ModelStructure></fmiModelDescription>\n")


_STATE = ("output", "continuous", "<Real/>", "calculated")
BALL_MD = _md("Ball", "{me-test-ball}", 1, [
    _var("h", 0, *_STATE), _var("v", 1, *_STATE),
    _var("der(h)", 2, "local", "continuous", '<Real derivative="1"/>', "calculated"),
    _var("der(v)", 3, "local", "continuous", '<Real derivative="2"/>', "calculated"),
    _var("g", 4, "parameter", "fixed", f'<Real start="{G}"/>'),
    _var("e", 5, "parameter", "fixed", f'<Real start="{E}"/>'),
    _var("h0", 6, "parameter", "fixed", f'<Real start="{H0}"/>'),
    _var("max_bounces", 0, "parameter", "fixed", '<Integer start="0"/>'),
    _var("bounces", 1, "output", "discrete", "<Integer/>", "calculated"),
], '<Unknown index="1" dependencies="1"/><Unknown index="2" dependencies="2"/>'
   '<Unknown index="9" dependencies=""/>',
   '<Unknown index="3" dependencies="2"/><Unknown index="4" dependencies=""/>')
OSC_MD = _md("Osc", "{me-test-osc}", 0, [
    _var("x", 0, *_STATE), _var("v", 1, *_STATE),
    _var("der(x)", 2, "local", "continuous", '<Real derivative="1"/>', "calculated"),
    _var("der(v)", 3, "local", "continuous", '<Real derivative="2"/>', "calculated"),
    _var("w", 4, "parameter", "fixed", f'<Real start="{W}"/>'),
    _var("F", 5, "input", "continuous", '<Real start="0"/>'),
    _var("t_kick", 6, "parameter", "fixed", '<Real start="0.25"/>'),
    _var("kick", 7, "parameter", "fixed", '<Real start="1"/>'),
    _var("x0", 8, "parameter", "fixed", f'<Real start="{X0}"/>'),
    _var("v0", 9, "parameter", "fixed", f'<Real start="{V0}"/>'),
], '<Unknown index="1" dependencies="1"/><Unknown index="2" dependencies="2"/>',
   '<Unknown index="3" dependencies="2"/><Unknown index="4" dependencies="1 6"/>')


def _compile(model: str, out: Path) -> None:
    cc = shutil.which("gcc") or shutil.which("cc")
    cmd = [cc] if cc else [sys.executable, "-m", "ziglang", "cc", "-target", "x86_64-linux-gnu"]
    r = subprocess.run([*cmd, f"-D{model}", "-shared", "-fPIC", "-O2", "-Wall", "-Wextra",
                        "-Werror", "-I", str(HEADERS), "-o", str(out), str(SOURCE)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-1000:]


@pytest.fixture(scope="session")
def me_fmus(tmp_path_factory) -> dict[str, Path]:
    """``{"Ball": path, "Osc": path}``: the two test ME FMUs."""
    folder = tmp_path_factory.mktemp("me_fmus")
    out = {}
    for model, name, md in (("BALL", "Ball", BALL_MD), ("OSC", "Osc", OSC_MD)):
        so = folder / f"{name.lower()}.so"
        _compile(model, so)
        fmu = out[name] = folder / f"{name}.fmu"
        with zipfile.ZipFile(fmu, "w") as z:
            z.writestr("modelDescription.xml", md)
            z.write(so, f"binaries/linux64/{name.lower()}.so")
    return out


# ------------------------------------------------------------------------ closed forms


def ball_height(t: float, g: float = G, e: float = E, h0: float = H0) -> tuple[float, int]:
    """Height and number of bounces at ``t`` of a ball dropped from ``h0`` at rest (each
    bounce keeps the fraction ``e`` of the speed)."""
    t1 = math.sqrt(2.0 * h0 / g)
    if t < t1:
        return h0 - 0.5 * g * t * t, 0
    tb, v, n = t1, e * g * t1, 1
    while t >= tb + 2.0 * v / g:
        tb, v, n = tb + 2.0 * v / g, e * v, n + 1
    s = t - tb
    return v * s - 0.5 * g * s * s, n


def ball_bounce_times(n: int, g: float = G, e: float = E, h0: float = H0) -> list[float]:
    t1 = math.sqrt(2.0 * h0 / g)
    times, v = [t1], e * g * t1
    for _ in range(n - 1):
        times.append(times[-1] + 2.0 * v / g)
        v *= e
    return times


def oscillator_free(x: float, v: float, force: float, s: float) -> tuple[float, float]:
    """``x' = v, v' = F - w^2 x`` over ``s`` with ``F`` constant, exactly."""
    xp = force / W**2
    c, sn = math.cos(W * s), math.sin(W * s)
    return xp + (x - xp) * c + v / W * sn, -(x - xp) * W * sn + v * c


def oscillator_rows(times: np.ndarray, forces: np.ndarray, t_kick: float, kick: float
                    ) -> np.ndarray:
    """``(x, v)`` at the points, the force ``forces[k]`` held from ``t_k``; ``v`` jumps by
    ``kick`` at ``t_kick``; at a point that is ``t_kick`` the row is the left limit."""
    x, v, kicked = X0, V0, False
    rows = [(x, v)]
    for k in range(len(times) - 1):
        t0, t1 = times[k], times[k + 1]
        if not kicked and t0 - 1e-12 <= t_kick < t1 - 1e-12:
            x, v = oscillator_free(x, v, forces[k], t_kick - t0)
            v, kicked = v + kick, True
            x, v = oscillator_free(x, v, forces[k], t1 - t_kick)
        else:
            x, v = oscillator_free(x, v, forces[k], t1 - t0)
        rows.append((x, v))
    return np.array(rows)


class _Force:
    """A source unit: ``F(t_k) = 1 + sin(3 t_k)`` at every communication point."""

    name, input_names, output_names, feedthrough = "src", (), ("F",), False

    def __init__(self) -> None:
        self.t = 0.0

    def enter_initialization(self, t0: float, stop: float | None = None) -> None:
        self.t = t0

    def exit_initialization(self) -> None:
        pass

    def set_inputs(self, index: np.ndarray, values: np.ndarray) -> None:
        pass

    def get_outputs(self) -> np.ndarray:
        return np.array([1.0 + math.sin(3.0 * self.t)])

    def do_step(self, t: float, h: float) -> None:
        self.t = t + h

    def terminate(self) -> None:
        pass


class _Link:
    src, src_var, dst, dst_var = "src", "F", "osc", "F"


# ------------------------------------------------------------------------ third-party FMUs


@pytest.mark.parametrize(("solver", "tol"), [("rk4", 1e-11), ("cvode", 1e-7)])
def test_bouncing_ball_state_events_match_the_closed_form(me_fmus, solver, tol):
    """RK4 is exact on a parabola, so with the bisection only the event times err (1e-13);
    CVode at rtol 1e-10 to its accuracy. Four bounces in 2 s, each one event iteration."""
    unit = MeUnit("ball", me_fmus["Ball"], solver=solver, rtol=1e-10)
    assert unit.input_names == () and not unit.feedthrough and unit.h_int is None
    res = master.run({"ball": unit}, [], start=0.0, stop=2.0, base_step=0.01, steps={})
    exact = np.array([ball_height(t) for t in res["time"]])
    np.testing.assert_allclose(res["ball.h"], exact[:, 0], rtol=0, atol=tol)
    np.testing.assert_array_equal(res["ball.bounces"], exact[:, 1])
    assert unit.events == 4 == exact[-1, 1]


def test_terminate_simulation_ends_the_run_naming_the_component(me_fmus):
    """max_bounces = 2: the FMU asks to stop at the second bounce; the rows end at the last
    point before it."""
    unit = MeUnit("ball", me_fmus["Ball"], settings={"max_bounces": 2})
    with pytest.raises(RunFailure, match="ball failed at t = .*terminate the simulation") as exc:
        master.run({"ball": unit}, [], start=0.0, stop=2.0, base_step=0.01, steps={})
    t2 = ball_bounce_times(2)[1]
    last = exc.value.result["time"][-1]
    assert exc.value.unit == "ball" and last < t2 <= last + 0.01 + 1e-12
    assert f"t = {t2:.4f}"[:-1] in str(exc.value)


@pytest.mark.parametrize(("solver", "t_kick", "tol", "events"), [
    ("rk4", 0.255, 1e-11, 1),  # inside a step: the step is split at the event
    ("rk4", 0.25, 1e-11, 1),   # at a communication point: the row there is the left limit
    # within our 1e-9 h of a point but beyond the FMU's 1e-12: an event iteration at the
    # point (the FMU does nothing yet), then 5e-12 s of integration and the event itself
    ("rk4", 0.25 + 5e-12, 1e-11, 2),
    ("cvode", 0.255, 1e-7, 1),
])
def test_oscillator_time_event_and_held_input_match_the_closed_form(me_fmus, solver, t_kick,
                                                                    tol, events):
    """The force is set at each point and held over the step (the closed form holds it too);
    RK4 at h_int = 1 ms (w h = 2e-3: error ~1e-14), CVode at rtol 1e-10."""
    osc = MeUnit("osc", me_fmus["Osc"], settings={"t_kick": t_kick, "kick": 0.5},
                 solver=solver, rtol=1e-10, h_int=1e-3)
    assert osc.input_names == ("F",) and not osc.feedthrough
    res = master.run({"src": _Force(), "osc": osc}, [_Link()], start=0.0, stop=0.5,
                     base_step=0.01, steps={})
    times = res["time"]
    exact = oscillator_rows(times, 1.0 + np.sin(3.0 * times), t_kick, 0.5)
    np.testing.assert_allclose(res["osc.x"], exact[:, 0], rtol=0, atol=tol)
    np.testing.assert_allclose(res["osc.v"], exact[:, 1], rtol=0, atol=tol)
    assert osc.events == events
    # the comparison has teeth: without the kick, or with the force of the step's end
    no_kick = oscillator_rows(times, 1.0 + np.sin(3.0 * times), 99.0, 0.0)
    assert np.max(np.abs(no_kick[:, 1] - res["osc.v"])) > 0.4
    late = oscillator_rows(times, 1.0 + np.sin(3.0 * np.append(times[1:], 0.5)), t_kick, 0.5)
    assert np.max(np.abs(late[:, 0] - res["osc.x"])) > 100 * tol


def test_rk4_step_defaults_to_the_communication_step_and_splits_at_h_int(me_fmus):
    """Without an h_int parameter RK4 takes the communication step; with h_int = h / 10 the
    error falls by about 10^4 (fourth order)."""
    errors = []
    for h_int in (None, 1e-3):
        osc = MeUnit("osc", me_fmus["Osc"], settings={"t_kick": 99.0}, h_int=h_int)
        res = master.run({"src": _Force(), "osc": osc}, [_Link()], start=0.0, stop=0.5,
                         base_step=0.01, steps={})
        exact = oscillator_rows(res["time"], 1.0 + np.sin(3.0 * res["time"]), 99.0, 0.0)
        errors.append(np.max(np.abs(res["osc.x"] - exact[:, 0])))
    assert 3e-5 < errors[1] / errors[0] < 3e-4


def test_unit_refuses_what_it_cannot_run(me_fmus, built_fmus):
    with pytest.raises(FmuError, match="component p: .*AuvPlant.fmu has no Model Exchange"):
        MeUnit("p", built_fmus["AuvPlant"])
    with pytest.raises(FmuError, match="unknown Model Exchange solver 'euler'"):
        MeUnit("osc", me_fmus["Osc"], solver="euler")
    with pytest.raises(FmuError, match="component osc: rtol = -1 must be"):
        MeUnit("osc", me_fmus["Osc"], solver="cvode", rtol=-1)
    with pytest.raises(FmuError, match="component osc: h_int"):
        MeUnit("osc", me_fmus["Osc"], h_int=0.0)


# ------------------------------------------------------------------------ systems and the CLI


def _me_system(folder: Path, fmu: Path) -> Path:
    (folder / "resources").mkdir(parents=True)
    shutil.copy(fmu, folder / "resources" / "Ball.fmu")
    (folder / "SystemStructure.ssd").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription version="1.0" name="ball" '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">'
        '<ssd:System name="ball"><ssd:Elements>'
        '<ssd:Component name="ball" source="resources/Ball.fmu"><ssd:Connectors>'
        '<ssd:Connector name="h" kind="output"><ssc:Real/></ssd:Connector>'
        "</ssd:Connectors></ssd:Component></ssd:Elements></ssd:System>"
        '<ssd:DefaultExperiment startTime="0" stopTime="1"/>'
        "</ssd:SystemStructureDescription>\n")
    return folder


def test_an_me_only_fmu_runs_as_me_in_process_and_contained(me_fmus, tmp_path):
    """No --interface needed for an FMU that offers ME only; a contained run (forked child)
    gives the same rows bit for bit; asking for cs names the component."""
    from auvcosim.simulation import MeOptions, RunOptions, simulate

    system = _me_system(tmp_path / "sys", me_fmus["Ball"])
    res = simulate(system, RunOptions(stop_time=1.0, base_step=0.01))
    exact = np.array([ball_height(t)[0] for t in res["time"]])
    np.testing.assert_allclose(res["ball.h"], exact, rtol=0, atol=1e-11)
    contained = simulate(system, RunOptions(stop_time=1.0, base_step=0.01, contained=True))
    np.testing.assert_array_equal(contained["ball.h"], res["ball.h"])
    cvode = simulate(system, RunOptions(stop_time=1.0, base_step=0.01, interfaces={"ball": "me"},
                                        contained=True, me=MeOptions(solver="cvode", rtol=1e-10)))
    np.testing.assert_allclose(cvode["ball.h"], exact, rtol=0, atol=1e-7)
    with pytest.raises(FmuError, match="--interface ball=cs: component ball: .* no "
                                       "Co-Simulation interface"):
        simulate(system, RunOptions(stop_time=0.1, interfaces=["ball=cs"]))


@pytest.mark.parametrize(("args", "match"), [
    (["--interface", "plant=me"], "--interface plant=me: component plant: "),
    (["--interface", "nobody=me"], "--interface nobody=me: unknown component"),
    (["--interface", "plant=xx"], "--interface plant=xx: expected cs"),
    (["--interface", "plant"], "--interface 'plant': expected COMPONENT=cs|me"),
    (["--interface", "plant=me", "--interface", "plant=cs"], "plant is given twice"),
    (["--interface", "plant=me", "--engine", "native"], "use --engine fmi"),
    (["--me-rtol", "-1"], "--me-rtol -1.0: must be"),
    (["--me-h-int", "nan"], "--me-h-int nan: must be"),
])
def test_interface_errors_exit_2_naming_the_component(system_with_fmus, capsys, args, match):
    rc = main(["simulate", str(system_with_fmus), "--stop-time", "0.05", "--quiet", *args])
    err = assert_bad_input(rc, capsys, match)
    if "component plant" in match:
        assert "no Model Exchange interface (it offers Co-Simulation only)" in err


def test_interface_cs_is_the_default(system_with_fmus):
    from auvcosim.simulation import RunOptions, prepare, simulate

    with pytest.raises(SettingError, match="unknown component"):
        prepare(system_with_fmus, RunOptions(interfaces={"x": "me"}))
    a = simulate(system_with_fmus, RunOptions(stop_time=0.05, interfaces=["plant=cs"]))
    b = simulate(system_with_fmus, RunOptions(stop_time=0.05))
    np.testing.assert_array_equal(a.data, b.data)


# ------------------------------------------------------------------------ the C plant as ME


def _c_plant_available() -> bool:
    try:
        import auvcosim.export.c  # noqa: F401
    except ImportError:
        return False
    return (REPO / "fmu_src" / "c" / "plant.c").is_file()


needs_c_plant = pytest.mark.skipif(not _c_plant_available(),
                                   reason="the C plant (fmu_src/c/plant.c, auvcosim.export.c)")


@pytest.fixture(scope="session")
def c_plant(c_fmus) -> Path:
    """The C plant of the session's C build."""
    return c_fmus["AuvPlant"]


@pytest.fixture(scope="session")
def mixed_system(c_plant, system_with_fmus, tmp_path_factory) -> Path:
    """ssp/ with the C plant (CS and ME in one FMU) and the pythonfmu supervisor and
    trajectory: a mixed loop in one process."""
    folder = tmp_path_factory.mktemp("mixed")
    shutil.copytree(system_with_fmus, folder, dirs_exist_ok=True)
    shutil.copy(c_plant, folder / "resources" / "AuvPlant.fmu")
    return folder


def _plant_columns(res) -> list[str]:
    return [n for n in res.names if n.startswith("plant.")]


def _relative_difference(a, b, columns) -> float:
    """The largest difference of a column, relative to that column's largest value (or 1)."""
    return max(float(np.max(np.abs(a[c] - b[c])) / max(1.0, float(np.max(np.abs(b[c])))))
               for c in columns)


@needs_c_plant
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_c_plant_as_me_with_rk4_equals_the_cs_loop(mixed_system, algorithm):
    """The same RK4 at the same h_int (the plant's own parameter, the default): the ME loop
    is the CS loop bit for bit (our RK4 over the ME derivatives does the CS step's operations
    in its order), so the supervisor selects the same candidates at the same times. A plant
    change inside a step and at a point (its time event) included."""
    from auvcosim.simulation import RunOptions, simulate

    for change in ("-1", "0.3005", "0.3", "0"):
        kw = dict(stop_time=0.6, algorithm=algorithm, settings=[f"plant.change_time={change}",
                                                                "plant.M22_after=400",
                                                                "plant.y_dot0=1.5"])
        cs = simulate(mixed_system, RunOptions(**kw))
        me = simulate(mixed_system, RunOptions(interfaces={"plant": "me"}, **kw))
        for column in _plant_columns(cs) + ["supervisor.selected", "supervisor.Tx"]:
            np.testing.assert_array_equal(me[column], cs[column], err_msg=f"{change} {column}")
    unchanged = simulate(mixed_system, RunOptions(stop_time=0.6, algorithm=algorithm))
    assert _relative_difference(unchanged, cs, ["plant.y_ddot"]) > 1e-3  # the change counts


@needs_c_plant
def test_c_plant_as_me_with_cvode_matches_the_converged_cs_loop(mixed_system):
    """CVode at rtol 1e-10 against the CS loop with h_int = 1e-5 (RK4's own error then
    ~1e-12): positions to 1e-6 m, velocities to 1e-5 (measured 1.5e-7 and 3e-6 over 2 s).
    At the default h_int = 1 ms the CS loop itself is 4.5e-3 m off in y (the transient's
    large forces), which is why the reference is the converged loop."""
    from auvcosim.simulation import MeOptions, RunOptions, simulate

    ref = simulate(mixed_system, RunOptions(stop_time=0.5, settings=["plant.h_int=1e-5"]))
    coarse = simulate(mixed_system, RunOptions(stop_time=0.5))
    cv = simulate(mixed_system, RunOptions(stop_time=0.5, interfaces={"plant": "me"},
                                           me=MeOptions(solver="cvode", rtol=1e-10)))
    eta = [f"plant.{d}" for d in ("x", "y", "z", "psi")]
    eta_d = [f"plant.{d}_dot" for d in ("x", "y", "z", "psi")]
    assert max(np.max(np.abs(cv[c] - ref[c])) for c in eta) < 1e-6
    assert max(np.max(np.abs(cv[c] - ref[c])) for c in eta_d) < 1e-5
    assert max(np.max(np.abs(coarse[c] - ref[c])) for c in eta) > 1e-4  # teeth
    np.testing.assert_array_equal(cv["supervisor.selected"], ref["supervisor.selected"])


@needs_c_plant
def test_contained_me_run_from_the_cli_and_the_api(mixed_system, tmp_path, capsys):
    """`simulate --interface plant=me` (a contained run) writes what the in-process run
    computes, bit for bit; its summary names the interface."""
    import json

    from auvcosim.results.summary import read_csv
    from auvcosim.simulation import RunOptions, simulate

    out, summary = tmp_path / "me.csv", tmp_path / "me.json"
    rc = main(["simulate", str(mixed_system), "--interface", "plant=me", "--stop-time", "0.2",
               "--output-file", str(out), "--summary", str(summary), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert json.loads(summary.read_text())["interfaces"] == {"plant": "me"}
    rows = read_csv(out)
    res = simulate(mixed_system, RunOptions(stop_time=0.2, interfaces=["plant=me"]))
    for name in res.names:
        np.testing.assert_array_equal(rows[name], res[name])
    contained = simulate(mixed_system, RunOptions(stop_time=0.2, interfaces=["plant=me"],
                                                  contained=True))
    np.testing.assert_array_equal(contained.data, res.data)


@needs_c_plant
def test_pack_a_mixed_loop_and_run_it_as_me(c_plant, built_fmus, tmp_path):
    """`pack --fmu plant=<C plant>` puts the C plant beside the pythonfmu FMUs of --fmu-dir;
    the archive runs with the plant as ME and equals the folder's run."""
    from auvcosim.simulation import RunOptions, simulate

    fmu_dir = next(iter(built_fmus.values())).parent
    out = tmp_path / "mixed.ssp"
    assert main(["pack", "--out", str(out), "--fmu-dir", str(fmu_dir), "--system",
                 str(REPO / "ssp"), "--fmu", f"plant={c_plant}"]) == 0
    with zipfile.ZipFile(out) as z:
        assert z.read("resources/AuvPlant.fmu") == c_plant.read_bytes()
        assert z.read("resources/UnfalsifiedSupervisor.fmu") == \
            built_fmus["UnfalsifiedSupervisor"].read_bytes()
    res = simulate(out, RunOptions(stop_time=0.1, interfaces={"plant": "me"}))
    assert res.complete and np.all(np.isfinite(res["plant.x"]))


def test_pack_fmu_option_errors(built_fmus, tmp_path, capsys):
    fmu_dir = str(next(iter(built_fmus.values())).parent)
    base = ["pack", "--out", str(tmp_path / "a.ssp"), "--fmu-dir", fmu_dir, "--system",
            str(REPO / "ssp")]
    assert_bad_input(main([*base, "--fmu", "nobody=" + str(built_fmus["AuvPlant"])]), capsys,
                     "--fmu nobody=")
    assert_bad_input(main([*base, "--fmu", f"plant={tmp_path / 'none.fmu'}"]), capsys,
                     "file not found")
    assert_bad_input(main([*base, "--fmu", "plant"]), capsys, "expected COMPONENT=FILE.fmu")
    assert not (tmp_path / "a.ssp").exists()


@needs_c_plant
@pytest.mark.slow
def test_a_campaign_runs_the_plant_as_me(mixed_system, tmp_path):
    """`interfaces = { plant = "me" }` in a campaign spec: each run's trace is the API's ME
    run, and the runs' ids differ from the same spec without it; a bad value names the key."""
    from auvcosim.campaign import CampaignOptions, run
    from auvcosim.campaign.spec import load_spec
    from auvcosim.results.summary import read_csv
    from auvcosim.simulation import RunOptions, simulate

    body = f'system = "{mixed_system}"\nstop_time = 0.1\n[grid]\n"supervisor.seed" = [1, 2]\n'
    spec = tmp_path / "me.toml"
    spec.write_text('interfaces = { plant = "me" }\n' + body)
    plain = tmp_path / "cs.toml"
    plain.write_text(body)
    result = run(spec, CampaignOptions(workers=1, keep_traces=True), output_dir=tmp_path / "out")
    assert not result.failed and len(result.rows) == 2
    for row in result.rows:
        trace = read_csv(tmp_path / "out" / "runs" / row["run_id"] / "results.csv")
        ref = simulate(mixed_system, RunOptions(stop_time=0.1, interfaces={"plant": "me"},
                                                settings=[f"supervisor.seed={row['supervisor.seed']}"]))
        for name in ref.names:
            np.testing.assert_array_equal(trace[name], ref[name], err_msg=name)
    assert {r.run_id for r in load_spec(spec).runs}.isdisjoint(
        r.run_id for r in load_spec(plain).runs)
    spec.write_text('interfaces = { plant = "ode" }\n' + body)
    with pytest.raises(SettingError,
                       match=r"me\.toml: \[set\]: interfaces: plant=ode: expected cs"):
        load_spec(spec)


@needs_c_plant
def test_the_c_loop_packs_and_runs_with_its_plant_as_me(c_fmus, tmp_path):
    """`pack --fmu-dir <the C FMUs>` packs the all-C loop (every variant's components); its
    plant as ME equals its plant as CS to rounding, with and without a plant change (a time
    event of the ME plant), a current from the environment, and a plant step of 2 ms split
    into three RK4 steps."""
    from auvcosim.export.c import C_SOURCES
    from auvcosim.simulation import RunOptions, simulate

    if set(c_fmus) != set(C_SOURCES):
        pytest.skip(f"C FMUs of {sorted(set(C_SOURCES) - set(c_fmus))} not written yet")
    out = tmp_path / "AUVUnfalsified-c.ssp"
    assert main(["pack", "--fmu-dir", str(c_fmus["AuvPlant"].parent), "--out", str(out),
                 "--system", str(REPO / "ssp")]) == 0
    with zipfile.ZipFile(out) as z:
        for model, fmu in c_fmus.items():
            assert z.read(f"resources/{model}.fmu") == fmu.read_bytes()
    for variant, settings, steps in (
            ("nominal", [], {}), ("payload", ["plant.change_time=0.5005"], {}),
            ("current", [], {}),
            ("nominal", ["plant.h_int=7e-4"], {"plant": 0.002})):  # 3 RK4 steps per 2 ms
        kw = dict(variant=variant, stop_time=1.0, settings=settings, steps=steps)
        cs = simulate(out, RunOptions(**kw))
        me = simulate(out, RunOptions(interfaces={"plant": "me"}, **kw))
        assert _relative_difference(me, cs, _plant_columns(cs)) < 1e-11, variant
        np.testing.assert_array_equal(me["supervisor.selected"], cs["supervisor.selected"])
    # the trajectory is a closed form with no continuous states: as ME it is the CS one
    both = simulate(out, RunOptions(stop_time=1.0, interfaces={"plant": "me", "trajectory": "me"}))
    plant_only = simulate(out, RunOptions(stop_time=1.0, interfaces={"plant": "me"}))
    np.testing.assert_array_equal(both.data, plant_only.data)


def test_an_fmu_that_refuses_its_parameters_is_bad_input(me_fmus, tmp_path, capsys):
    """fmi2Error from fmi2ExitInitializationMode (the FMU checks its parameters there): exit 2
    with one line naming the component and the FMU's own message, in process and contained."""
    from auvcosim.simulation import RunOptions, simulate

    system = _me_system(tmp_path / "sys", me_fmus["Ball"])
    for contained in (False, True):
        with pytest.raises(FmuError, match="component ball: Ball.fmu refused its parameters "
                                           r"\(fmi2ExitInitializationMode returned error\); "
                                           "log: .*g must be > 0"):
            simulate(system, RunOptions(stop_time=0.1, settings=["ball.g=-1"], contained=contained))
    rc = main(["simulate", str(system), "--set", "ball.g=-1", "--output-file",
               str(tmp_path / "r.csv"), "--quiet"])
    assert_bad_input(rc, capsys, "g must be > 0")
    assert not (tmp_path / "r.csv").exists()


@needs_c_plant
def test_a_bad_parameter_of_the_me_plant_exits_2_naming_it(mixed_system, capsys):
    rc = main(["simulate", str(mixed_system), "--interface", "plant=me", "--set",
               "plant.M11=-1", "--quiet"])
    assert_bad_input(rc, capsys, "M11")


def test_events_that_accumulate_end_the_run(me_fmus, monkeypatch):
    """e = 0.1: the ball comes to rest after ever shorter bounces (a Zeno point inside a
    step); the unit stops at its bound of events per step (lowered here to 200, so the test
    is quick) instead of looping."""
    from auvcosim.cosim import me

    monkeypatch.setattr(me, "EVENTS_PER_STEP", 200)
    unit = MeUnit("ball", me_fmus["Ball"], settings={"e": 0.1})
    with pytest.raises(RunFailure, match="ball failed at t = 0.5 s: .*more than 200 events in "
                                         "one step"):
        master.run({"ball": unit}, [], start=0.0, stop=2.0, base_step=0.5, steps={})


@needs_c_plant
@pytest.mark.parametrize("unit_class", ["cs", "me"])
def test_a_c_fmu_in_our_units_logs_through_fmpy_and_has_no_pythonfmu_state(c_plant,
                                                                            unit_class):
    """The C plant's printf-style log messages reach the unit's log (fmpy's proxy formats
    them); a non-finite force is refused with fmi2Discard and the message names the input;
    pythonfmu's exit-time workaround finds nothing to release in a C binary."""
    from auvcosim.cosim import fmilog
    from auvcosim.cosim.fmi import FmuUnit
    from auvcosim.errors import FmuCallError
    from auvcosim.model.variables import PLANT

    cls = FmuUnit if unit_class == "cs" else MeUnit
    unit = cls("plant", c_plant, interface=PLANT)
    try:
        assert fmilog.release_pythonfmu(unit.fmu.dll) is False
        unit.enter_initialization(0.0, 1.0)
        unit.exit_initialization()
        index = np.array([PLANT.input_names.index("Ty")])
        with pytest.raises(FmuCallError, match=r"AuvPlant.fmu: fmi2(SetReal|DoStep).* returned "
                                               r"discard; log: \[discard\].*Ty"):
            unit.set_inputs(index, np.array([math.nan]))
            unit.do_step(0.0, 1e-3)
    finally:
        unit.terminate()
