"""The compiled plan runner (``--runner c``) against the Python loop (``--runner python``, the
reference): the same rows bit for bit, and the same failures.

Every case runs the same system twice in this process, once per runner, and compares the rows
byte for byte: the all-C paper loop under Gauss-Seidel and Jacobi, multi-rate steps (a short
cycle, and a cycle longer than the plan cache's limit), the plant as Model Exchange (RK4 in C),
the pythonfmu loop; and the faults of ``tests/faulty/faulty.c`` (a status above Warning in
fmi2DoStep and in fmi2GetReal, a crash, a hang), whose messages and partial rows must be the
same under both runners.
"""

# ruff: noqa: F811 (the fixtures of test_faults, imported, are parameters here)
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from test_faults import (  # noqa: F401 (fixtures)
    _cli,
    _faulty_system,
    _marked,
    _one_line,
    _only,
    faulty_binary,
    tmpdir_for_runs,
)

from auvcosim.cli import main
from auvcosim.cosim.algorithm import _MAX_CYCLE
from auvcosim.errors import RunFailure, SettingError
from auvcosim.simulation import MeOptions, RunOptions, simulate

LOOP = ("AuvPlant", "UnfalsifiedSupervisor", "ReferenceTrajectory")


@pytest.fixture(scope="module")
def c_system(c_fmus, tmp_path_factory) -> Path:
    """A copy of ``ssp/`` with the C FMUs in ``resources/``."""
    folder = tmp_path_factory.mktemp("c_system")
    shutil.copytree(REPO / "ssp", folder, dirs_exist_ok=True)
    for model in LOOP:
        shutil.copy(c_fmus[model], folder / "resources" / c_fmus[model].name)
    return folder


def _both(system, **kw):
    """The run under each runner: ``(python result, c result)``."""
    py = simulate(system, RunOptions(runner="python", **kw))
    c = simulate(system, RunOptions(runner="c", **kw))
    assert py.extra["runner"] == "python" and c.extra["runner"] == "c"
    return py, c


def _identical(a, b) -> None:
    assert a.names == b.names
    assert len(a.data) == len(b.data) > 1
    assert a.data.tobytes() == b.data.tobytes(), [
        n for n in a.names if a[n].tobytes() != b[n].tobytes()]


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_c_loop_gives_the_python_loops_rows(c_system, algorithm):
    py, c = _both(c_system, algorithm=algorithm, stop_time=4.0)
    _identical(py, c)
    # and they are a closed loop that did something: the supervisor settled the error
    err = np.hypot(c["trajectory.x_des"] - c["plant.x"], c["trajectory.y_des"] - c["plant.y"])
    assert err[0] > 0.5 and np.max(err[c["time"] > 2.0]) < 0.05


@pytest.mark.parametrize(("steps", "stop", "algorithm"), [
    ({"supervisor": 0.01}, 1.0, "gauss-seidel"),
    ({"supervisor": 0.003, "trajectory": 0.002}, 0.6, "jacobi"),
    ({"supervisor": 0.003, "trajectory": 0.002}, 0.6, "gauss-seidel"),
])
def test_multi_rate_steps_give_the_same_rows(c_system, steps, stop, algorithm):
    py, c = _both(c_system, steps=steps, stop_time=stop, algorithm=algorithm)
    _identical(py, c)
    held = c["supervisor.Tx"][1:10]  # the force is held between the supervisor's points
    assert np.all(held == c["supervisor.Tx"][0]) if steps["supervisor"] == 0.01 else True


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_cycle_over_the_plan_caches_limit(c_system, algorithm):
    steps = {"supervisor": 0.097, "trajectory": 0.089}  # cycle 97 * 89 base steps
    assert 97 * 89 > _MAX_CYCLE
    py, c = _both(c_system, steps=steps, stop_time=8.633, algorithm=algorithm)
    _identical(py, c)


def test_the_plant_as_model_exchange_rk4_in_c(c_system):
    py, c = _both(c_system, stop_time=2.0, interfaces={"plant": "me"})
    _identical(py, c)
    cs = simulate(c_system, RunOptions(stop_time=2.0, runner="python"))
    _identical(cs, c)  # the ME plant with RK4 at h_int is the CS plant, bit for bit


def test_a_plant_with_a_time_event_runs_as_me_in_python_only(c_system):
    kw = dict(stop_time=0.5, interfaces={"plant": "me"}, settings=["plant.change_time=0.25",
                                                                     "plant.M11_after=400"])
    auto = simulate(c_system, RunOptions(**kw))
    assert auto.extra["runner"] == "python"
    with pytest.raises(SettingError, match="--runner c: plant announces a time event"):
        simulate(c_system, RunOptions(runner="c", **kw))


def test_pythonfmu_loops_run_in_c_too(system_with_fmus):
    for algorithm in ("gauss-seidel", "jacobi"):
        py, c = _both(system_with_fmus, stop_time=0.3, algorithm=algorithm,
                      steps={"supervisor": 0.002})
        _identical(py, c)


def test_auto_picks_c_for_fmus_and_python_for_cores(c_system):
    assert simulate(c_system, RunOptions(stop_time=0.01)).extra["runner"] == "c"
    assert simulate(c_system, RunOptions(stop_time=0.01,
                                         engine="native")).extra["runner"] == "python"
    seen = []
    res = simulate(c_system, RunOptions(stop_time=0.01), observer=lambda k, t, u: seen.append(k))
    assert res.extra["runner"] == "python" and seen == list(range(11))


@pytest.mark.parametrize(("kw", "match"), [
    ({"engine": "native"}, "the native engine runs the cores in Python"),
    ({"observer": lambda k, t, u: None}, "an observer is called at every point"),
    ({"interfaces": {"plant": "me"}, "me": MeOptions("cvode")}, "plant integrates with CVode"),
    ({"runner": "fortran"}, "--runner fortran: choose auto, c, python"),
])
def test_what_the_c_runner_cannot_run_is_refused(c_system, kw, match):
    kw = {"runner": "c", **kw}
    observer = kw.pop("observer", None)
    with pytest.raises(SettingError, match=match):
        simulate(c_system, RunOptions(stop_time=0.01, **kw), observer=observer)


def test_the_cli_refuses_runner_c_with_the_native_engine_in_one_line(c_system, capsys):
    rc = main(["simulate", str(c_system), "--engine", "native", "--runner", "c",
               "--stop-time", "0.01", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--runner c" in err[0]


# ------------------------------------------------------------------------ failures


@pytest.mark.parametrize(("fault", "call"), [(8, "fmi2DoStep(t = 0.05 s, h = 0.001 s) returned "
                                                  "error"),
                                             (9, "fmi2GetReal returned discard")])
def test_a_status_above_warning_gives_the_same_error_and_rows(fault, call, faulty_binary,
                                                              tmp_path):
    system = _faulty_system(tmp_path / "sys", "Segfault", faulty_binary)  # fault set below
    got = {}
    for runner in ("python", "c"):
        with pytest.raises(RunFailure) as info:
            simulate(system, RunOptions(runner=runner, settings=[f"faulty.fault={fault}"]))
        got[runner] = info.value
    py, c = got["python"], got["c"]
    assert str(py) == str(c) and call in str(c)
    assert py.unit == c.unit == "faulty" and py.time == c.time
    assert c.result.extra["runner"] == "c"
    np.testing.assert_array_equal(py.result.data["time"], c.result.data["time"])
    assert py.result.data.tobytes() == c.result.data.tobytes()
    # the rows end at the last complete point: y = t up to the fault
    np.testing.assert_allclose(c.result["faulty.y"], c.result["time"], rtol=0, atol=1e-12)
    assert c.result["time"][-1] == pytest.approx(0.05)


@pytest.mark.slow
@pytest.mark.parametrize("runner", ["python", "c"])
def test_a_crash_and_a_hang_are_named_under_both_runners(runner, faulty_binary, tmp_path,
                                                         capsys):
    for kind, options, says in (
            ("Segfault", [], ("faulty", "crashed", "SIGSEGV", "fmi2DoStep", "t = 0.05 s")),
            ("Loop", ["--step-timeout", "1"], ("faulty made no progress for 1 s",
                                               "fmi2DoStep", "t = 0.05 s"))):
        system = _faulty_system(tmp_path / kind, kind, faulty_binary)
        out = tmp_path / f"{kind}-{runner}.csv"
        rc, err = _cli(["simulate", str(system), "--runner", runner, "--output-file", str(out),
                        "--quiet", *options], capsys)
        assert rc == 1
        _one_line(err, *says)
        data = _marked(out, "faulty", "t = 0.05 s")
        assert data["time"][-1] == pytest.approx(0.05)
        np.testing.assert_allclose(data["faulty.y"], data["time"], rtol=0, atol=1e-12)


def test_the_api_contains_a_crash_in_the_c_runner(faulty_binary, tmp_path, tmpdir_for_runs):
    system = _faulty_system(tmp_path / "sys", "Segfault", faulty_binary)
    with pytest.raises(RunFailure, match="SIGSEGV") as info:
        simulate(system, RunOptions(contained=True, timeout=60, runner="c"))
    assert info.value.unit == "faulty" and info.value.time == pytest.approx(0.05)
    assert info.value.result["time"][-1] == pytest.approx(0.05)
    _only(tmpdir_for_runs)


# ------------------------------------------------------------------------ result text


def _specials() -> np.ndarray:
    tiny = np.nextafter(0.0, 1.0)
    values = [0.0, -0.0, 1.0, -1.5, 0.1, 1 / 3, 2.5e-4, 1e-4, 9.999e-5, 1e15, 1e16,
              9999999999999998.0, 1e16 - 2, 123456789012345678.0, 5e-324, tiny,
              np.finfo(float).max, np.finfo(float).tiny, np.nan, np.inf, -np.inf, 2.0**52,
              2.0**53 + 2, 0.3, 1e22, 1e23, 4.35, 0.5e-6]
    return np.array(values)


def test_the_csv_text_is_pythons_repr_of_every_value(tmp_path):
    from auvcosim.cosim.runner import csv_formatter
    from auvcosim.results.writers import CsvWriter

    fmt = csv_formatter()
    assert fmt is not None
    rng = np.random.default_rng(23)
    bits = rng.integers(0, 2**63, size=(2000, 25), dtype=np.uint64)  # every exponent
    block = np.concatenate([bits.view(np.float64).reshape(-1, 25),
                            np.resize(_specials(), 50).reshape(2, 25)])
    n = 2500  # and the values where shortest digits are hard: short decimals, integers, ties
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-10, 20, n)
    places = rng.integers(0, 12, n)
    hard = [np.array([round(x[i], int(places[i])) for i in range(n)]),
            rng.integers(-2**63, 2**63, n).astype(float),
            np.ldexp(rng.integers(1, 2**20, n).astype(float), rng.integers(-1074, 900, n)),
            rng.integers(1, 2**53, n).astype(float) * 10.0 ** rng.integers(-30, 30, n),
            np.arange(1, n + 1) * 1e-3,
            np.nextafter(10.0 ** rng.integers(-300, 300, n), np.inf),
            np.nextafter(10.0 ** rng.integers(-300, 300, n), -np.inf),
            np.array([float(f"{m}e{e}") for m, e in np.stack(
                [rng.integers(1, 10**6, n), rng.integers(-320, 300, n)], axis=1)])]
    block = np.concatenate([block, *(h.reshape(-1, 25) for h in hard)])
    expected = "".join(",".join(repr(float(x)) for x in row) + "\r\n" for row in block)
    assert fmt(block) == expected.encode()
    # and the writer writes the same bytes with and without it
    texts = []
    for bulk in (True, False):
        w = CsvWriter(tmp_path / f"r{bulk}.csv", bulk=bulk)
        w.begin([f"c{i}" for i in range(25)], len(block))
        w.rows(block)
        w.finish()
        texts.append((tmp_path / f"r{bulk}.csv").read_bytes())
    assert texts[0] == texts[1] and texts[0].endswith(expected.encode())
