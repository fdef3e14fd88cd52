"""Fault injection: hostile input and faults during a run, each case checked three ways.

For every case: the exit code, a single message line (naming the file, component, time or
signal), and the files afterwards (the previous result intact or a marked partial, no torn file,
no temporary file or folder left). The misbehaving FMUs are compiled here from
``tests/faulty/faulty.c`` with ``python -m ziglang cc`` (or the system's ``cc``); the hostile
archives and XML files are built here too.
"""

from __future__ import annotations

import http.server
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from auvcosim.cli import main
from auvcosim.results.summary import read_csv

PY = sys.executable

# ------------------------------------------------------------------------ helpers


@pytest.fixture
def tmpdir_for_runs(tmp_path, monkeypatch):
    """The temp folder every run extracts into (so a test sees what a run leaves there)."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def _cli(args, capsys) -> tuple[int, list[str]]:
    rc = main(args)
    err = capsys.readouterr().err.strip()
    return rc, err.splitlines()


def _one_line(lines: list[str], *fragments: str) -> str:
    assert len(lines) == 1, lines
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def _only(folder: Path, *names: str) -> None:
    """``folder`` holds exactly ``names`` (no temporary file beside them)."""
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)


def _marked(path: Path, *fragments: str) -> np.ndarray:
    """A partial result: whole rows, then one ``# INCOMPLETE`` line naming ``fragments``."""
    lines = path.read_text().splitlines()
    assert lines[-1].startswith("# INCOMPLETE: "), lines[-1]
    for f in fragments:
        assert f in lines[-1], (f, lines[-1])
    assert not any(ln.startswith("#") for ln in lines[:-1])
    data = read_csv(path)
    assert len({len(ln.split(",")) for ln in lines[:-1]}) == 1  # no torn row
    if len(data):
        np.testing.assert_allclose(data["time"], data["time"][0] + np.arange(len(data)) * 1e-3,
                                   rtol=0, atol=1e-9)
    return data


def _env(tmp: Path) -> dict[str, str]:
    return {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}


def _cli_process(args, tmp: Path, **kw) -> subprocess.Popen:
    return subprocess.Popen([PY, "-c", "import sys; from auvcosim.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", *args], env=_env(tmp),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _wait_for(predicate, timeout: float = 60.0, what: str = "") -> None:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)


def _partials(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.endswith(".partial")]


# ------------------------------------------------------------------------ the faulty FMUs

_FAULTS = {"Segfault": 1, "Abort": 2, "Loop": 3, "CrashInInstantiate": 4, "CrashInEnter": 5,
           "CrashInExit": 6, "HangInExit": 7}


def _compile(source: Path, out: Path) -> None:
    cmds = [[PY, "-m", "ziglang", "cc"]]
    if shutil.which("cc"):
        cmds.append(["cc"])
    errors = []
    for cc in cmds:
        r = subprocess.run([*cc, "-shared", "-fPIC", "-O1", "-o", str(out), str(source)],
                           capture_output=True, text=True, cwd=out.parent)
        if r.returncode == 0:
            return
        errors.append(r.stderr[-500:])
    pytest.fail(f"cannot compile {source}: {errors}")


def _model_description(model: str, fault: int, version: str = "2.0") -> str:
    return textwrap.dedent(f"""\
        <?xml version="1.0" encoding="UTF-8"?>
        <fmiModelDescription fmiVersion="{version}" modelName="{model}"
          guid="{{faulty-{model}}}" numberOfEventIndicators="0">
          <CoSimulation modelIdentifier="faulty" canHandleVariableCommunicationStepSize="true"/>
          <ModelVariables>
            <ScalarVariable name="y" valueReference="0" causality="output"
              variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
            <ScalarVariable name="fault_time" valueReference="1" causality="parameter"
              variability="fixed"><Real start="0.05"/></ScalarVariable>
            <ScalarVariable name="fault" valueReference="2" causality="parameter"
              variability="fixed"><Integer start="{fault}"/></ScalarVariable>
          </ModelVariables>
          <ModelStructure><Outputs><Unknown index="1"/></Outputs>
            <InitialUnknowns><Unknown index="1"/></InitialUnknowns></ModelStructure>
        </fmiModelDescription>
        """)


def _fmu(path: Path, model: str, fault: int, binary: Path, version: str = "2.0",
         extra: dict[str, bytes] | None = None) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", _model_description(model, fault, version))
        z.write(binary, "binaries/linux64/faulty.so")
        for name, data in (extra or {}).items():
            z.writestr(name, data)
    return path


@pytest.fixture(scope="session")
def faulty_binary(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("faulty")
    out = d / "faulty.so"
    _compile(REPO / "tests" / "faulty" / "faulty.c", out)
    return out


def _ssd(components: list[tuple[str, str, list[tuple[str, str, str]]]],
         connections: list[tuple[str, str, str, str]] = (), stop: float = 0.2,
         doctype: str = "") -> str:
    """An SSD: components ``(name, source, [(connector, kind, type)])``."""
    comps = []
    for name, source, connectors in components:
        conns = "".join(f'<ssd:Connector name="{c}" kind="{k}"><ssc:{t}/></ssd:Connector>'
                        for c, k, t in connectors)
        comps.append(f'<ssd:Component name="{name}" source="{source}">'
                     f"<ssd:Connectors>{conns}</ssd:Connectors></ssd:Component>")
    links = "".join(f'<ssd:Connection startElement="{a}" startConnector="{b}" '
                    f'endElement="{c}" endConnector="{d}"/>' for a, b, c, d in connections)
    return (f'<?xml version="1.0" encoding="UTF-8"?>{doctype}\n'
            '<ssd:SystemStructureDescription version="1.0" name="faults" '
            'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
            'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">'
            f'<ssd:System name="faults"><ssd:Elements>{"".join(comps)}</ssd:Elements>'
            + (f"<ssd:Connections>{links}</ssd:Connections>" if links else "")
            + f'</ssd:System><ssd:DefaultExperiment startTime="0" stopTime="{stop}"/>'
            "</ssd:SystemStructureDescription>\n")


_FAULTY_CONNECTORS = [("y", "output", "Real")]


def _faulty_system(folder: Path, kind: str, binary: Path) -> Path:
    (folder / "resources").mkdir(parents=True)
    _fmu(folder / "resources" / f"{kind}.fmu", kind, _FAULTS[kind], binary)
    (folder / "SystemStructure.ssd").write_text(
        _ssd([("faulty", f"resources/{kind}.fmu", _FAULTY_CONNECTORS)]))
    return folder


# ------------------------------------------------------------------------ crashes and hangs


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "signame"), [("Segfault", "SIGSEGV"), ("Abort", "SIGABRT")])
def test_a_crashing_fmu_ends_the_run_with_a_marked_partial(kind, signame, faulty_binary,
                                                           tmp_path, tmpdir_for_runs, capsys):
    system = _faulty_system(tmp_path / "sys", kind, faulty_binary)
    out = tmp_path / "out" / "r.csv"
    out.parent.mkdir()
    out.write_text("previous\n")
    rc, err = _cli(["simulate", str(system), "--output-file", str(out), "--quiet"], capsys)
    assert rc == 1
    _one_line(err, "faulty", "crashed", signame, "fmi2DoStep", "t = 0.05 s", str(out))
    data = _marked(out, "faulty", signame, "t = 0.05 s")
    assert data["time"][-1] == pytest.approx(0.05)
    np.testing.assert_allclose(data["faulty.y"], data["time"], rtol=0, atol=1e-12)  # y = t
    _only(out.parent, "r.csv")
    _only(tmpdir_for_runs)


@pytest.mark.slow
@pytest.mark.parametrize(("options", "says", "marker"), [
    (["--step-timeout", "1"], "faulty made no progress for 1 s", "step timeout"),
    (["--timeout", "1.5", "--step-timeout", "0"], "faulty was stopped by the run's timeout of "
                                                  "1.5 s", "timeout"),
])
def test_a_looping_fmu_is_stopped_by_a_watchdog(options, says, marker, faulty_binary, tmp_path,
                                                tmpdir_for_runs, capsys):
    system = _faulty_system(tmp_path / "sys", "Loop", faulty_binary)
    out = tmp_path / "r.csv"
    t0 = time.monotonic()
    rc, err = _cli(["simulate", str(system), "--output-file", str(out), *options, "--quiet"],
                   capsys)
    assert rc == 1 and time.monotonic() - t0 < 30
    _one_line(err, says, "fmi2DoStep", "t = 0.05 s")
    _marked(out, "faulty", marker, "t = 0.05 s")
    _only(tmpdir_for_runs)


@pytest.mark.parametrize(("kind", "call", "says"), [
    ("CrashInInstantiate", "fmi2Instantiate", "SIGSEGV"),
    ("CrashInEnter", "fmi2EnterInitializationMode", "SIGSEGV"),
    ("CrashInExit", "fmi2ExitInitializationMode", "SIGSEGV"),
    ("HangInExit", "fmi2ExitInitializationMode", "made no progress for 5 s"),
])
@pytest.mark.parametrize("suffix", [".csv", ".mat"])
def test_a_run_that_fails_before_its_first_row_keeps_the_previous_target(
        kind, call, says, suffix, faulty_binary, tmp_path, tmpdir_for_runs, capsys):
    """Before: a crash or hang in fmi2ExitInitializationMode replaced the previous result
    with a header and a marker. Now no row means the target is left as it was, and the one
    line says so."""
    system = _faulty_system(tmp_path / "sys", kind, faulty_binary)
    out = tmp_path / "out" / f"r{suffix}"
    out.parent.mkdir()
    out.write_bytes(b"previous\n")
    rc, err = _cli(["simulate", str(system), "--output-file", str(out), "--step-timeout", "5",
                    "--quiet"], capsys)
    assert rc == 1
    _one_line(err, "faulty", call, says, f"{out} was not changed")
    assert out.read_bytes() == b"previous\n"
    _only(out.parent, out.name)
    _only(tmpdir_for_runs)


def test_the_api_contains_a_crash_too(faulty_binary, tmp_path, tmpdir_for_runs):
    from auvcosim.errors import RunFailure
    from auvcosim.simulation import RunOptions, simulate

    system = _faulty_system(tmp_path / "sys", "Segfault", faulty_binary)
    with pytest.raises(RunFailure, match="SIGSEGV") as info:
        simulate(system, RunOptions(contained=True, timeout=60))
    assert info.value.unit == "faulty" and info.value.time == pytest.approx(0.05)
    assert info.value.result["time"][-1] == pytest.approx(0.05)
    _only(tmpdir_for_runs)


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_crashing_or_hanging_fmu_fails_its_campaign_run_not_the_campaign(
        workers, faulty_binary, tmp_path):
    """One campaign, four runs of the faulty FMU: 0 runs through, 1 segfaults, 2 aborts, 3
    loops. Each fault is a failed row naming the component, the signal (or the step timeout)
    and the time; the good run is a row with its final time; neither the worker (2: Dask
    workers, which would otherwise die and have their task retried until the campaign loses
    it) nor the in-process campaign (1) goes down, and no run folder is left behind."""
    import csv

    _faulty_system(tmp_path / "sys", "Segfault", faulty_binary)
    spec = tmp_path / "faults.toml"
    spec.write_text('system = "sys"\nstop_time = 0.2\n[grid]\n"faulty.fault" = [0, 1, 2, 3]\n')
    out, tmp = tmp_path / "campaign", tmp_path / "tmp"
    tmp.mkdir()
    proc = _cli_process(["campaign", str(spec), "--output-dir", str(out), "--workers", workers,
                         "--step-timeout", "1", "--quiet"], tmp)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err
    _one_line(err.strip().splitlines(), "3 runs failed", "runs.csv")
    with (out / "runs.csv").open() as f:
        rows = {int(r["faulty.fault"]): r for r in csv.DictReader(f)}
    assert rows[0]["status"] == "ok" and float(rows[0]["final_time"]) == pytest.approx(0.2)
    for fault, says in ((1, "SIGSEGV"), (2, "SIGABRT"), (3, "made no progress for 1 s")):
        assert rows[fault]["status"] == "failed", rows[fault]
        for fragment in ("faulty", says, "fmi2DoStep", "t = 0.05 s"):
            assert fragment in rows[fault]["message"], (fragment, rows[fault]["message"])
    assert not [p for p in tmp.rglob("auvcosim-*") if p.is_dir()]


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_in_process_campaign_keeps_its_table(sig, code, tmp_path):
    """SIGINT or SIGTERM during a run of ``--workers 1``: exit 130 / 143 and one line; the
    table holds the runs done, not the interrupted one (``--resume`` runs it), and no run
    folder is left."""
    import csv

    spec = tmp_path / "c.toml"
    spec.write_text(f'system = "{REPO / "ssp"}"\nengine = "native"\nstop_time = 20.0\n'
                    '[grid]\n"supervisor.seed" = [1, 2]\n')
    out, tmp = tmp_path / "campaign", tmp_path / "tmp"
    tmp.mkdir()
    proc = _cli_process(["campaign", str(spec), "--output-dir", str(out), "--workers", "1",
                         "--quiet"], tmp)
    journal = out / "runs.jsonl"
    _wait_for(lambda: journal.exists() and journal.read_text().count("\n") == 1, 120,
              "the first run")
    time.sleep(0.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    _one_line(err.strip().splitlines(), "interrupted by", signal.Signals(sig).name, "--resume")
    with (out / "runs.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["supervisor.seed"], r["status"]) for r in rows] == [("1", "ok")]
    assert not [p for p in tmp.rglob("auvcosim-*") if p.is_dir()]


def test_pythonfmu_fmu_without_its_resources_is_contained(built_fmus, tmp_path,
                                                          tmpdir_for_runs, capsys):
    """The reported exit 139/134 of a pythonfmu FMU whose resources/ are gone."""
    folder = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", folder)
    for fmu in built_fmus.values():
        shutil.copy(fmu, folder / "resources" / fmu.name)
    broken = folder / "resources" / "ReferenceTrajectory.fmu"
    with zipfile.ZipFile(built_fmus["ReferenceTrajectory"]) as src, \
            zipfile.ZipFile(broken, "w") as dst:
        for info in src.infolist():
            if not info.filename.startswith("resources/"):
                dst.writestr(info, src.read(info))
    out = tmp_path / "r.csv"
    rc, err = _cli(["simulate", str(folder), "--output-file", str(out), "--quiet"], capsys)
    assert rc in (1, 2)
    _one_line(err, "trajectory")
    if out.exists():
        _marked(out, "trajectory")
    _only(tmpdir_for_runs)


# ------------------------------------------------------------------------ faults in the writing


def _long_run(out: Path, tmp: Path, *extra: str, stop: str = "60") -> subprocess.Popen:
    return _cli_process(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time",
                         stop, "--output-file", str(out), "--quiet", *extra], tmp,
                        start_new_session=True)


def _started_writing(folder: Path) -> bool:
    return any(p.stat().st_size > 100_000 for p in _partials(folder))


@pytest.mark.slow
def test_kill_9_during_the_write_keeps_the_previous_file(tmp_path):
    tmp, out = tmp_path / "tmp", tmp_path / "out" / "r.csv"
    tmp.mkdir()
    out.parent.mkdir()
    out.write_text("previous\n")
    proc = _long_run(out, tmp)
    _wait_for(lambda: _started_writing(out.parent), what="the write to start")
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    assert out.read_text() == "previous\n"
    # the child, told of its parent's death, removes the temporary file and folder
    _wait_for(lambda: not _partials(out.parent) and not list(tmp.iterdir()), 20,
              "the child to clean up")
    _, err = proc.communicate(timeout=20)  # the child has closed the pipes too
    assert err.strip() == ""  # a killed process says nothing
    _only(out.parent, "r.csv")


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("engine", ["native", "fmi"])
def test_sigint_and_sigterm_write_a_marked_partial(sig, code, engine, tmp_path,
                                                   built_fmus):
    tmp, out = tmp_path / "tmp", tmp_path / "r.csv"
    tmp.mkdir()
    system = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", system)
    for fmu in built_fmus.values():
        shutil.copy(fmu, system / "resources" / fmu.name)
    proc = _cli_process(["simulate", str(system), "--engine", engine, "--stop-time", "60",
                         "--output-file", str(out), "--quiet"], tmp, start_new_session=True)
    _wait_for(lambda: _started_writing(tmp_path), what="the write to start")
    os.killpg(proc.pid, sig)  # like Ctrl-C: the whole process group gets it
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    name = signal.Signals(sig).name
    line = _one_line(err.strip().splitlines(), f"interrupted by {name}", str(out))
    assert "crash" not in line and "plant" not in line  # never blamed on an FMU
    data = _marked(out, f"interrupted by {name}")
    assert len(data) > 1000
    _only(tmp_path, "r.csv", "tmp", "sys")
    assert not list(tmp.iterdir())


@pytest.mark.slow
def test_two_concurrent_writers_each_leave_a_complete_file(tmp_path):
    from auvcosim.simulation import RunOptions, simulate

    tmp, out = tmp_path / "tmp", tmp_path / "r.csv"
    tmp.mkdir()
    procs = [_long_run(out, tmp, "--set", f"plant.TEx={te}", stop="3") for te in (0, 500)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert err.strip() == ""
    data = read_csv(out)
    assert "# INCOMPLETE" not in out.read_text()
    runs = [simulate(REPO / "ssp", RunOptions(engine="native", stop_time=3.0,
                                              settings=[f"plant.TEx={te}"]))
            for te in (0, 500)]
    same = [all(np.array_equal(data[n], r[n]) for n in r.names) for r in runs]
    assert sorted(same) == [False, True]  # exactly one of the two, whole
    _only(tmp_path, "r.csv", "tmp")
    assert not list(tmp.iterdir())


def _fsize_limit(n: int):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (n, n))
    return limit


@pytest.mark.slow
def test_a_full_disk_leaves_whole_rows_and_the_marker(tmp_path):
    tmp, out = tmp_path / "tmp", tmp_path / "r.csv"
    tmp.mkdir()
    out.write_text("previous\n")
    limit = 6_000_000  # one chunk of 4096 rows fits, the second does not
    proc = _cli_process(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time",
                         "10", "--output-file", str(out), "--quiet"], tmp,
                        preexec_fn=_fsize_limit(limit))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    _one_line(err.strip().splitlines(), "cannot write", "File too large", str(out))
    data = _marked(out, "File too large")
    assert 0 < len(data) < 10001 and out.stat().st_size <= limit
    _only(tmp_path, "r.csv", "tmp")


@pytest.mark.slow
def test_a_disk_too_small_for_even_the_marker_keeps_the_previous_file(tmp_path):
    tmp, out = tmp_path / "tmp", tmp_path / "r.csv"
    tmp.mkdir()
    out.write_text("previous\n")
    proc = _cli_process(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time",
                         "1", "--output-file", str(out), "--quiet"], tmp,
                        preexec_fn=_fsize_limit(100))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    _one_line(err.strip().splitlines(), "cannot write", f"{out} was not changed")
    assert out.read_text() == "previous\n"
    _only(tmp_path, "r.csv", "tmp")


# ------------------------------------------------------------------------ hostile archives


def _ssp(path: Path, members: dict[str, bytes | Path]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            info = zipfile.ZipInfo(name)
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data.read_bytes() if isinstance(data, Path) else data)
    return path


def _real_ssp_members(built_fmus) -> dict[str, bytes | Path]:
    members: dict[str, bytes | Path] = {"SystemStructure.ssd": REPO / "ssp" / "SystemStructure.ssd"}
    for ssv in (REPO / "ssp" / "resources").glob("*.ssv"):
        members[f"resources/{ssv.name}"] = ssv
    for fmu in built_fmus.values():
        members[f"resources/{fmu.name}"] = fmu
    return members


def _refused(args, capsys, tmp_path, tmpdir_for_runs, *fragments) -> str:
    """Exit 2, one line, no output folder made, nothing left in the temp folder."""
    out = tmp_path / "new" / "r.csv"
    rc, err = _cli(["simulate", *args, "--output-file", str(out), "--quiet"], capsys)
    assert rc == 2, err
    line = _one_line(err, *fragments)
    assert not out.parent.exists()
    _only(tmpdir_for_runs)
    return line


def test_a_zip_bomb_is_refused_before_it_is_extracted(built_fmus, tmp_path, tmpdir_for_runs,
                                                      capsys):
    members = _real_ssp_members(built_fmus)
    members["resources/bomb.bin"] = bytes(64 * 2**20)  # 64 MiB of zeros, ~64 KiB deflated
    ssp = _ssp(tmp_path / "bomb.ssp", members)
    assert ssp.stat().st_size < 6e6
    t0 = time.monotonic()
    _refused([str(ssp)], capsys, tmp_path, tmpdir_for_runs, "bomb.ssp", "bomb.bin", "expands")
    assert time.monotonic() - t0 < 5


def test_archive_limits_are_documented_and_raisable(built_fmus, tmp_path, tmpdir_for_runs,
                                                    capsys):
    ssp = _ssp(tmp_path / "ok.ssp", _real_ssp_members(built_fmus))
    _refused([str(ssp), "--archive-max-size", "100000"], capsys, tmp_path, tmpdir_for_runs,
             "ok.ssp", "more than 100000 bytes", "--archive-max-size")
    rc, err = _cli(["simulate", str(ssp), "--archive-max-size", "1e10", "--stop-time", "0.01",
                    "--quiet"], capsys)
    assert rc == 0, err
    members = _real_ssp_members(built_fmus)
    members["resources/zeros.bin"] = bytes(4 * 2**20)
    ssp = _ssp(tmp_path / "zeros.ssp", members)
    _refused([str(ssp)], capsys, tmp_path, tmpdir_for_runs, "zeros.bin", "expands")
    rc, err = _cli(["simulate", str(ssp), "--archive-max-ratio", "1e6", "--stop-time", "0.01",
                    "--quiet"], capsys)
    assert rc == 0, err


@pytest.mark.parametrize("name", ["../evil.txt", "/tmp/auvcosim-evil.txt", "C:/evil.txt",
                                  "resources/a:b.txt", "..\\evil.txt", "resources/../../evil"])
def test_zip_slip_entries_are_refused(name, built_fmus, tmp_path, tmpdir_for_runs, capsys):
    members = _real_ssp_members(built_fmus)
    members[name] = b"pwned"
    ssp = _ssp(tmp_path / "a" / "slip.ssp", members) if (tmp_path / "a").mkdir() is None \
        else None
    _refused([str(ssp)], capsys, tmp_path, tmpdir_for_runs, "slip.ssp", repr(name))
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path / "a" / "evil.txt").exists()
    assert not Path("/tmp/auvcosim-evil.txt").exists()


def test_zip_slip_inside_an_fmu_is_refused(faulty_binary, tmp_path, tmpdir_for_runs, capsys):
    folder = tmp_path / "sys"
    _faulty_system(folder, "Segfault", faulty_binary)
    _fmu(folder / "resources" / "Segfault.fmu", "Segfault", 0, faulty_binary,
         extra={"../../evil.txt": b"pwned"})
    _refused([str(folder)], capsys, tmp_path, tmpdir_for_runs, "faulty", "Segfault.fmu",
             "'../../evil.txt'")
    assert not (tmp_path / "evil.txt").exists()


@pytest.mark.parametrize("source", ["../AuvPlant.fmu", "/ABS/AuvPlant.fmu"])
def test_a_source_outside_the_archive_is_refused(source, built_fmus, tmp_path, tmpdir_for_runs,
                                                 capsys):
    outside = tmp_path / "AuvPlant.fmu"
    shutil.copy(built_fmus["AuvPlant"], outside)
    source = source.replace("/ABS", str(tmp_path))
    members = _real_ssp_members(built_fmus)
    ssd = (REPO / "ssp" / "SystemStructure.ssd").read_text()
    assert 'source="resources/AuvPlant.fmu"' in ssd
    members["SystemStructure.ssd"] = ssd.replace('source="resources/AuvPlant.fmu"',
                                                 f'source="{source}"').encode()
    del members["resources/AuvPlant.fmu"]
    (tmp_path / "inner").mkdir()
    ssp = _ssp(tmp_path / "inner" / "out.ssp", members)
    _refused([str(ssp)], capsys, tmp_path, tmpdir_for_runs, "out.ssp", "component plant",
             repr(source), "inside")


def _variant_ssd(source: str = "resources/AuvPlant.fmu", doctype: str = "",
                 use: str = "") -> bytes:
    """The payload variant's SSD with the plant's ``source`` replaced and a DOCTYPE added."""
    text = _hostile_ssd(doctype, use) if doctype else (REPO / "ssp" / "SystemStructure.ssd") \
        .read_text()
    return text.replace('source="resources/AuvPlant.fmu"', f'source="{source}"').encode()


def _hostile_variant(case: str, tmp_path: Path, built_fmus) -> tuple[Path, tuple[str, ...]]:
    """An archive with the shipped members plus one hostile part; what a refusal names."""
    members = _real_ssp_members(built_fmus)
    secret = tmp_path / "secret.dtd"
    secret.write_text('<!ENTITY xxe "secret">')
    if case == "zip bomb":
        members["resources/bomb.bin"] = bytes(64 * 2**20)
        says: tuple[str, ...] = ("bomb.bin", "expands")
    elif case == "zip slip":
        members["../evil.ssd"] = b"pwned"
        says = ("'../evil.ssd'", "'..'")
    elif case == "control character":
        members["evil\x1b[2J.ssd"] = b"pwned"
        says = ("control character",)
    elif case == "XXE in a variant":
        doctype, use = _xml_cases(secret, "http://127.0.0.1:9")["file entity"]
        members["zz_evil.ssd"] = _variant_ssd(doctype=doctype, use=use)
        says = ("hostile.ssp#zz_evil.ssd", "DOCTYPE")
    else:  # a variant whose plant FMU is outside the archive
        members["zz_evil.ssd"] = _variant_ssd(source="../AuvPlant.fmu")
        says = ("hostile.ssp#zz_evil.ssd", "'../AuvPlant.fmu'", "inside")
    (tmp_path / "inner").mkdir()
    return _ssp(tmp_path / "inner" / "hostile.ssp", members), ("hostile.ssp", *says)


_HOSTILE = ["zip bomb", "zip slip", "control character", "XXE in a variant",
            "source outside"]


@pytest.mark.parametrize("case", _HOSTILE)
def test_variants_of_a_hostile_archive_are_refused_whole(case, built_fmus, tmp_path,
                                                         tmpdir_for_runs, capsys):
    """``auvcosim variants``: exit 2, one line naming the archive (and the variant or entry),
    no partial listing (the hostile variant sorts after the nominal one), nothing extracted
    left, nothing written outside."""
    ssp, says = _hostile_variant(case, tmp_path, built_fmus)
    rc = main(["variants", str(ssp)])
    captured = capsys.readouterr()
    assert rc == 2 and captured.out == ""
    _one_line(captured.err.strip().splitlines(), *says)
    _only(tmpdir_for_runs)
    assert not (tmp_path / "evil.ssd").exists()


@pytest.mark.parametrize("case", _HOSTILE)
def test_a_hostile_variant_is_refused_by_simulate(case, built_fmus, tmp_path, tmpdir_for_runs,
                                                  capsys):
    """``simulate --variant``: the archive is checked whole whichever variant is asked for
    (the nominal one too), the hostile variant's SSD as any SSD."""
    ssp, says = _hostile_variant(case, tmp_path, built_fmus)
    variant = "zz_evil" if case in ("XXE in a variant", "source outside") else "nominal"
    _refused([str(ssp), "--variant", variant], capsys, tmp_path, tmpdir_for_runs, *says)


def test_a_variant_name_is_looked_up_not_used_as_a_path(built_fmus, tmp_path, tmpdir_for_runs,
                                                        capsys):
    ssp = _ssp(tmp_path / "ok.ssp", _real_ssp_members(built_fmus))
    for name in ("../SystemStructure", "/etc/passwd", "resources/plant_nominal"):
        _refused([str(ssp), "--variant", name], capsys, tmp_path, tmpdir_for_runs,
                 f"no variant {name!r}", "nominal")


class _Recorder(http.server.BaseHTTPRequestHandler):
    requests: list[str] = []

    def do_GET(self):  # noqa: N802 - the http.server API
        _Recorder.requests.append(self.path)
        self.send_response(200)
        self.end_headers()
        self.wfile.write(b'<!ENTITY xxe "pwned">')

    def log_message(self, *args):
        pass


@pytest.fixture
def dtd_server():
    _Recorder.requests = []
    server = http.server.HTTPServer(("127.0.0.1", 0), _Recorder)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", _Recorder.requests
    server.shutdown()
    server.server_close()


def _hostile_ssd(doctype: str, use: str = "") -> str:
    text = (REPO / "ssp" / "SystemStructure.ssd").read_text()
    head, sep, rest = text.partition("?>")
    rest = rest.replace('name="AUVUnfalsified"', f'name="AUVUnfalsified{use}"', 1)
    return head + sep + doctype + rest


def _xml_cases(secret: Path, url: str) -> dict[str, tuple[str, str]]:
    lol = "".join(f'<!ENTITY lol{i} "{f"&lol{i - 1};" * 10}">' for i in range(1, 10))
    return {
        "file entity": (f'<!DOCTYPE x [<!ENTITY xxe SYSTEM "file://{secret}">]>', "&xxe;"),
        "file DTD": (f'<!DOCTYPE x SYSTEM "file://{secret}">', ""),
        "http DTD": (f'<!DOCTYPE x SYSTEM "{url}/evil.dtd">', ""),
        "http parameter entity": (f'<!DOCTYPE x [<!ENTITY % p SYSTEM "{url}/p.dtd"> %p;]>',
                                  ""),
        "billion laughs": (f'<!DOCTYPE x [<!ENTITY lol0 "lol">{lol}]>', "&lol9;"),
    }


@pytest.mark.parametrize("case", ["file entity", "file DTD", "http DTD",
                                  "http parameter entity", "billion laughs"])
@pytest.mark.parametrize("where", ["ssd", "ssp", "ssv", "fmu"])
def test_xml_entities_and_dtds_are_refused(case, where, built_fmus, dtd_server, tmp_path,
                                           tmpdir_for_runs, capsys):
    url, requests = dtd_server
    secret = tmp_path / "secret.dtd"
    secret.write_text('<!ENTITY xxe "secret">')
    doctype, use = _xml_cases(secret, url)[case]
    folder = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", folder)
    for fmu in built_fmus.values():
        shutil.copy(fmu, folder / "resources" / fmu.name)
    args = [str(folder)]
    if where == "ssd":
        (folder / "SystemStructure.ssd").write_text(_hostile_ssd(doctype, use))
        label = "SystemStructure.ssd"
    elif where == "ssp":
        members = _real_ssp_members(built_fmus)
        members["SystemStructure.ssd"] = _hostile_ssd(doctype, use).encode()
        args = [str(_ssp(tmp_path / "hostile.ssp", members))]
        label = "hostile.ssp"
    elif where == "ssv":
        ssv = folder / "resources" / "plant_nominal.ssv"
        head, sep, rest = ssv.read_text().partition("?>")
        ssv.write_text(head + sep + doctype + rest)
        args += ["--parameter-set", f"plant={ssv}"]
        label = "plant_nominal.ssv"
    else:
        fmu = folder / "resources" / "AuvPlant.fmu"
        with zipfile.ZipFile(built_fmus["AuvPlant"]) as src, zipfile.ZipFile(fmu, "w") as dst:
            for info in src.infolist():
                data = src.read(info)
                if info.filename == "modelDescription.xml":
                    head, sep, rest = data.decode().partition("?>")
                    data = (head + sep + doctype + rest).encode()
                dst.writestr(info, data)
        label = "AuvPlant.fmu"
    t0 = time.monotonic()
    line = _refused(args, capsys, tmp_path, tmpdir_for_runs, label, "DOCTYPE")
    assert time.monotonic() - t0 < 10
    assert "secret" not in line and "pwned" not in line
    assert requests == []  # the server saw no request


# ------------------------------------------------------------------------ types and names


def _ssv(path: Path, name: str, element: str) -> Path:
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet version="1.0" name="bad" '
        'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">'
        f'<ssv:Parameters><ssv:Parameter name="{name}">{element}</ssv:Parameter>'
        "</ssv:Parameters></ssv:ParameterSet>\n")
    return path


@pytest.mark.parametrize("engine", ["native", "fmi"])
@pytest.mark.parametrize(("variant", "comp", "name", "element"), [
    ("nominal", "plant", "M11", '<ssv:Boolean value="true"/>'),
    ("nominal", "plant", "M11", '<ssv:Integer value="100"/>'),
    ("nominal", "supervisor", "seed", '<ssv:Real value="2.0"/>'),
    ("nominal", "supervisor", "bank_file", '<ssv:Real value="1"/>'),
    ("nominal", "trajectory", "radius", '<ssv:String value="10"/>'),
    ("waves", "environment", "n_waves", '<ssv:Real value="100"/>'),
    ("noise", "sensor", "sigma_x", '<ssv:Boolean value="true"/>'),
    ("noise", "sensor", "delay_position", '<ssv:Real value="2"/>'),
    ("nominal_baseline", "controller", "Lambda", '<ssv:Integer value="25"/>'),
])
def test_a_wrong_typed_ssv_value_is_refused_naming_file_component_and_parameter(
        engine, variant, comp, name, element, system_with_fmus, tmp_path, tmpdir_for_runs,
        capsys):
    ssv = _ssv(tmp_path / "wrong_type.ssv", name, element)
    _refused([str(system_with_fmus), "--variant", variant, "--engine", engine,
              "--parameter-set", f"{comp}={ssv}"],
             capsys, tmp_path, tmpdir_for_runs, "wrong_type.ssv", f"{comp}.{name}", "types")


def test_a_wrong_typed_binding_in_the_ssd_names_its_own_file(system_with_fmus, tmp_path,
                                                             tmpdir_for_runs, capsys):
    """The SSD binds plant_nominal.ssv; a bad value there is blamed on it, not on another
    parameter set applied on top."""
    folder = tmp_path / "sys"
    shutil.copytree(system_with_fmus, folder)
    ssv = folder / "resources" / "plant_nominal.ssv"
    text = ssv.read_text()
    start = text.index('<ssv:Parameter name="M11">')
    end = text.index("</ssv:Parameter>", start)
    ssv.write_text(text[:start] + '<ssv:Parameter name="M11"><ssv:Boolean value="true"/>'
                   + text[end:])
    other = _ssv(tmp_path / "other.ssv", "D11", '<ssv:Real value="12"/>')
    line = _refused([str(folder), "--parameter-set", f"plant={other}"], capsys, tmp_path,
                    tmpdir_for_runs, "plant_nominal.ssv", "plant.M11")
    assert "other.ssv" not in line


def _renamed(text: str, names: dict[str, str]) -> str:
    for old, new in names.items():
        for attr in ("name", "startElement", "endElement"):
            text = text.replace(f'{attr}="{old}"', f'{attr}="{new}"')
    return text


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["native", "fmi"])
def test_renamed_components_run_and_summarise_by_role(engine, system_with_fmus, tmp_path,
                                                      tmpdir_for_runs, capsys):
    import json

    folder = tmp_path / "sys"
    shutil.copytree(system_with_fmus, folder)
    ssd = folder / "SystemStructure.ssd"
    names = {"plant": "my-plant", "supervisor": "ctrl", "trajectory": "ref"}
    ssd.write_text(_renamed(ssd.read_text(), names))
    summaries = {}
    for label, system in (("renamed", folder), ("shipped", system_with_fmus)):
        out, summ = tmp_path / f"{label}.csv", tmp_path / f"{label}.json"
        rc, err = _cli(["simulate", str(system), "--engine", engine, "--stop-time", "3",
                        "--output-file", str(out), "--summary", str(summ), "--quiet"], capsys)
        assert rc == 0 and err == []
        summaries[label] = json.loads(summ.read_text())
    assert read_csv(tmp_path / "renamed.csv").dtype.names[1].startswith("my-plant.")
    assert summaries["renamed"]["roles"] == {"plant": "my-plant", "controller": "ctrl",
                                             "trajectory": "ref"}
    for key in ("selected", "selected_per_dof", "estimates", "n_switches", "switch_times",
                "settle_time_0_1m", "settle_time_1cm", "steady_error_rms", "peak_force",
                "final_time"):
        assert summaries["renamed"][key] == summaries["shipped"][key], key
    _only(tmpdir_for_runs)


def test_renamed_components_in_verify_and_reproduce(tmp_path):
    from auvcosim.analysis.reproduce import run_scenario

    folder = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", folder)
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(_renamed(ssd.read_text(), {"plant": "hull", "supervisor": "brain"}))
    res, summ, _, bank = run_scenario(folder, settings=["supervisor.seed=3"],
                                      steps={"supervisor": 0.002})
    ref, ref_summ, _, ref_bank = run_scenario(REPO / "ssp", settings=["supervisor.seed=3"],
                                              steps={"supervisor": 0.002})
    assert summ["selected"] == ref_summ["selected"]
    np.testing.assert_array_equal(bank, ref_bank)
    np.testing.assert_array_equal(res["plant.x"], ref["plant.x"])


def test_a_plant_only_system_runs_and_summarises_what_it_has(tmp_path, tmpdir_for_runs,
                                                             capsys):
    """No supervisor, no trajectory: the plant coasts from its initial state; checked against
    solve_ivp of M eta_dd + D |eta_d| eta_d = 0 with a kick from a constant T_E."""
    import json

    from scipy.integrate import solve_ivp

    from auvcosim.model.parameters import NOMINAL
    from auvcosim.model.plant import dynamics
    from auvcosim.model.variables import PLANT

    folder = tmp_path / "sys"
    (folder / "resources").mkdir(parents=True)
    connectors = [(v.name, v.causality, "Real") for v in PLANT.inputs + PLANT.outputs]
    (folder / "SystemStructure.ssd").write_text(
        _ssd([("hull", "resources/AuvPlant.fmu", connectors)], stop=0.5))
    out, summ = tmp_path / "r.csv", tmp_path / "s.json"
    rc, err = _cli(["simulate", str(folder), "--engine", "native", "--set", "hull.TEx=50",
                    "--output-file", str(out), "--summary", str(summ), "--quiet"], capsys)
    assert rc == 0 and err == []
    data = read_csv(out)
    s = json.loads(summ.read_text())
    assert s["roles"] == {"plant": "hull"} and s["final_time"] == pytest.approx(0.5)
    assert "selected" not in s and "settle_time_0_1m" not in s
    x0 = [1.0, 1.0, 0.5, 0.1, 0, 0, 0, 0]
    ref = solve_ivp(lambda t, x: dynamics(t, x, np.r_[0, 0, 0, 0, 50, 0, 0, 0], NOMINAL),
                    (0, 0.5), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=data["time"])
    np.testing.assert_allclose(data["hull.x"], ref.y[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(data["hull.x_dot"], ref.y[4], rtol=0, atol=1e-9)


# ------------------------------------------------------------------------ memory


_RSS = textwrap.dedent("""\
    import resource, sys
    from auvcosim.cli import main
    rc = main(sys.argv[1:])
    kib = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
              resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    print(rc, kib)
    """)


def _peak_rss(stop: str, tmp_path: Path) -> int:
    out = tmp_path / f"r{stop}.csv"
    r = subprocess.run([PY, "-c", _RSS, "simulate", str(REPO / "ssp"), "--engine", "native",
                        "--base-step", "0.01", "--step", "plant=0.01", "--step",
                        "supervisor=0.01", "--step", "trajectory=0.01", "--stop-time", stop,
                        "--output-file", str(out), "--summary", str(tmp_path / f"s{stop}.json"),
                        "--quiet"], capture_output=True, text=True, timeout=600,
                       env=_env(tmp_path))
    rc, kib = r.stdout.split()
    assert rc == "0", r.stderr
    assert len(read_csv(out)) == round(float(stop) / 0.01) + 1
    return int(kib)


@pytest.mark.slow
def test_peak_memory_does_not_grow_with_the_stop_time(tmp_path):
    """600 s (60 001 rows, 28 MB of CSV) against 20 s, each in a fresh process: the peak RSS
    of the parent and of the child stays within 20 %."""
    short, long = _peak_rss("20", tmp_path), _peak_rss("600", tmp_path)
    assert long <= 1.2 * short, (short, long)


# ------------------------------------------------------------------------ the rest of the list


def test_bank_files_bom_non_utf8_oversized_and_too_many_rows(tmp_path, tmpdir_for_runs, capsys,
                                                             monkeypatch):
    from auvcosim.model import supervisor

    header = "M11,D11,M22,D22,M33,D33,M44,D44\n"
    row = "100,10,109,400.18,125,10,28.8,1.8\n"
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + (header + row).encode())
    rc, err = _cli(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time", "0.01",
                    "--set", f"supervisor.bank_file={bom}", "--quiet"], capsys)
    assert rc == 0, err
    latin = tmp_path / "latin.csv"
    latin.write_bytes((header + "# caf\xe9\n" + row).encode("latin-1"))
    _refused([str(REPO / "ssp"), "--engine", "native", "--set",
              f"supervisor.bank_file={latin}"], capsys, tmp_path, tmpdir_for_runs,
             "latin.csv", "not UTF-8")
    monkeypatch.setattr(supervisor, "MAX_BANK_BYTES", 100)
    big = tmp_path / "big.csv"
    big.write_text(header + row * 5)
    _refused([str(REPO / "ssp"), "--engine", "native", "--set", f"supervisor.bank_file={big}"],
             capsys, tmp_path, tmpdir_for_runs, "big.csv", "more than the limit of 100")
    monkeypatch.setattr(supervisor, "MAX_BANK_BYTES", 10**9)
    monkeypatch.setattr(supervisor, "MAX_CANDIDATES", 3)
    _refused([str(REPO / "ssp"), "--engine", "native", "--set", f"supervisor.bank_file={big}"],
             capsys, tmp_path, tmpdir_for_runs, "big.csv", "more than 3 candidate rows",
             "limit of n_candidates")


@pytest.mark.parametrize("version", ["1.0", "4.0"])
def test_fmi_versions_other_than_2_and_3_are_named(version, faulty_binary, tmp_path,
                                                   tmpdir_for_runs, capsys):
    folder = tmp_path / "sys"
    _faulty_system(folder, "Segfault", faulty_binary)
    _fmu(folder / "resources" / "Segfault.fmu", "Segfault", 0, faulty_binary, version=version)
    _refused([str(folder)], capsys, tmp_path, tmpdir_for_runs, "faulty", "Segfault.fmu",
             f"FMI {version} is not supported by this engine")


def test_an_fmi3_fmu_with_an_fmi2_description_is_named(faulty_binary, tmp_path,
                                                       tmpdir_for_runs, capsys):
    """fmiVersion 3.0 over FMI 2.0's ScalarVariable elements: one line, the component, the
    file and what could not be read (FMI 3.0 itself runs: tests/cosim/test_fmi3.py)."""
    folder = tmp_path / "sys"
    _faulty_system(folder, "Segfault", faulty_binary)
    _fmu(folder / "resources" / "Segfault.fmu", "Segfault", 0, faulty_binary, version="3.0")
    _refused([str(folder)], capsys, tmp_path, tmpdir_for_runs, "faulty", "Segfault.fmu",
             "unreadable model description")


@pytest.mark.parametrize("name", [":evil", "/binaries/evil"])
def test_fmu_entries_with_a_colon_or_a_leading_slash(name, faulty_binary, tmp_path,
                                                     tmpdir_for_runs, capsys):
    folder = tmp_path / "sys"
    _faulty_system(folder, "Segfault", faulty_binary)
    _fmu(folder / "resources" / "Segfault.fmu", "Segfault", 0, faulty_binary,
         extra={name: b"x"})
    _refused([str(folder)], capsys, tmp_path, tmpdir_for_runs, "Segfault.fmu", repr(name))


def test_a_folder_as_parameter_set_and_a_newline_in_a_name(tmp_path, tmpdir_for_runs, capsys):
    _refused([str(REPO / "ssp"), "--engine", "native", "--parameter-set", f"plant={tmp_path}"],
             capsys, tmp_path, tmpdir_for_runs, str(tmp_path), "is a folder")
    _refused([str(REPO / "ssp"), "--engine", "native", "--set", "plant.M1\n1=3"], capsys,
             tmp_path, tmpdir_for_runs, "M1\\n1")
    folder = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", folder)
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(_renamed(ssd.read_text(), {"plant": "pla&#10;nt"}))
    _refused([str(folder), "--engine", "native", "--set", "pla\nnt.M11=-1"], capsys, tmp_path,
             tmpdir_for_runs, "pla\\nnt", "M11")


def test_outputs_that_are_inputs_are_refused(system_with_fmus, built_fmus, tmp_path,
                                             tmpdir_for_runs, capsys):
    """The summary onto the .ssp being run, the results onto the bank file or onto an SSV
    in use, or two outputs onto one file: refused, and every input is left as it was."""
    from auvcosim.ssp.pack import pack

    ssp = pack(tmp_path / "AUV.ssp", fmu_dir=next(iter(built_fmus.values())).parent,
               system=REPO / "ssp")
    bank = tmp_path / "bank.csv"
    bank.write_text("M11,D11,M22,D22,M33,D33,M44,D44\n100,10,109,400.18,125,10,28.8,1.8\n")
    ssv = system_with_fmus / "resources" / "plant_nominal.ssv"
    inputs = {p: p.read_bytes() for p in (ssp, bank, ssv)}
    renamed = tmp_path / "AUV.json"  # the .ssp under a name --summary accepts (a hard link)
    os.link(ssp, renamed)
    cases = [
        ([str(ssp), "--summary", str(ssp)], "--summary", "extension must be .json"),
        ([str(ssp), "--summary", str(renamed)], "--summary", "is an input of this run"),
        ([str(ssp), "--output-file", str(bank), "--set", f"supervisor.bank_file={bank}"],
         "--output-file", "is an input of this run"),
    ]
    for args, flag, text in cases:
        rc, err = _cli(["simulate", *args, "--quiet"], capsys)
        assert rc == 2, err
        _one_line(err, flag, text)
    bank_csv = tmp_path / "bank_in.csv"
    shutil.copy(bank, bank_csv)
    inputs[bank_csv] = bank_csv.read_bytes()
    ssv_link = tmp_path / "nominal.csv"
    os.link(ssv, ssv_link)  # another name for the SSV the SSD binds
    for args, what in (
        ([str(ssp), "--output-file", str(bank_csv), "--set",
          f"supervisor.bank_file={bank_csv}"], "bank_in.csv"),
        ([str(system_with_fmus), "--output-file", str(ssv_link)], "plant_nominal.ssv"),
        ([str(system_with_fmus), "--output-file", str(tmp_path / "same.csv"), "--summary",
          str(tmp_path / "same.csv")], "--summary"),
    ):
        rc, err = _cli(["simulate", *args, "--engine", "native", "--quiet"], capsys)
        assert rc == 2, err
        _one_line(err, what)
    for path, data in inputs.items():
        assert path.read_bytes() == data, path
    _only(tmpdir_for_runs)


def test_a_refused_run_creates_no_folder(tmp_path, tmpdir_for_runs, capsys):
    out, summ, rep = tmp_path / "a" / "b" / "r.csv", tmp_path / "c" / "s.json", tmp_path / "v"
    rc, err = _cli(["simulate", str(REPO / "ssp"), "--engine", "native", "--set",
                    "plant.M11=-1", "--output-file", str(out), "--summary", str(summ)], capsys)
    assert rc == 2
    rc, err = _cli(["verify", str(REPO / "ssp"), "--set", "plant.M11=-1", "--output-dir",
                    str(rep)], capsys)
    assert rc == 2
    _only(tmp_path, "tmp")


def test_the_packed_ssp_is_0644(built_fmus, tmp_path, capsys):
    out = tmp_path / "AUV.ssp"
    old = os.umask(0o077)
    args = ["pack", "--out", str(out), "--system", str(REPO / "ssp"), "--fmu-dir",
            str(next(iter(built_fmus.values())).parent)]
    try:
        rc = main(args)
    finally:
        os.umask(old)
    assert rc == 0
    assert (out.stat().st_mode & 0o777) == 0o600  # the umask still applies (0644 & ~077)
    rc = main(args)
    assert rc == 0 and (out.stat().st_mode & 0o777) == 0o644 & ~old


def test_a_huge_stop_time_is_refused_or_bounded(tmp_path, tmpdir_for_runs, capsys):
    from auvcosim.errors import SettingError
    from auvcosim.simulation import RunOptions, simulate

    _refused([str(REPO / "ssp"), "--engine", "native", "--stop-time", "1e12"], capsys,
             tmp_path, tmpdir_for_runs, "--stop-time", "GB of results")
    with pytest.raises(SettingError, match="in memory"):
        simulate(REPO / "ssp", RunOptions(engine="native", stop_time=1e12))
    rc, err = _cli(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time", "1e12",
                    "--timeout", "1.5", "--quiet"], capsys)  # no file: runs, bounded
    assert rc == 1
    _one_line(err, "timeout of 1.5 s")


def test_a_tiny_h_int_is_refused_by_the_fmu_too(built_fmus):
    from auvcosim.cosim.fmi import FmuUnit
    from auvcosim.errors import FmuCallError

    unit = FmuUnit("plant", built_fmus["AuvPlant"], settings={"h_int": 1e-300})
    try:
        unit.enter_initialization(0.0, 1.0)
        unit.exit_initialization()
        with pytest.raises(FmuCallError, match="h_int"):
            unit.do_step(0.0, 1e-3)
    finally:
        unit.terminate()


@pytest.mark.parametrize("change_time", [-1.0, 0.4, 0.0, 2.0])
def test_the_plant_core_bounds_both_of_its_step_paths(change_time):
    """``ceil(h / h_int) > MAX_SUBSTEPS`` is refused in a plain step and in the two-piece step
    of a changing plant (inside the step at 0.4, from the start at 0, after it at 2), whatever
    its pieces (a foreign master may call doStep with any h); just under the limit it runs."""
    from auvcosim.errors import StepError
    from auvcosim.model.plant import MAX_SUBSTEPS, Plant

    h = 1.0
    for factor, refused in ((1.01, True), (0.99, False)):
        plant = Plant({"h_int": h / (MAX_SUBSTEPS * factor), "change_time": change_time})
        plant.reset()
        if refused:
            with pytest.raises(StepError, match="h_int"):
                plant.do_step(0.0, h)
        else:
            plant.do_step(0.0, h)
            assert np.all(np.isfinite(plant.outputs()))


def test_chunked_rows_equal_one_buffer():
    """The run is the same bits whatever the chunk size (a chunk boundary changes nothing)."""
    from auvcosim.cosim import algorithm
    from auvcosim.cosim.sink import BufferedSink, Recorder
    from auvcosim.simulation import RunOptions, make_units, prepare

    prepared = prepare(REPO / "ssp", RunOptions(engine="native", stop_time=0.5,
                                                steps={"supervisor": 0.002}))
    results = []
    for chunk in (1, 7, 4096):
        rec = Recorder()
        units = make_units(prepared.spec, prepared.settings, "native")
        algorithm.run(units, prepared.spec.connections, start=0.0, stop=0.5, base_step=1e-3,
                      steps=prepared.steps, sink=BufferedSink(rec, chunk))
        results.append(rec.data())
    for other in results[1:]:
        for n in results[0].dtype.names:
            np.testing.assert_array_equal(results[0][n], other[n], err_msg=n)


def test_streamed_mat_is_what_savemat_writes(tmp_path):
    from scipy.io import loadmat, savemat

    from auvcosim.results.summary import write_mat
    from auvcosim.simulation import RunOptions, simulate

    res = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=0.2))
    ours, ref = tmp_path / "ours.mat", tmp_path / "ref.mat"
    write_mat(res.data, ours, failure="INCOMPLETE: test")
    savemat(ref, {**{n.replace(".", "_"): np.asarray(res[n]) for n in res.names},
                  "names": np.array(res.names, dtype=object), "failure": "INCOMPLETE: test"},
            oned_as="column")  # N x 1 columns, as MATLAB users expect
    a, b = loadmat(ours), loadmat(ref)
    assert [k for k in a if not k.startswith("__")] == [k for k in b if not k.startswith("__")]
    for k in b:
        if not k.startswith("__"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_ctrl_c_in_process_keeps_the_rows_and_blames_no_unit():
    from auvcosim.errors import RunInterrupted
    from auvcosim.simulation import RunOptions, simulate

    def observer(k, t, units):
        if k == 100:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted, match="interrupted by SIGINT at t = 0.099 s") as info:
        simulate(REPO / "ssp", RunOptions(engine="native", stop_time=1.0), observer=observer)
    assert info.value.signal == signal.SIGINT and info.value.unit == "interrupted"
    np.testing.assert_array_equal(info.value.result["time"], np.arange(100) * 1e-3)


def test_mat_output_streamed_complete_and_partial(tmp_path, tmpdir_for_runs, capsys):
    from scipy.io import loadmat

    from auvcosim.simulation import RunOptions, simulate

    out = tmp_path / "r.mat"
    rc, err = _cli(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time", "0.3",
                    "--output-file", str(out), "--quiet"], capsys)
    assert rc == 0 and err == []
    ref = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=0.3))
    m = loadmat(out)
    for n in ref.names:
        np.testing.assert_array_equal(m[n.replace(".", "_")].ravel(), ref[n], err_msg=n)
    assert "failure" not in m
    rc, err = _cli(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time", "1",
                    "--set", "plant.TEx=5e9", "--output-file", str(out), "--quiet"], capsys)
    assert rc == 1
    _one_line(err, "plant failed at t = ", str(out))
    m = loadmat(out)
    assert "plant failed" in str(m["failure"][0]) and 0 < m["time"].size < 1001
    _only(tmp_path, "r.mat", "tmp")


@pytest.mark.parametrize("engine", ["native", "fmi"])
def test_a_bad_value_from_a_parameter_set_names_that_file(engine, system_with_fmus, tmp_path,
                                                          tmpdir_for_runs, capsys):
    bad = _ssv(tmp_path / "heavy.ssv", "M22", '<ssv:Real value="-109"/>')
    line = _refused([str(system_with_fmus), "--engine", engine, "--parameter-set",
                     f"plant={bad}"], capsys, tmp_path, tmpdir_for_runs, "component plant",
                    "M22", "heavy.ssv")
    assert "plant_nominal.ssv" not in line
    line = _refused([str(system_with_fmus), "--engine", engine, "--parameter-set",
                     f"plant={bad}", "--set", "plant.M22=-3"], capsys, tmp_path,
                    tmpdir_for_runs, "M22", "-3")
    assert "heavy.ssv" not in line


def _whole_array_summary(data: np.ndarray, window: float = 5.0) -> dict:
    """A second implementation of the summary, on the whole arrays at once: settle times by
    :func:`settle_time`, a switch wherever ``np.diff`` of the loop's rows (joint and per DOF)
    or parameters is non-zero, the steady rms over the last ``window``, the peak by ``max``."""
    from auvcosim.model.parameters import PARAMETER_ORDER
    from auvcosim.results.summary import settle_time

    dof = ("x", "y", "z", "psi")
    t = data["time"]
    err = np.column_stack([data[f"trajectory.{d}_des"] - data[f"plant.{d}"] for d in dof])
    norm = np.linalg.norm(err, axis=1)
    loop = np.column_stack([data["supervisor.selected"]]
                           + [data[f"supervisor.selected_{d}"] for d in dof]
                           + [data[f"supervisor.{p}_hat"] for p in PARAMETER_ORDER])
    switches = t[1:][np.any(np.diff(loop, axis=0) != 0, axis=1)]
    tail = t >= t[-1] - window
    return {
        "selected": int(data["supervisor.selected"][-1]),
        "selected_per_dof": {d: int(data[f"supervisor.selected_{d}"][-1]) for d in dof},
        "estimates": {p: float(data[f"supervisor.{p}_hat"][-1]) for p in PARAMETER_ORDER},
        "n_switches": len(switches), "switch_times": [float(x) for x in switches],
        "settle_time_0_1m": settle_time(t, norm, 0.1),
        "settle_time_1cm": settle_time(t, norm, 0.01),
        "steady_error_rms": {d: float(np.sqrt(np.mean(err[tail, i] ** 2)))
                             for i, d in enumerate(dof)},
        "peak_force": {d: float(np.max(np.abs(data[f"supervisor.T{d}"]))) for d in dof},
        "final_time": float(t[-1]), "wall_time_s": None,
    }


@pytest.mark.parametrize("block", [1, 7, 1000])
@pytest.mark.parametrize("mode", [(), ("supervisor.selection=1",),
                                  ("supervisor.cost_form=1", "supervisor.continuous=1",
                                   "supervisor.selection=1")])
def test_the_summary_streamed_in_blocks_equals_a_whole_array_summary(block, mode):
    """Settle times, switches (of the joint row, the per-DOF rows and, continuous, the
    parameters) and the 5 s window across block boundaries (6 s run)."""
    from auvcosim.results.summary import Summary, summary
    from auvcosim.simulation import RunOptions, simulate

    res = simulate(REPO / "ssp", RunOptions(engine="native", stop_time=6.0,
                                            settings=["supervisor.seed=4", *mode]))
    whole = _whole_array_summary(res.data)
    assert whole["n_switches"] >= 1 and whole["settle_time_0_1m"] is not None
    rows = np.column_stack([res[n] for n in res.names])
    acc = Summary()
    acc.begin(res.names, len(rows))
    for i in range(0, len(rows), block):
        acc.rows(rows[i:i + block])
    assert acc.result() == whole
    assert summary(res.data) == whole


def _children(pid: int) -> list[int]:
    try:
        return [int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] in ("Z", "X")
    except OSError:
        return True


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc")
def test_kill_9_of_the_parent_while_an_fmu_loops_leaves_no_orphan(faulty_binary, tmp_path):
    """The child is stuck in the FMU's native loop when its parent is killed: its watch thread
    still removes the temporary file and folder and ends it."""
    tmp, out = tmp_path / "tmp", tmp_path / "out" / "r.csv"
    tmp.mkdir()
    out.parent.mkdir()
    out.write_text("previous\n")
    system = _faulty_system(tmp_path / "sys", "Loop", faulty_binary)
    proc = _cli_process(["simulate", str(system), "--output-file", str(out), "--step-timeout",
                         "0", "--quiet"], tmp, start_new_session=True)
    _wait_for(lambda: _partials(out.parent) and _children(proc.pid), what="the run to start")
    child = _children(proc.pid)[0]
    time.sleep(1.0)  # the child is now in the FMU's endless loop
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()  # not communicate(): a surviving child would hold the pipes open
    try:
        _wait_for(lambda: _gone(child), 20, "the orphaned child to end")
    finally:
        if not _gone(child):  # do not leave it spinning
            os.kill(child, signal.SIGKILL)
    _wait_for(lambda: not _partials(out.parent) and not list(tmp.iterdir()), 20,
              "the temporary files to go")
    assert out.read_text() == "previous\n"
    proc.communicate(timeout=20)


# ----------------------------------------------- file parameters read with bounds (issue 20, 6)

#: A child process: the bank file argv[2] read by the numpy core (argv[1] == "numpy") or by the
#: C supervisor FMU argv[3] at fmi2ExitInitializationMode ("c"); prints the error message (or
#: "ok") and the peak resident memory in bytes; argv[4], if given, is the numpy core's
#: MAX_CANDIDATES.
_BANK_CHILD = r"""
import ctypes, resource, sys
kind, path = sys.argv[1], sys.argv[2]
if kind == "numpy":
    from auvcosim.model import supervisor
    from auvcosim.model.errors import ParameterError
    from auvcosim.model.supervisor import load_bank
    if len(sys.argv) > 4:
        supervisor.MAX_CANDIDATES = int(sys.argv[4])
    try:
        load_bank(path)
        message = "ok"
    except ParameterError as exc:
        message = str(exc)
else:
    from fmpy import calloc, extract, free, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy
    fmu = sys.argv[3]
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    def log(env, instance, status, category, text):
        if status == 3:
            messages.append(text.decode())
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
                      modelIdentifier=md.coSimulation.modelIdentifier)
    slave.instantiate(callbacks=callbacks, loggingOn=False)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setString([vr["bank_file"]], [path])
    try:
        slave.exitInitializationMode()
        message = "ok"
    except FMICallException:
        message = " | ".join(messages)
print(message)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


def _read_bank(kind: str, path: Path, fmu: Path, *limit: int) -> tuple[str, int]:
    """(message, peak RSS in bytes) of a child reading ``path``; never hangs the suite."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.run([PY, "-c", _BANK_CHILD, kind, str(path), str(fmu), *map(str, limit)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    message, peak = proc.stdout.splitlines()[-2:]
    return message, int(peak)


def _fifo(tmp_path: Path) -> Path:
    fifo = tmp_path / "bank.fifo"
    os.mkfifo(fifo)
    return fifo


@pytest.mark.parametrize("case", ["dev-zero", "fifo", "folder"])
def test_a_bank_file_that_is_not_a_regular_file_is_refused_at_once(c_fmus, tmp_path, case):
    """/dev/zero (size 0, endless), a FIFO without a writer (it would block an open or a read)
    and a folder: both kinds refuse them by the open descriptor's type, the same words,
    naming the parameter and the file; a child that hung would fail on its timeout."""
    if case == "fifo" and not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    path = {"dev-zero": lambda: Path("/dev/zero"), "fifo": lambda: _fifo(tmp_path),
            "folder": lambda: tmp_path}[case]()
    fmu = c_fmus["UnfalsifiedSupervisor"]
    numpy_message, _ = _read_bank("numpy", path, fmu)
    c_message, _ = _read_bank("c", path, fmu)
    reason = "is a folder, not a CSV file" if case == "folder" else \
        "not a regular file (a device, FIFO or socket)"
    assert numpy_message == c_message == f"bank_file {path}: {reason}"


@pytest.mark.slow
def test_a_huge_bank_of_short_rows_is_refused_by_the_row_limit_in_bounded_memory(c_fmus,
                                                                                 tmp_path):
    """100 MiB of the shortest rows (6.5 million, over the limit of 10^6): the C FMU refuses
    it at the first row over the limit with a peak memory of at most 3x the file's size above
    a child that reads a one-row bank (it took 4.9 GB when the rows were split before the limit
    was checked); the numpy core the same, word for word (run with a limit of 10^4 rows: its
    rows cost microseconds each)."""
    from auvcosim.model.parameters import PARAMETER_ORDER
    from auvcosim.model.supervisor import MAX_CANDIDATES

    header = ",".join(PARAMETER_ORDER) + "\n"
    row = "1,1,1,1,1,1,1,1\n"
    huge, small = tmp_path / "huge.csv", tmp_path / "small.csv"
    with huge.open("w") as f:
        f.write(header)
        block = row * 65536
        while f.tell() < 100 * 2**20:
            f.write(block)
    small.write_text(header + row)
    size = huge.stat().st_size
    fmu = c_fmus["UnfalsifiedSupervisor"]
    for kind, limit in (("c", MAX_CANDIDATES), ("numpy", 10**4)):
        message, peak = _read_bank(kind, huge, fmu, *([limit] if kind == "numpy" else []))
        ok, base = _read_bank(kind, small, fmu)
        assert message == (f"bank_file {huge}: more than {limit} candidate rows (the limit of "
                           "n_candidates)") and ok == "ok", (kind, message, ok)
        assert peak - base <= 3 * size, (kind, peak, base, size)


# ------------------------------------------------------------------------ Model Exchange solver


@pytest.fixture(scope="module")
def me_plant_system(c_fmus, system_with_fmus, tmp_path_factory) -> Path:
    """ssp/ with the C plant (it offers Model Exchange) and the pythonfmu supervisor and
    trajectory."""
    folder = tmp_path_factory.mktemp("me_plant")
    shutil.copytree(system_with_fmus, folder, dirs_exist_ok=True)
    shutil.copy(c_fmus["AuvPlant"], folder / "resources" / "AuvPlant.fmu")
    return folder


def _cvode_run(system: Path, out: Path, *args: str) -> subprocess.CompletedProcess:
    """``simulate --interface plant=me --me-solver cvode`` in a process of its own (SUNDIALS
    writes to the file descriptors, which only a separate process can capture whole)."""
    return subprocess.run([PY, "-c", "import sys; from auvcosim.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "simulate", str(system),
                           "--interface", "plant=me", "--me-solver", "cvode",
                           "--output-file", str(out), *args],
                          capture_output=True, text=True, timeout=600, env=_env(out.parent))


def test_a_cvode_failure_is_one_line_naming_component_time_and_reason(me_plant_system,
                                                                      tmp_path):
    """Before: ``plant.TEx=1e300`` with CVode printed SUNDIALS' errors and a Python traceback
    per failed callback (132 stderr lines, 10 tracebacks). Now: one line, with the step, CVode's
    reason, the call that failed inside it and the FMU's own message."""
    out = tmp_path / "r.csv"
    r = _cvode_run(me_plant_system, out, "--set", "plant.TEx=1e300", "--stop-time", "0.05",
                   "--quiet")
    assert r.returncode == 1 and r.stdout == ""
    _one_line(r.stderr.strip().splitlines(), "plant failed at t = 0 s", "CVode failed in the "
              "step from t = 0 s to 0.001 s", "SUNDIALS error", "fmi2SetContinuousStates",
              "not finite")
    assert "Traceback" not in r.stderr


def test_solver_warnings_go_to_the_log_not_to_stdout(me_plant_system, tmp_path):
    """Before: a stiff plant printed CVode's warnings on stdout despite ``--quiet`` (4,926 of
    them). Now they are the plant's solver log: silent under ``--quiet``, printed on stderr one
    line each, named by component, with ``--verbose``."""
    out = tmp_path / "r.csv"
    stiff = ["--me-rtol", "1e-13", "--set", "plant.TEx=1e9", "--stop-time", "0.07"]
    quiet = _cvode_run(me_plant_system, out, *stiff, "--quiet")
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout == "" and quiet.stderr == ""
    loud = _cvode_run(me_plant_system, out, *stiff, "--quiet", "--verbose")
    assert loud.returncode == 0 and loud.stdout == ""
    lines = loud.stderr.splitlines()
    assert lines and all(ln.startswith("plant: [warning] CVode (CVode): ") for ln in lines)
    assert any("t + h = t on the next step" in ln for ln in lines)


# ------------------------------------------------ crafted FMU states of the C models (class 8)

#: Model -> parameter sets whose states are fuzzed (the supervisor's paper mode and its modes
#: beyond the paper with their extra arrays; a sensor with a ring; an environment with waves).
FUZZED = {
    "UnfalsifiedSupervisor": [{}, {"cost_form": 1, "selection": 1, "refine_period": 0.02,
                                   "continuous": 1}],
    "Sensor": [{"delay_position": 2, "delay_velocity": 1, "sigma_x": 0.1, "dropout_velocity": 0.2}],
    "Environment": [{"Hs": 1.0, "n_waves": 8, "current_sigma": 0.1}],
    "AdaptiveController": [{}],
    "AuvPlant": [{}],
    "ReferenceTrajectory": [{}],
}


@pytest.fixture(scope="module")
def fuzz_driver(tmp_path_factory, c_build):
    """tests/c_host/fuzz_state.c and the six C FMUs, compiled with the builder's sanitizers
    (the session's one sanitized build)."""
    from auvcosim.export.c import SANITIZE_FLAGS, fmi2_header_dir

    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    where = tmp_path_factory.mktemp("fuzz")
    exe = where / "fuzz_state"
    subprocess.run(["gcc", "-O1", *SANITIZE_FLAGS, f"-I{fmi2_header_dir()}", "-o", str(exe),
                    str(REPO / "tests" / "c_host" / "fuzz_state.c"), "-ldl", "-lm"], check=True)
    built = c_build(sanitize=True)
    return exe, {m: built[m] for m in FUZZED}


@pytest.mark.slow
@pytest.mark.parametrize("model,index", [(m, i) for m, sets in FUZZED.items()
                                         for i in range(len(sets))])
def test_a_crafted_fmu_state_is_refused_or_harmless(fuzz_driver, model, index, tmp_path):
    """A state of each C model in each phase (instantiated, initialization, stepping), every
    aligned field of its model part replaced in turn by 0, -1, INT32_MAX, INT64_MAX, NaN, +-Inf
    and 1e308, deserialized, set and stepped, under AddressSanitizer and UBSan: no report, no
    crash, the good state set again after each; an unconfigured state patched to the step
    phase is refused (a Sensor delay index of -1 wrote out of bounds, a supervisor row out of
    the bank crashed hysteresis_switch, an unconfigured state stepped dereferenced NULL)."""
    from fmpy import extract, read_model_description

    from auvcosim.model.variables import INTERFACES

    exe, fmus = fuzz_driver
    itf = INTERFACES[model]
    md = read_model_description(str(fmus[model]))
    folder = Path(extract(str(fmus[model]), unzipdir=str(tmp_path / "x")))
    lib = folder / "binaries" / "linux64" / f"{model}.so"
    args = []
    for name, value in FUZZED[model][index].items():
        vr = [v.name for v in itf.variables].index(name)
        args.append(f"{'i' if itf[name].type == 'Integer' else 'r'}:{vr}={value}")
    n_strings = sum(v.type == "String" for v in itf.variables)
    proc = subprocess.run(["env", "-i", "ASAN_OPTIONS=detect_leaks=1:halt_on_error=1",
                           "UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1", str(exe),
                           str(lib), md.guid, (folder / "resources").as_uri(), str(n_strings),
                           *args], capture_output=True, text=True, timeout=600)
    for report in ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:"):
        assert report not in proc.stderr, proc.stderr[-3000:]
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    trials, refused, accepted = map(int, proc.stdout.split())
    assert trials > 100 and (refused > 0 or model == "ReferenceTrajectory"), (trials, refused)
    # a never-configured state set as stepping: refused by every model with a configuration
    # (the trajectory's six shape parameters of zero are a harmless, finite state)
    assert accepted == (2 if model == "ReferenceTrajectory" else 0), accepted
