"""SIGINT and SIGTERM, to the process alone and to its process group, end every long command
cleanly: exit 130 / 143, one line on stderr and no traceback, the partial outputs kept and
marked, and no process of the command's session left behind.

Each command runs in a new session (``start_new_session=True``) and gets its signal once it is
mid-run (what it writes as it goes shows it), then the session is searched for leftovers.
Every command gets both signals and both targets across the cases, not every combination.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")
pytestmark = pytest.mark.slow  # 13 commands run to mid-run, each a few seconds

REPO = Path(__file__).resolve().parents[2]
SSP = REPO / "ssp"
HANG_GUARD = 60.0  # seconds: a command that has not exited by then hangs

CAMPAIGN = """\
title = "signals"
system = "{system}"
engine = "native"
stop_time = 2.0

[grid]
"supervisor.seed" = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
"""


def _spec(tmp_path: Path) -> Path:
    path = tmp_path / "signals.toml"
    path.write_text(CAMPAIGN.format(system=SSP.as_posix()))
    return path


def _journal_lines(folder: Path) -> int:
    return sum(len(p.read_text().splitlines()) for p in folder.rglob("runs.jsonl"))


def _case(name: str, tmp_path: Path, scheduler: str | None):
    """(argv, mid-run test, check of the partial outputs) of a command."""
    out = tmp_path / "out"
    if name == "simulate":
        target = tmp_path / "r.csv"
        argv = ["simulate", str(SSP), "--engine", "native", "--stop-time", "2000",
                "--output-file", str(target), "--quiet"]

        def started() -> bool:
            return any(p.name.endswith(".partial") and p.stat().st_size > 100_000
                       for p in tmp_path.iterdir())

        def check() -> None:
            text = target.read_text()
            assert text.startswith("time,") and "\n# INCOMPLETE: interrupted by SIG" in text
        return argv, started, check
    if name.startswith("campaign"):
        argv = ["campaign", str(_spec(tmp_path)), "--output-dir", str(out), "--quiet"]
        argv += {"campaign-in-process": ["--workers", "1"], "campaign-local": ["--workers", "2"],
                 "campaign-scheduler": ["--scheduler", str(scheduler)]}[name]

        def check() -> None:
            rows = (out / "runs.csv").read_text().splitlines()
            assert 1 < len(rows) < 13  # the header and the runs done, not all of them
            assert "PARTIAL: " in (out / "index.html").read_text()
        return argv, lambda: _journal_lines(out) >= 1, check
    if name.startswith("study"):
        workers = "1" if name == "study-in-process" else "2"
        argv = ["study", "--quick", "--seeds", "1", "--stop-time", "1", "--workers", workers,
                "--output-dir", str(out), "--quiet"]

        def check() -> None:
            study = json.loads((out / "study.json").read_text())
            assert study["partial"] is True and 1 <= len(study["runs"]) < study["setup"]["runs"]
            assert "PARTIAL" in (out / "index.html").read_text()
        return argv, lambda: _journal_lines(out) >= 1, check
    if name == "reproduce":
        argv = ["reproduce", "--system", str(SSP), "--no-beyond", "--output-dir", str(out),
                "--quiet"]

        def check() -> None:
            assert (out / "paper_scenario.csv").is_file()
            assert "PARTIAL: reproduce was interrupted" in (out / "index.html").read_text()
        return argv, lambda: (out / "summary.json").is_file(), check
    if name == "verify":
        argv = ["verify", str(SSP), "--stop-time", "200", "--output-dir", str(out)]
        t0 = time.monotonic()

        def check() -> None:
            assert not out.exists()  # no verdict on an interrupted run
        return argv, lambda: time.monotonic() - t0 > 6.0, check
    raise AssertionError(name)


def _session(sid: int) -> list[int]:
    found = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if os.getsid(p.pid) == sid and p.info["status"] != psutil.STATUS_ZOMBIE:
                found.append(p.pid)
        except (OSError, psutil.Error):
            continue
    return found


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """A Dask scheduler and one worker of our own (another session: not the command's)."""
    pytest.importorskip("distributed")
    folder = tmp_path_factory.mktemp("dask")
    file = folder / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--scheduler-file", str(file), "--port", "0",
                               "--dashboard-address", ":0"], env=env, cwd=folder,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    deadline = time.monotonic() + 60
    while not file.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    address = json.loads(file.read_text())["address"]
    procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                   "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                  env=env, cwd=folder, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL))
    from distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(1, timeout=120)
    yield address
    for p in reversed(procs):
        p.terminate()
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


CASES = [
    ("simulate", signal.SIGINT, False), ("simulate", signal.SIGTERM, True),
    ("campaign-in-process", signal.SIGTERM, False), ("campaign-in-process", signal.SIGINT, True),
    ("campaign-local", signal.SIGINT, False), ("campaign-local", signal.SIGTERM, True),
    ("campaign-scheduler", signal.SIGTERM, False),
    ("study-local", signal.SIGINT, True), ("study-in-process", signal.SIGTERM, False),
    ("reproduce", signal.SIGTERM, False), ("reproduce", signal.SIGINT, True),
    ("verify", signal.SIGINT, False), ("verify", signal.SIGTERM, True),
]


@pytest.mark.parametrize(("command", "signum", "group"), CASES,
                         ids=[f"{c}-{signal.Signals(s).name}-{'group' if g else 'process'}"
                              for c, s, g in CASES])
def test_a_signal_ends_the_command_cleanly(command, signum, group, tmp_path, request):
    address = request.getfixturevalue("scheduler") if command == "campaign-scheduler" else None
    argv, started, check = _case(command, tmp_path, address)
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "auvcosim", *argv], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + HANG_GUARD
        while not started():
            assert proc.poll() is None, f"{command} ended before the signal: {proc.stderr.read()}"
            assert time.monotonic() < deadline, f"{command} never got mid-run"
            time.sleep(0.1)
        if group:
            os.killpg(proc.pid, signum)
        else:
            os.kill(proc.pid, signum)
        _, err = proc.communicate(timeout=HANG_GUARD)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    name = signal.Signals(signum).name
    lines = err.splitlines()
    assert proc.returncode == 128 + signum, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"auvcosim {argv[0]}: interrupted by {name}"), err
    check()
    left = _session(proc.pid)
    for _ in range(20):  # a process that is exiting right now
        if not left:
            break
        time.sleep(0.1)
        left = _session(proc.pid)
    assert not left, [psutil.Process(p).cmdline() for p in left if psutil.pid_exists(p)]
