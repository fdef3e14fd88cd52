"""Campaigns: spec checking and expansion, and the same table however the runs are scheduled.

Runs are short (1-3 s simulated, native engine). The references are independent of the
campaign code: ``itertools.product`` for the grid, ``auvcosim simulate`` for a run's metrics,
the closed form of the normalised distance, and above all the campaign itself run another way
(in process vs 2 local workers vs an external scheduler vs killed and resumed), which must give
the bit-identical table.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, assert_bad_input

from auvcosim.campaign import TIMING, CampaignOptions, load_spec, run
from auvcosim.cli import main
from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER
from auvcosim.simulation import RunOptions, simulate

CLI = [sys.executable, "-c", "from auvcosim.cli import console_main; console_main()"]
HEAD = f'system = "{REPO / "ssp"}"\nengine = "native"\n'


def spec_file(folder: Path, body: str, stop_time: float = 1.0, name: str = "c.toml") -> Path:
    path = folder / name
    path.write_text(HEAD + f"stop_time = {stop_time}\n" + body)
    return path


GRID_2X2 = '[grid]\n"supervisor.seed" = [1, 2]\n"supervisor.n_candidates" = [20, 100]\n'


def table(folder: Path) -> list[dict[str, str]]:
    with (folder / "runs.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def journal_ids(folder: Path) -> list[str]:
    ids = []
    for line in (folder / "runs.jsonl").read_text().splitlines():
        try:
            ids.append(json.loads(line)["run_id"])
        except ValueError:
            pass
    return ids


# ----------------------------------------------------------------------------- the spec


def test_grid_is_every_combination_in_spec_order_with_stable_ids(tmp_path):
    path = spec_file(tmp_path, '[set]\n"supervisor.alpha" = 1e-14\n[grid]\n'
                               '"supervisor.seed" = [3, 1]\n"steps.supervisor" = [0.001, 0.002]\n'
                               'parameter_set.supervisor = ["", '
                               f'"{REPO / "ssp/resources/supervisor_paper_cost.ssv"}"]\n')
    spec = load_spec(path)
    grid = {"supervisor.seed": [3, 1], "steps.supervisor": [0.001, 0.002],
            "parameter_set.supervisor": ["", str(REPO / "ssp/resources/supervisor_paper_cost.ssv")]}
    expected = [dict(zip(grid, c, strict=True)) for c in itertools.product(*grid.values())]
    assert [r.factors for r in spec.runs] == expected
    assert spec.factors == list(grid)
    assert [r.index for r in spec.runs] == list(range(8))
    assert len({r.run_id for r in spec.runs}) == 8
    assert [r.run_id for r in load_spec(path).runs] == [r.run_id for r in spec.runs]
    first = spec.runs[0]
    assert first.settings == {"supervisor": {"alpha": 1e-14, "seed": 3}}
    assert first.steps == {"supervisor": 0.001} and first.parameter_sets == {}
    assert set(spec.runs[1].parameter_sets) == {"supervisor"}
    # a changed fixed setting is another run: every id changes
    path.write_text(path.read_text().replace("1e-14", "2e-14"))
    assert not {r.run_id for r in load_spec(path).runs} & {r.run_id for r in spec.runs}


def test_random_samples_are_seeded_in_range_and_crossed_with_the_grid(tmp_path):
    body = ('[grid]\n"supervisor.seed" = [1, 2]\n[random]\nn = 40\nseed = 7\n'
            '"plant.TEx" = { uniform = [-50.0, 50.0] }\n'
            '"supervisor.n_candidates" = { integers = [5, 8] }\n'
            '"supervisor.hysteresis" = { loguniform = [0.01, 0.1] }\n'
            '"plant.TEy" = { choice = [-1.0, 2.0] }\n')
    runs = load_spec(spec_file(tmp_path, body)).runs
    assert len(runs) == 80
    per_seed = [[{k: v for k, v in r.factors.items() if k != "supervisor.seed"}
                 for r in runs if r.factors["supervisor.seed"] == s] for s in (1, 2)]
    assert per_seed[0] == per_seed[1]  # the same samples for every grid point
    tex = [s["plant.TEx"] for s in per_seed[0]]
    assert all(-50 <= v < 50 for v in tex) and len(set(tex)) == 40
    ints = [s["supervisor.n_candidates"] for s in per_seed[0]]
    assert set(ints) == {5, 6, 7, 8} and all(isinstance(v, int) for v in ints)
    hyst = [s["supervisor.hysteresis"] for s in per_seed[0]]
    assert all(0.01 <= v < 0.1 for v in hyst)
    assert {s["plant.TEy"] for s in per_seed[0]} == {-1.0, 2.0}
    again = load_spec(spec_file(tmp_path, body, name="d.toml")).runs
    assert [r.factors for r in again] == [r.factors for r in runs]
    other = load_spec(spec_file(tmp_path, body.replace("seed = 7", "seed = 8"), name="e.toml"))
    assert [r.factors["plant.TEx"] for r in other.runs] != [r.factors["plant.TEx"] for r in runs]
    # a key's samples do not depend on the other keys
    alone = load_spec(spec_file(tmp_path, '[random]\nn = 40\nseed = 7\n'
                                          '"plant.TEx" = { uniform = [-50.0, 50.0] }\n',
                                name="f.toml"))
    assert [r.factors["plant.TEx"] for r in alone.runs] == tex


BAD_SPECS = [
    ('[grid]\n"plant.M99" = [1.0]\n', "plant.M99"),
    ('[grid]\n"rudder.x" = [1.0]\n', "rudder"),
    ('[grid]\n"supervisor.n_candidates" = [2.5]\n', "supervisor.n_candidates"),
    ('[grid]\n"supervisor.n_candidates" = [20.0]\n', "Integer"),
    ('[grid]\n"plant.M11" = ["100"]\n', "plant.M11 is Real"),
    ('[grid]\n"supervisor.seed" = []\n', "[grid] supervisor.seed: empty"),
    ('[grid]\n"supervisor.seed" = 3\n', "supervisor.seed: expected a list"),
    ('[grid]\n"plant.M11" = [100.0, -3.0]\n', "M11"),
    ('[grid]\n"steps.hull" = [0.001]\n', "hull"),
    ('[grid]\n"steps.plant" = [0.0015]\n', "multiple"),
    ('[grid]\n"parameter_set.supervisor" = ["missing.ssv"]\n', "missing.ssv"),
    ('[grid]\nseed = [1]\n', "[grid] seed"),
    ('[set]\n"plant.x" = 1.0\n', "output"),
    ('[set]\n"supervisor.seed" = 1\n[grid]\n"supervisor.seed" = [2]\n', "both fixed"),
    ('[random]\nn = 3\n"plant.TEx" = { gauss = [0.0, 1.0] }\n', "plant.TEx"),
    ('[random]\nn = 0\n"plant.TEx" = { uniform = [0.0, 1.0] }\n', "[random] n"),
    ('[random]\nn = 3\n"plant.TEx" = { uniform = [1.0, 0.0] }\n', "lo < hi"),
    ('[random]\nn = 3\n"supervisor.n_candidates" = { uniform = [5.0, 9.0] }\n', "Integer"),
    ('colour = "blue"\n', "unknown key 'colour'"),
    ('algorithm = "euler"\n', "algorithm"),
    ('[grid\n', "not valid TOML"),
    ('analyses = ["nope"]\n', "unknown analysis 'nope'"),
    ('analyses = "study"\n', "analyses must be a list"),
]


@pytest.mark.parametrize(("body", "match"), BAD_SPECS)
def test_bad_specs_exit_2_naming_the_key(body, match, tmp_path, capsys):
    path = spec_file(tmp_path, body)
    out = tmp_path / "out"
    rc = main(["campaign", str(path), "--workers", "1", "--output-dir", str(out)])
    err = assert_bad_input(rc, capsys, match)
    assert str(path) in err
    assert not (out / "runs.jsonl").exists()  # refused before any run


def test_a_missing_system_or_spec_exits_2(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text('system = "nowhere.ssp"\n')
    assert_bad_input(main(["campaign", str(path), "--workers", "1"]), capsys, "nowhere.ssp")
    assert_bad_input(main(["campaign", str(tmp_path / "none.toml")]), capsys, "none.toml")
    path = spec_file(tmp_path, GRID_2X2)
    assert_bad_input(main(["campaign", str(path), "--workers", "0"]), capsys, "--workers")


# ----------------------------------------------------------------------------- the runs


def test_rows_equal_simulate_and_a_failed_run_is_a_row(tmp_path, capsys):
    path = spec_file(tmp_path, '[grid]\n"plant.TEx" = [0.0, 1e300]\n"supervisor.seed" = [2]\n')
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--workers", "1", "--output-dir", str(out)]) == 1
    ok, failed = table(out)
    assert ok["status"] == "ok" and failed["status"] == "failed"
    assert "non-finite" in failed["message"] and failed["steady_rms_x"] == ""
    assert "1 runs failed" in capsys.readouterr().err
    # the row's metrics are those of `auvcosim simulate` with the same settings
    summ_path = tmp_path / "s.json"
    assert main(["simulate", str(REPO / "ssp"), "--engine", "native", "--stop-time", "1",
                 "--set", "supervisor.seed=2", "--set", "plant.TEx=0", "--quiet",
                 "--summary", str(summ_path)]) == 0
    summ = json.loads(summ_path.read_text())
    assert int(ok["selected"]) == summ["selected"]
    assert int(ok["n_switches"]) == summ["n_switches"]
    assert float(ok["settle_time_0_1m"]) == summ["settle_time_0_1m"]
    for d in ("x", "y", "z", "psi"):
        assert float(ok[f"steady_rms_{d}"]) == summ["steady_error_rms"][d]
        assert float(ok[f"peak_force_{d}"]) == summ["peak_force"][d]
    dist = math.sqrt(sum(((summ["estimates"][p] - NOMINAL[p]) / (BOUNDS[p][1] - BOUNDS[p][0]))
                         ** 2 for p in PARAMETER_ORDER))
    assert float(ok["estimate_distance"]) == pytest.approx(dist, rel=1e-12)
    saved = json.loads((out / "runs" / ok["run_id"] / "summary.json").read_text())
    assert saved["summary"]["steady_error_rms"] == summ["steady_error_rms"]
    # the report: self-contained, with the failed run and its message
    page = (out / "index.html").read_text()
    assert "Failed runs" in page and "non-finite" in page and "data:image/png;base64," in page
    assert "http://" not in page and "https://" not in page


def test_a_baseline_variant_with_the_study_analysis(tmp_path):
    """The controller is found by its model (the baseline's component is ``controller``), and
    ``analyses = ["study"]`` adds the run metrics to each summary."""
    path = tmp_path / "b.toml"
    path.write_text(f'system = "{REPO / "ssp" / "nominal_baseline.ssd"}"\nengine = "native"\n'
                    'stop_time = 0.5\nanalyses = ["study"]\n[grid]\n"controller.Lambda" = [20.0]\n')
    result = run(path, CampaignOptions(workers=1), output_dir=tmp_path / "out")
    (row,) = result.rows
    assert row["status"] == "ok", row["message"]
    res = simulate(REPO / "ssp", RunOptions(engine="native", variant="nominal_baseline",
                                            stop_time=0.5, settings=["controller.Lambda=20"]))
    hats = {p: float(res[f"controller.{p}_hat"][-1]) for p in PARAMETER_ORDER}
    assert {p: row[f"est_{p}"] for p in PARAMETER_ORDER} == hats
    dist = math.sqrt(sum(((hats[p] - NOMINAL[p]) / (BOUNDS[p][1] - BOUNDS[p][0])) ** 2
                         for p in PARAMETER_ORDER))
    assert row["estimate_distance"] == pytest.approx(dist, rel=1e-12)
    assert row["selected"] is None and row["n_switches"] == 0
    saved = json.loads((tmp_path / "out" / "runs" / row["run_id"] / "summary.json").read_text())
    study = saved["summary"]["study"]
    assert study["estimates"] == hats
    assert study["estimate_distance"] == pytest.approx(dist, rel=1e-12)
    applied = np.column_stack([res[f"plant.T{d}_applied"] for d in "xyz"])
    assert sum(study["control_energy"][d] for d in "xyz") == pytest.approx(
        float(np.sum(applied[1:] ** 2) * 1e-3), rel=1e-9)
    # the analysis is part of what the run id hashes
    plain = tmp_path / "p.toml"
    plain.write_text(path.read_text().replace('analyses = ["study"]\n', ""))
    assert load_spec(plain).runs[0].run_id != load_spec(path).runs[0].run_id


@pytest.mark.parametrize("where", ["system in runs/", "spec is runs.csv", "ssv in runs/"])
def test_an_output_folder_that_would_overwrite_an_input_is_refused(where, tmp_path, capsys):
    """The campaign writes its tables into DIR and replaces DIR/runs/: a spec, system or
    parameter set there is refused (exit 2, one line naming it) and left as it was."""
    import shutil

    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    system, ssv, spec = REPO / "ssp", None, tmp_path / "c.toml"
    if where == "system in runs/":
        system = out / "runs" / "sys"
        shutil.copytree(REPO / "ssp", system)
    elif where == "spec is runs.csv":
        spec = out / "runs.csv"
    else:
        ssv = out / "runs" / "paper.ssv"
        shutil.copy(REPO / "ssp" / "resources" / "supervisor_paper_cost.ssv", ssv)
    body = f'system = "{system}"\nengine = "native"\nstop_time = 0.1\n'
    body += f'[set]\n"parameter_set.supervisor" = "{ssv}"\n' if ssv else ""
    spec.write_text(body)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    rc = main(["campaign", str(spec), "--workers", "1", "--output-dir", str(out)])
    assert_bad_input(rc, capsys, "would overwrite or remove its input")
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


@pytest.mark.slow
def test_fmi_runs_contained_with_the_preloaded_model_equal_simulate(system_with_fmus,
                                                                    tmp_path):
    """A campaign on the FMI engine, in its own process (``--workers 1``): its runs are
    contained and their children use the model package the worker preloaded
    (:func:`auvcosim.export.embed.preload`); each run's trace equals, bit for bit, the same run
    of ``simulate`` in this process through the FMUs' own copy. No folder is left behind."""
    from auvcosim.results.summary import read_csv
    from auvcosim.simulation import RunOptions, simulate

    spec = tmp_path / "fmi.toml"
    spec.write_text(f'system = "{system_with_fmus}"\nstop_time = 0.5\n'
                    '[grid]\n"supervisor.seed" = [1, 2]\n')
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.run([sys.executable, "-c", "import sys; from auvcosim.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "campaign", str(spec),
                           "--workers", "1", "--keep-traces", "--output-dir", str(out),
                           "--quiet"], env={**os.environ, "TMPDIR": str(tmp)},
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    for row in table(out):
        trace = read_csv(out / "runs" / row["run_id"] / "results.csv")
        ref = simulate(system_with_fmus, RunOptions(engine="fmi", stop_time=0.5,
                                                    settings=[f"supervisor.seed={row['supervisor.seed']}"]))
        assert trace.dtype.names == ref.data.dtype.names
        for name in ref.names:
            np.testing.assert_array_equal(trace[name], ref[name], err_msg=name)
    assert not [p for p in tmp.rglob("auvcosim-*")]


def test_the_preloaded_model_package_is_the_one_the_fmus_carry(built_fmus, tmp_path):
    """What a worker preloads is, file for file, what every pythonfmu FMU carries under that
    name."""
    import zipfile

    from auvcosim.export import embed

    name, staged = embed.stage(tmp_path)
    ours = {p.name: p.read_bytes() for p in staged.iterdir()}
    for fmu in built_fmus.values():
        assert embed.carries(fmu, name)
        with zipfile.ZipFile(fmu) as z:
            carried = {n.rsplit("/", 1)[1]: z.read(n) for n in z.namelist()
                       if n.startswith(f"resources/{name}/") and not n.endswith("/")}
        assert carried == ours, fmu.name
    assert not embed.carries(tmp_path / "missing.fmu", name)


def test_parquet_holds_the_csv_table_and_traces_are_kept(tmp_path):
    import pyarrow.parquet as pq

    path = spec_file(tmp_path, GRID_2X2)
    result = run(path, CampaignOptions(workers=1, keep_traces=True), output_dir=tmp_path / "out")
    assert result.complete and not result.failed and result.executed == 4
    pa_rows = pq.read_table(tmp_path / "out" / "runs.parquet").to_pylist()
    assert [r["run_id"] for r in pa_rows] == [r["run_id"] for r in result.rows]
    for a, b in zip(pa_rows, table(tmp_path / "out"), strict=True):
        assert a["steady_rms_x"] == float(b["steady_rms_x"])
        assert a["supervisor.seed"] == int(b["supervisor.seed"])
    assert pa_rows == [{c: r.get(c) for c in result.columns} for r in result.rows]
    trace = tmp_path / "out" / "runs" / result.rows[0]["run_id"] / "results.csv"
    assert trace.read_text().startswith("time,")


def test_resume_runs_only_what_is_missing_after_the_spec_grew(tmp_path, capsys):
    path = spec_file(tmp_path, '[grid]\n"supervisor.seed" = [1, 2]\n')
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--workers", "1", "--output-dir", str(out)]) == 0
    before = table(out)
    path.write_text(path.read_text().replace("[1, 2]", "[1, 2, 3]"))
    assert main(["campaign", str(path), "--workers", "1", "--output-dir", str(out),
                 "--resume"]) == 0
    assert "1 run now, 2 already done" in capsys.readouterr().out
    after = table(out)
    assert after[:2] == before and len(after) == 3  # the old rows untouched (timing included)


def _wait_for(predicate, timeout: float, what: str, proc=None) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"{what}: the process ended first ({proc.returncode})")
        if time.monotonic() > end:
            pytest.fail(f"{what}: not within {timeout} s")
        time.sleep(0.1)


@pytest.mark.slow
def test_client_killed_mid_campaign_then_resume_has_every_run_once(tmp_path):
    path = spec_file(tmp_path, '[grid]\n"supervisor.seed" = [1, 2, 3, 4, 5, 6]\n', stop_time=3.0)
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "campaign", str(path), "--workers", "1", "--output-dir",
                             str(out), "--quiet"], cwd=tmp_path)
    try:
        _wait_for(lambda: (out / "runs.jsonl").exists()
                  and len(journal_ids(out)) >= 2, 120, "two runs done", proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = journal_ids(out)
    assert 2 <= len(done) < 6
    with (out / "runs.jsonl").open("a") as f:
        f.write('{"run_id": "torn')  # what a kill in the middle of a write leaves
    assert main(["campaign", str(path), "--workers", "1", "--output-dir", str(out),
                 "--resume", "--quiet"]) == 0
    ids = journal_ids(out)
    assert ids[:len(done)] == done and len(ids) == len(set(ids)) == 6
    rows = table(out)
    assert sorted(r["run_id"] for r in rows) == sorted(ids)
    fresh = tmp_path / "fresh"
    assert main(["campaign", str(path), "--workers", "1", "--output-dir", str(fresh),
                 "--quiet"]) == 0
    assert without_timing(rows) == without_timing(table(fresh))


@pytest.mark.slow
def test_two_local_workers_give_the_sequential_table(tmp_path):
    path = spec_file(tmp_path, GRID_2X2)
    for name, workers in (("seq", "1"), ("two", "2")):
        proc = subprocess.run([*CLI, "campaign", str(path), "--workers", workers,
                               "--output-dir", str(tmp_path / name), "--quiet"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=300, check=False)
        assert proc.returncode == 0, proc.stderr[-2000:]
    seq, two = table(tmp_path / "seq"), table(tmp_path / "two")
    assert without_timing(seq) == without_timing(two)  # text of repr(float): bit-identical
    assert {r["worker"] for r in seq} == {seq[0]["worker"]}
    assert len({r["worker"] for r in two}) == 2 and all(r["worker"].startswith("tcp://")
                                                       for r in two)


# ----------------------------------------------------------------------------- a real cluster


def _start(args, log: Path):
    with log.open("wb") as f:
        return subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)


def _stop(proc, timeout: float = 15.0) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1: ``keeper`` with a
    nanny, ``victim`` without (so killing it kills the worker). Stopped at the end."""
    tmp = tmp_path_factory.mktemp("cluster")
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    sched_file = tmp / "scheduler.json"
    procs = {"scheduler": _start([*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                  "--scheduler-file", str(sched_file)], tmp / "scheduler.log")}
    try:
        _wait_for(sched_file.exists, 60, "dask scheduler")
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                  str(sched_file), "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard",
                  "--death-timeout", "60"]
        procs["keeper"] = _start([*worker, "--name", "keeper"], tmp / "keeper.log")
        procs["victim"] = _start([*worker, "--name", "victim", "--no-nanny"], tmp / "victim.log")
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        _wait_for(lambda: all(b"Starting established connection" in (tmp / f"{w}.log")
                              .read_bytes() for w in ("keeper", "victim")), 120, "two workers")
        yield {"address": address, "procs": procs}
    finally:
        for name in ("victim", "keeper", "scheduler"):
            if name in procs:
                _stop(procs[name])


@pytest.mark.slow
def test_an_external_scheduler_gives_the_sequential_table(cluster, tmp_path):
    path = spec_file(tmp_path, GRID_2X2)
    proc = subprocess.run([*CLI, "campaign", str(path), "--scheduler", cluster["address"],
                           "--output-dir", str(tmp_path / "ext"), "--quiet"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert main(["campaign", str(path), "--workers", "1", "--output-dir",
                 str(tmp_path / "seq"), "--quiet"]) == 0
    ext = table(tmp_path / "ext")
    assert without_timing(ext) == without_timing(table(tmp_path / "seq"))
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in ext)


@pytest.mark.slow
def test_a_worker_killed_mid_campaign_loses_nothing(cluster, tmp_path):
    path = spec_file(tmp_path, '[grid]\n"supervisor.seed" = [1, 2, 3, 4, 5, 6, 7, 8]\n',
                     stop_time=3.0)
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "campaign", str(path), "--scheduler", cluster["address"],
                             "--output-dir", str(out), "--quiet"], cwd=tmp_path)
    try:
        _wait_for(lambda: (out / "runs.jsonl").exists() and len(journal_ids(out)) >= 1, 180,
                  "a first run", proc)
        victim = cluster["procs"]["victim"]
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait(timeout=30)
        at_kill = len(journal_ids(out))
        assert proc.wait(timeout=300) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert at_kill < 8  # runs were still in flight when the worker died
    rows = table(out)
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    ids = journal_ids(out)
    assert len(ids) == len(set(ids)) == 8
    assert main(["campaign", str(path), "--workers", "1", "--output-dir",
                 str(tmp_path / "seq"), "--quiet"]) == 0
    assert without_timing(rows) == without_timing(table(tmp_path / "seq"))


# ----------------------------------------------------------------------------- the bank study


def test_bank_study_section_aggregates_the_campaign_table(tmp_path):
    from auvcosim.analysis import bank_study

    path = spec_file(tmp_path, '[grid]\n"supervisor.n_candidates" = [20, 40]\n'
                               '"supervisor.seed" = [1, 2, 3]\n')
    result = run(path, CampaignOptions(workers=1), output_dir=tmp_path / "camp")
    heading, body = bank_study.section(tmp_path / "camp", tmp_path)
    assert "candidates" in heading and "bank_study.png" not in body
    with (tmp_path / "bank_study.csv").open(newline="") as f:
        agg = list(csv.DictReader(f))
    assert [int(a["n_candidates"]) for a in agg] == [20, 40]
    for a in agg:
        n = int(a["n_candidates"])
        group = [r for r in result.rows if r["supervisor.n_candidates"] == n]
        xyz = [1e3 * math.sqrt(sum(r[f"steady_rms_{d}"] ** 2 for d in "xyz")) for r in group]
        assert float(a["steady_xyz_median"]) == pytest.approx(np.median(xyz), rel=1e-12)
        dist = [r["estimate_distance"] for r in group]
        assert float(a["estimate_distance_p90"]) == pytest.approx(np.percentile(dist, 90),
                                                                  rel=1e-12)
    assert (tmp_path / "bank_study.png").stat().st_size > 1000
