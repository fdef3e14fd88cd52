"""``benchmarks/run.py`` at its smoke size (``--quick``): it runs to the end in one process, exits
cleanly and writes every figure it promises, each a sane positive number. No timing is asserted
(the machine is shared; the figures are for the report, not for pass/fail)."""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ENGINES = ("native", "fmi-gauss-seidel", "fmi-jacobi")
FMUS = ("plant", "supervisor", "trajectory")


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """(report dict, stdout) of one ``--quick`` run, in a scratch working directory."""
    tmp = tmp_path_factory.mktemp("bench")
    out = tmp / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "run.py"), "--quick", "--json", str(out)],
        cwd=tmp, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout


@pytest.mark.slow
def test_quick_run_reports_every_section(quick):
    report, stdout = quick
    assert set(report) >= {"meta", "scenario", "fmu_step", "supervisor_scaling", "memory",
                           "contained", "targets"}
    for e in report["contained"]["cases"].values():
        assert _positive(e["in_process_s"]) and _positive(e["contained_s"])
    assert report["meta"]["quick"] is True and report["meta"]["cpus"] >= 1
    for title in ("Scenario", "One communication step per FMU", "Supervisor step vs candidates",
                  "Supervisor step per mode", "Memory", "Contained runs", "Targets"):
        assert title in stdout


@pytest.mark.slow
def test_scenario_figures(quick):
    sc = quick[0]["scenario"]
    assert sc["n_points"] == round(sc["stop_time"] / sc["base_step"]) > 0
    runs = sc["runs"]
    for name in ENGINES:
        e = runs[name]
        assert e["status"] == "ok" and e["runs"] >= 1, e
        for key in ("wall_s", "loop_s", "real_time_factor", "ratio_to_native", "step_us"):
            assert _positive(e[key]), (name, key, e[key])
        assert e["loop_s"] <= e["wall_s"]
    # each ratio is its engine's measured wall time over the native engine's, in the same run
    for name in ENGINES:
        assert runs[name]["ratio_to_native"] == pytest.approx(
            runs[name]["wall_s"] / runs["native"]["wall_s"], rel=1e-12), name
    fmpy = runs["fmpy-simulate_ssp"]  # runs, but not our system: said so, measured anyway
    assert fmpy["notes"] and fmpy["status"].startswith(("ran", "failed"))
    if fmpy["status"].startswith("ran"):
        assert _positive(fmpy["wall_s"])
        assert fmpy["checks"]["unconnected_TE_follow_supervisor_Tpsi"] is True
    if importlib.util.find_spec("libcosimpy") is not None:
        for name in ("libcosim", "libcosim-no-observer", "libcosim-one-cpu"):
            e = runs[name]
            assert e["status"] == "ok", e
            assert _positive(e["wall_s"]) and _positive(e["ratio_to_native"])
        # like with like: libcosim ran the same system as our jacobi run
        assert runs["libcosim"]["max_abs_diff_plant_x_vs_jacobi"] < 1e-9


@pytest.mark.slow
def test_fmu_step_and_supervisor_scaling_figures(quick):
    report = quick[0]
    for name in FMUS:
        e = report["fmu_step"][name]
        for engine in ("fmi", "native"):
            assert _positive(e[engine]["step_us"]), (name, engine)
            assert all(e[engine][k] >= 0 for k in ("set_us", "get_us", "do_step_us"))
        assert _positive(e["ratio"])
    sizes = report["supervisor_scaling"]["sizes"]
    assert list(sizes) == ["20", "100", "1000", "5000"]
    for e in sizes.values():
        assert _positive(e["native_us"]) and _positive(e["fmi_us"])
        assert _positive(e["native_ratio_to_20"]) and _positive(e["fmi_ratio_to_20"])
    for e in sizes.values():  # each ratio is that size's time over the 20-candidate time
        assert e["native_ratio_to_20"] == pytest.approx(e["native_us"] / sizes["20"]["native_us"],
                                                        rel=1e-12)
        assert e["fmi_ratio_to_20"] == pytest.approx(e["fmi_us"] / sizes["20"]["fmi_us"],
                                                     rel=1e-12)
    modes = report["supervisor_scaling"]["modes"]
    assert {"paper", "per DOF", "Gram, per DOF", "refinement, per DOF",
            "continuous, per DOF"} <= set(modes)
    for e in modes.values():
        assert list(e) == ["20", "1000", "5000"]
        assert all(_positive(v["us"]) and _positive(v["ratio_to_paper"]) for v in e.values())
    for e in modes.values():  # each ratio is that mode's time over the paper mode's, per size
        for size, v in e.items():
            assert v["ratio_to_paper"] == pytest.approx(v["us"] / modes["paper"][size]["us"],
                                                        rel=1e-12)


@pytest.mark.slow
def test_memory_and_targets(quick):
    report = quick[0]
    run, rep = report["memory"]["run"], report["memory"]["repeated_runs"]
    assert _positive(run["tracemalloc_peak_mib"]) and _positive(run["ru_maxrss_mib"])
    assert run["tracemalloc_peak_mib"] >= run["result_mib"] > 0
    assert rep["runs"] >= 2 and len(rep["rss_mib"]) == rep["runs"] // rep["sample_every"] + 1
    assert all(_positive(rss) for _, rss in rep["rss_mib"])
    assert math.isfinite(rep["slope_kib_per_run"])
    assert rep["temp_entries_left"] == 0  # every extraction removed
    for engine in ("native", "fmi"):
        assert _positive(run["fresh_process"][engine]["peak_rss_mib"])
    targets = report["targets"]
    assert len(targets) >= 5
    for t in targets:
        assert set(t) >= {"target", "value", "goal", "met"}
        assert t["met"] in (True, False, None)


@pytest.mark.slow
def test_campaign_benchmark_quick_run(tmp_path):
    """``benchmarks/campaign.py --quick``: runs to the end and reports sane figures (no timing
    asserted), and the 1- and 2-worker tables are equal."""
    out = tmp_path / "campaign.json"
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "campaign.py"), "--quick", "--json", str(out)],
        cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(out.read_text())
    for key in ("loop_s", "campaign_1_s", "campaign_1_uncontained_s", "campaign_2_s",
                "campaign_2_with_startup_s", "mean_run_s", "speedup_2"):
        assert _positive(report[key]), key
    for key in ("overhead_1_pct", "overhead_2_pct", "containment_pct"):
        assert math.isfinite(report[key]), key
    assert report["tables_equal"] is True and report["tables_equal_contained_or_not"] is True
    assert "Campaign benchmark" in proc.stdout and "targets" in proc.stdout


@pytest.mark.slow
def test_peers_benchmark_smoke_run(tmp_path):
    """``benchmarks/peers.py`` at a tiny size: every contestant runs (or is reported absent
    with its reason), every ratio is a positive number or says why it is missing."""
    out, md = tmp_path / "peers.json", tmp_path / "peers.md"
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "peers.py"), "--repeat", "1",
         "--stop-time", "0.2", "--json", str(out), "--markdown", str(md)],
        cwd=tmp_path, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(out.read_text())
    expected = {"cli", "cli_csv", "cli_me", "libcosim", "api", "api_contained",
                "api_stepping", "me_stepping", "pythonfmu_python", "pythonfmu_c"}
    assert expected <= set(report["seconds"])
    assert all(_positive(v) for v in report["seconds"].values())
    for key in ("c_floor", "ecos"):
        assert key in report["seconds"] or report["absent"][key]
    for r in report["ratios"]:
        assert (_positive(r["ratio"]) and isinstance(r["met"], bool)) or r["why"], r
    assert _positive(report["imports"]["simulate"]) and report["imports"]["top_level"]
    assert "| ratio | measured | target | met |" in md.read_text()
