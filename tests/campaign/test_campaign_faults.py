"""Fault injection on campaigns and the study: what a refusal leaves, one writer per folder,
inputs never overwritten, the spec check running what the runs run, bounds, numbers and
encodings.

Each case is checked three ways: the exit code, one message line naming what is wrong, and
the files afterwards (a refused command changes nothing: every file's bytes compared before
and after). "Before anything is built" is checked by making the spec check itself fail if it
is reached, not by a clock.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, assert_bad_input

from auvcosim.campaign import CampaignOptions, load_spec, run
from auvcosim.campaign import spec as spec_module
from auvcosim.campaign.lock import LOCK_NAME, hold
from auvcosim.cli import main
from auvcosim.model.parameters import PARAMETER_ORDER
from auvcosim.simulation import RunOptions, simulate

HEAD = f'system = "{REPO / "ssp"}"\nengine = "native"\nstop_time = 0.1\n'
GRID = '[grid]\n"supervisor.seed" = [1, 2]\n'


def spec_file(folder: Path, body: str = GRID, head: str = HEAD, name: str = "c.toml") -> Path:
    path = folder / name
    path.write_text(head + body)
    return path


def snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under ``folder`` -> its bytes' hash ("" for a folder)."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest()
                                         if p.is_file() else "")
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    """A finished campaign of two runs (read only; copy it to change it)."""
    folder = tmp_path_factory.mktemp("prev")
    out = folder / "out"
    run(spec_file(folder), CampaignOptions(workers=1), output_dir=out)
    return out


def _copy(previous: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(previous, out)
    return out


def _unreachable(monkeypatch) -> None:
    """The spec check raises if reached: a refusal must come before it."""
    def fail(*_a, **_k):
        raise AssertionError("the spec check was reached")

    monkeypatch.setattr(spec_module._Checker, "check_run", fail)


# ----------------------------------------------------------------------------- 1. refusals


REFUSALS = [
    (["--scheduler", "garbage://"], GRID, "--scheduler garbage://"),
    (["--workers", "1000"], GRID, "--workers 1000"),
    (["--workers", "1", "--max-runs", "1"], GRID, "more than --max-runs 1"),
    (["--workers", "1"], '[grid]\n"plant.M99" = [1.0]\n', "plant.M99"),
    (["--workers", "1"], '[set]\n"supervisor.seed" = 4294967297\n', "32-bit Integer"),
]


@pytest.mark.parametrize(("args", "body", "match"), REFUSALS)
def test_a_refused_campaign_leaves_the_previous_one_as_it_was(args, body, match, previous,
                                                              tmp_path, capsys):
    """Before: a refused campaign had already deleted runs/, emptied the journal and written an
    empty table and report. Now every check (options, spec, system, scheduler, outputs, the
    lock, the journal) passes before the folder is touched."""
    out = _copy(previous, tmp_path)
    before = snapshot(out)
    assert any(k.startswith("runs/") for k in before)
    rc = main(["campaign", str(spec_file(tmp_path, body)), "--output-dir", str(out), "--quiet",
               *args])
    assert_bad_input(rc, capsys, match)
    assert snapshot(out) == before


def test_a_refused_campaign_on_a_new_folder_creates_nothing(tmp_path, capsys):
    out = tmp_path / "new" / "out"
    rc = main(["campaign", str(spec_file(tmp_path)), "--output-dir", str(out),
               "--scheduler", "garbage://"])
    assert_bad_input(rc, capsys, "garbage://")
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize(("args", "match"), [
    (["--seeds", "1000000"], "--seeds 1000000"),
    (["--workers", "1000"], "--workers 1000"),
    (["--scheduler", "garbage://"], "--scheduler garbage://"),
])
def test_a_refused_study_leaves_nothing_behind(args, match, tmp_path, capsys):
    """Before: a refused study left system/ and campaigns/ behind. Now they are staged and
    checked in a temporary folder and moved in only once everything has passed."""
    out = tmp_path / "study"
    rc = main(["study", "--quick", "--output-dir", str(out), "--quiet", *args])
    assert_bad_input(rc, capsys, match)
    assert not out.exists()


def test_a_refused_study_keeps_the_previous_study(tmp_path, capsys):
    out = tmp_path / "study"
    (out / "system").mkdir(parents=True)
    (out / "system" / "old.ssd").write_text("the previous study's")
    (out / "study.json").write_text("{}")
    before = snapshot(out)
    assert_bad_input(main(["study", "--quick", "--output-dir", str(out), "--scheduler",
                           "garbage://"]), capsys, "garbage://")
    assert snapshot(out) == before


# ----------------------------------------------------------------------------- 2. one writer


def _holder(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock until it is killed."""
    code = ("import sys, time; from pathlib import Path; from auvcosim.campaign.lock import hold\n"
            "with hold(Path(sys.argv[1])):\n    print('held', flush=True); time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_a_locked_folder_is_refused_and_a_killed_holder_does_not_leave_it_stuck(
        previous, tmp_path, capsys):
    out = _copy(previous, tmp_path)
    path = spec_file(tmp_path)
    proc = _holder(out)
    try:
        before = snapshot(out)
        rc = main(["campaign", str(path), "--workers", "1", "--output-dir", str(out)])
        err = assert_bad_input(rc, capsys, f"process {proc.pid} is writing there")
        assert LOCK_NAME in err
        assert snapshot(out) == before
        with pytest.raises(Exception, match="is writing there"):  # in process too
            with hold(out):
                pass
    finally:
        proc.kill()  # SIGKILL: the kernel releases the lock
        proc.wait()
        proc.stdout.close()
    assert main(["campaign", str(path), "--workers", "1", "--output-dir", str(out),
                 "--resume", "--quiet"]) == 0


@pytest.mark.slow
def test_a_second_campaign_on_a_running_ones_folder_is_refused_and_the_first_goes_on(
        tmp_path):
    """Before: the second one's reset wiped the first one's journal; the first then exited 1
    with nothing on stderr, having lost 3 of its 4 runs. Two processes, as in real life."""
    path = spec_file(tmp_path, '[grid]\n"supervisor.seed" = [1, 2, 3, 4]\n',
                     head=HEAD.replace("stop_time = 0.1", "stop_time = 2.0"))
    out = tmp_path / "out"
    cli = [sys.executable, "-c", "import sys; from auvcosim.cli import main; "
           "sys.exit(main(sys.argv[1:]))", "campaign", str(path), "--workers", "1",
           "--output-dir", str(out), "--quiet"]
    first = subprocess.Popen(cli, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not ((out / "runs.jsonl").exists() and (out / "runs.jsonl").read_text()):
            assert first.poll() is None and time.monotonic() - t0 < 120, first.stderr
            time.sleep(0.05)
        second = subprocess.run(cli, capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        assert "is writing there" in second.stderr
        _, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0 and err == ""
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["supervisor.seed"] for r in rows) == [1, 2, 3, 4]
    assert all(r["status"] == "ok" for r in rows)


# ----------------------------------------------------------------------------- 3. inputs


def _system_with_bank(tmp_path: Path, name: str) -> Path:
    """A copy of ssp/ with a bank of five candidates (the paper's first five) beside its SSD
    (not in resources/)."""
    from auvcosim.model.supervisor import write_bank
    from auvcosim.study.design import paper_bank

    folder = tmp_path / "sys"
    shutil.copytree(REPO / "ssp", folder)
    write_bank(folder / name, paper_bank()[:5])
    return folder


@pytest.mark.parametrize(("bank", "out"), [("runs.csv", "."), ("bank.csv", "runs")])
def test_a_bank_file_is_an_input_the_outputs_never_overwrite(bank, out, tmp_path, capsys):
    """Before: a bank named runs.csv beside the SSD, with --output-dir the system folder, was
    overwritten by the table."""
    system = _system_with_bank(tmp_path, bank)
    if out == "runs":
        (system / "runs").mkdir()
        shutil.move(system / bank, system / "runs" / bank)
        bank = f"runs/{bank}"
    path = spec_file(tmp_path, f'[set]\n"supervisor.bank_file" = "{bank}"\n',
                     head=HEAD.replace(str(REPO / "ssp"), str(system)))
    before = snapshot(system)
    rc = main(["campaign", str(path), "--workers", "1", "--output-dir", str(system)])
    assert_bad_input(rc, capsys, f"would overwrite or remove its input {system / bank}")
    assert snapshot(system) == before


# ----------------------------------------------------------------------------- 4. check = run


def test_a_bank_beside_the_ssd_is_read_by_the_runs_as_by_the_check(tmp_path):
    """Before: it passed the check, then every run failed with "cannot read" (the payload
    carried resources/ only). Now the payload ships the bank the check read, on any worker."""
    system = _system_with_bank(tmp_path, "bank.csv")
    path = spec_file(tmp_path, '[set]\n"supervisor.bank_file" = "bank.csv"\n' + GRID,
                     head=HEAD.replace(str(REPO / "ssp"), str(system)))
    result = run(path, CampaignOptions(workers=1), output_dir=tmp_path / "out")
    assert [r["status"] for r in result.rows] == ["ok", "ok"], [r["message"] for r in result.rows]
    bank = [f"supervisor.bank_file={system / 'bank.csv'}", "supervisor.seed=2"]
    res = simulate(system, RunOptions(engine="native", stop_time=0.1, settings=bank))
    assert result.rows[1]["est_M11"] == float(res["supervisor.M11_hat"][-1])
    assert result.rows[1]["selected"] == int(res["supervisor.selected"][-1])
    # the bank's bytes are part of what the run ids hash
    (system / "bank.csv").write_text((system / "bank.csv").read_text() + "\n")
    assert load_spec(path).runs[0].run_id != result.rows[0]["run_id"]


def test_interfaces_are_checked_as_simulate_checks_them(system_with_fmus, tmp_path, capsys):
    """Before: ``interfaces = { supervisor = "me" }`` passed the check and failed every run."""
    head = (f'system = "{system_with_fmus}"\nengine = "fmi"\nstop_time = 0.1\n'
            'interfaces = { supervisor = "me" }\n')
    rc = main(["simulate", str(system_with_fmus), "--interface", "supervisor=me",
               "--stop-time", "0.1", "--output-file", str(tmp_path / "r.csv"), "--quiet"])
    said = assert_bad_input(rc, capsys, "no Model Exchange interface")
    out = tmp_path / "out"
    rc = main(["campaign", str(spec_file(tmp_path, GRID, head=head)), "--workers", "1",
               "--output-dir", str(out)])
    err = assert_bad_input(rc, capsys, "no Model Exchange interface")
    assert said.split("no Model Exchange")[0].split("supervisor=me: ")[-1] in err
    assert not out.exists()


def test_the_check_costs_per_distinct_value_not_per_run(tmp_path, monkeypatch):
    """Each distinct value is checked once (a numeric random key by its extremes), plus the
    fixed settings and the first and last run whole: the count does not grow with the runs."""
    calls: list[str] = []
    real = spec_module._Checker.check_run

    def counting(self, where, args):
        calls.append(where)
        return real(self, where, args)

    monkeypatch.setattr(spec_module._Checker, "check_run", counting)
    counts = {}
    for n in (5, 400):
        calls.clear()
        body = (f'[grid]\n"supervisor.seed" = [1, 2, 3]\n[random]\nn = {n}\n'
                '"plant.TEx" = { uniform = [-5.0, 5.0] }\n'
                '"plant.TEy" = { choice = [0.0, 1.0] }\n')
        spec = load_spec(spec_file(tmp_path, body, name=f"n{n}.toml"))
        assert len(spec.runs) == 3 * n
        counts[n] = len(calls)
    assert counts[5] == counts[400] == 1 + 3 + 2 + 2 + 2


def test_a_bad_random_extreme_is_caught_by_the_check(tmp_path, capsys):
    """A parameter's own rule is a range, so the smallest and largest sample stand for all."""
    path = spec_file(tmp_path, '[random]\nn = 50\n"plant.M11" = { normal = [1.0, 10.0] }\n')
    out = tmp_path / "out"
    assert_bad_input(main(["campaign", str(path), "--workers", "1", "--output-dir", str(out)]),
                     capsys, "M11")
    assert not out.exists()


# ----------------------------------------------------------------------------- 5. bounds


GRID_8_10 = "[grid]\n" + "".join(f'"plant.{p}" = [{", ".join(str(100.0 + i) for i in range(8))}]\n'
                                 for p in PARAMETER_ORDER) \
    + '"plant.TEx" = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]\n' \
    + '"plant.TEy" = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]\n'


@pytest.mark.parametrize(("body", "args", "match"), [
    (GRID_8_10, [], "1073741824 runs (8 x 8 x 8 x 8 x 8 x 8 x 8 x 8 x 8 x 8), more than "
                    "--max-runs 100000"),
    ('[random]\nn = 1000000000\n"plant.TEx" = { uniform = [0.0, 1.0] }\n', [],
     "1000000000 runs ([random] n = 1000000000)"),
    ('[grid]\n"supervisor.seed" = [1, 2, 3]\n[random]\nn = 4\n'
     '"plant.TEx" = { uniform = [0.0, 1.0] }\n', ["--max-runs", "11"], "12 runs (3 x [random]"),
    (GRID, ["--workers", "1000"], "--workers 1000: more than"),
    (GRID, ["--max-runs", "0"], "--max-runs 0"),
])
def test_bounds_are_checked_by_arithmetic_before_anything_is_built(body, args, match, tmp_path,
                                                                   capsys, monkeypatch):
    """Before: 8^10 runs or n = 10^9 built every run in memory (MemoryError traceback);
    --workers 1000 on 2 cores started 1000 processes."""
    _unreachable(monkeypatch)
    out = tmp_path / "out"
    rc = main(["campaign", str(spec_file(tmp_path, body)), "--output-dir", str(out), *args])
    assert_bad_input(rc, capsys, match)
    assert not out.exists()


def test_the_study_counts_its_runs_by_arithmetic(tmp_path, capsys, monkeypatch):
    """Before: --seeds 1000000 wrote 47 MB of specs, then checked for minutes."""
    from auvcosim.study import runner

    monkeypatch.setattr(runner, "stage", lambda *a, **k: pytest.fail("staged"))
    rc = main(["study", "--seeds", "1000000", "--output-dir", str(tmp_path / "s")])
    err = assert_bad_input(rc, capsys, "more than the limit of 100000")
    limit = runner.max_seeds()
    assert f"at most {limit} seeds" in err
    assert runner.count_runs(limit) <= 100000 < runner.count_runs(limit + 1)


def test_the_cli_documents_the_library_bounds():
    from auvcosim import cli
    from auvcosim.campaign import runner

    assert cli.DEFAULT_MAX_RUNS == spec_module.DEFAULT_MAX_RUNS
    assert cli.MAX_WORKERS_PER_CORE == runner.MAX_WORKERS_PER_CORE


# ----------------------------------------------------------------------------- 7. integers


@pytest.mark.parametrize(("value", "ok"), [(2**31 - 1, True), (0, True), (2**31, False),
                                           (4294967297, False), (-(2**31) - 1, False)])
def test_integers_beyond_32_bits_are_refused_at_the_spec_check(value, ok, tmp_path):
    """Before: --set supervisor.seed=4294967297 ran seed 1 in both FMU kinds and the real
    seed natively, and the campaign row recorded the value that did not run."""
    path = spec_file(tmp_path, f'[grid]\n"supervisor.seed" = [{value}]\n')
    if ok:
        (r,) = load_spec(path).runs
        assert r.factors["supervisor.seed"] == value == r.settings["supervisor"]["seed"]
    else:
        with pytest.raises(spec_module.SettingError, match="32-bit Integer"):
            load_spec(path)


# ----------------------------------------------------------------------------- 11. numbers


BAD_NUMBERS = [
    ('[set]\n"plant.M11" = ' + "9" * 400 + "\n", "[set] plant.M11: expected a finite number, "
     "got an integer of 400 digits"),
    ('[set]\n"supervisor.seed" = ' + "9" * 400 + "\n", "an integer of 400 digits"),
    ('[grid]\n"steps.supervisor" = [' + "1" * 400 + "]\n", "integer of 400 digits"),
    ('[set]\n"plant.TEx" = ' + "9" * 5000 + "\n", "not valid TOML"),
    ('[random]\nn = 3\n"supervisor.seed" = { integers = [0, 9223372036854775807] }\n',
     "supervisor.seed is a 32-bit Integer"),
    ('[random]\nn = 3\n"plant.TEx" = { integers = [0, 9223372036854775808] }\n',
     "64-bit integers"),
    ('[random]\nn = 3\nseed = ' + "9" * 400 + '\n"plant.TEx" = { uniform = [0.0, 1.0] }\n',
     "[random] seed"),
    ('[random]\nn = ' + "9" * 400 + '\n"plant.TEx" = { uniform = [0.0, 1.0] }\n',
     "more than --max-runs"),
    ('[random]\nn = 3\n"plant.TEx" = { uniform = [0.0, ' + "9" * 400 + "] }\n",
     "integer of 400 digits"),
]


@pytest.mark.parametrize(("body", "match"), BAD_NUMBERS)
def test_a_malformed_number_is_one_line(body, match, tmp_path, capsys):
    """Before: 400-digit integers and ``integers = [0, 2^63-1]`` gave tracebacks."""
    out = tmp_path / "out"
    rc = main(["campaign", str(spec_file(tmp_path, body)), "--workers", "1", "--output-dir",
               str(out)])
    err = assert_bad_input(rc, capsys, match)
    assert len(err) < 400
    assert not out.exists()


def test_a_spec_that_is_not_utf8_or_not_a_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(HEAD.encode() + b'title = "\xff\xfe"\n')
    assert_bad_input(main(["campaign", str(bad)]), capsys, "not UTF-8")
    assert_bad_input(main(["campaign", str(tmp_path)]), capsys, "not a regular file")


@pytest.mark.parametrize(("line", "match"), [
    (b'{"run_id": "\xff\xfe"}', "line 2: not UTF-8 text (byte 12)"),
    (b'{"run_id": ', "line 2: not a JSON row"),
    (b'{"run_id": NaN}', "line 2: not a JSON row"),
    (b'[1, 2]', "line 2: not a row of a campaign"),
])
def test_a_corrupt_journal_is_refused_on_resume_with_its_line_number(line, match, previous,
                                                                     tmp_path, capsys):
    """Before: invalid UTF-8 in the journal was a traceback on --resume. A torn last line (no
    newline: a writer killed mid-line) is still ignored; any other bad line is refused, and
    nothing is touched."""
    out = _copy(previous, tmp_path)
    journal = out / "runs.jsonl"
    first, *rest = journal.read_bytes().splitlines(keepends=True)
    journal.write_bytes(first + line + b"\n" + b"".join(rest))
    before = snapshot(out)
    rc = main(["campaign", str(spec_file(tmp_path)), "--workers", "1", "--output-dir", str(out),
               "--resume"])
    err = assert_bad_input(rc, capsys, match)
    assert str(journal) in err and "without --resume" in err
    assert snapshot(out) == before
