"""Bad input, one table: every case is refused before the run with exit 2 and one line that
names the file, component or parameter, on both engines."""

from __future__ import annotations

import pytest
from conftest import assert_bad_input

from auvcosim.cli import main

#: ``auvcosim simulate SYSTEM <args>``: (args, text the one-line message must contain).
BAD_SETTINGS = [
    (["--set", "plant.M99=3"], "M99"),
    (["--set", "plant.M11=-3"], "M11"),
    (["--set", "plant.x0=nan"], "not finite"),
    (["--set", "plant.x"], "COMPONENT.NAME=VALUE"),
    (["--set", "plant.x=1"], "output"),
    (["--set", "plant.Tx=3"], "connected"),
    (["--set", "supervisor.x=1"], "connected"),
    (["--set", "rudder.x=3"], "rudder"),
    (["--set", "supervisor.n_candidates=2.5"], "n_candidates"),
    (["--set", "supervisor.bank_file=/nonexistent/bank.csv"], "bank.csv"),
    (["--set", "supervisor.selection=2"], "selection"),
    (["--set", "supervisor.forgetting=-1"], "forgetting"),
    (["--set", "supervisor.continuous=1"], "needs cost_form = 1"),
    (["--set", "supervisor.refine_fraction=1.5"], "refine_fraction"),
    (["--set", "plant.M22_after=0"], "M22_after"),
    (["--set", "plant.change_time=inf"], "change_time"),
    (["--set", "plant.M11=100", "--set", "plant.M11=101"], "given twice"),
    (["--step", "plant=0.0015"], "multiple"),
    (["--step", "plant=0"], "> 0"),
    (["--step", "plant=-0.001"], "> 0"),
    (["--step", "plant=fast"], "COMPONENT=SECONDS"),
    (["--step", "hull=0.001"], "hull"),
    (["--base-step", "0"], "> 0"),
    (["--stop-time", "-1"], "stop time"),
    (["--stop-time", "0"], "stop time"),
    (["--parameter-set", "plant"], "COMPONENT=FILE.ssv"),
    (["--parameter-set", "hull=x.ssv"], "hull"),
    (["--variant", "squall"], "no variant 'squall'"),
    (["--variant", "payload", "--set", "plant.M33_after=-135"], "M33_after"),
    (["--variant", "payload_baseline", "--set", "plant.change_time=nan"], "change_time"),
    (["--set", "plant.h_int=1e-300"], "h_int"),
    (["--variant", "payload", "--set", "plant.h_int=1e-9"], "h_int"),
    (["--variant", "waves_baseline", "--set", "plant.h_int=1e-300"], "h_int"),
]


@pytest.mark.parametrize("engine", ["native", "fmi"])
@pytest.mark.parametrize(("args", "match"), BAD_SETTINGS)
def test_simulate_refuses_bad_settings(engine, args, match, system_with_fmus, capsys):
    rc = main(["simulate", str(system_with_fmus), "--engine", engine, "--quiet", *args])
    assert_bad_input(rc, capsys, match)


@pytest.mark.parametrize(("args", "match"), [
    (a, m) for a, m in BAD_SETTINGS if a[0] in ("--set", "--parameter-set")])
def test_verify_refuses_the_same_settings(args, match, system_with_fmus, tmp_path, capsys):
    rc = main(["verify", str(system_with_fmus), "--output-dir", str(tmp_path / "v"), *args])
    assert_bad_input(rc, capsys, match)


def _toml_value(text: str) -> str:
    """A ``--set``/``--step`` value as the TOML a campaign spec would hold (a number if it
    reads as one, else a string)."""
    for kind in (int, float):
        try:
            kind(text)
        except ValueError:
            continue
        return text
    return f'"{text}"'


_FLAG_TO_KEY = {"--set": "{}", "--step": "steps.{}", "--parameter-set": "parameter_set.{}"}


@pytest.mark.parametrize(("args", "match"), [
    (a, m) for a, m in BAD_SETTINGS
    if len(a) == 2 and "=" in a[1] and not m.startswith(("COMPONENT", "given"))])
def test_campaign_refuses_the_same_settings(args, match, tmp_path, capsys):
    """A campaign's keys are the ``--set`` / ``--step`` / ``--parameter-set`` targets: the same
    bad values get the same exit 2 naming them, before any run."""
    from conftest import REPO

    key, _, value = args[1].partition("=")
    spec = tmp_path / "c.toml"
    spec.write_text(f'system = "{REPO / "ssp"}"\nengine = "native"\nstop_time = 1.0\n[grid]\n'
                    f'"{_FLAG_TO_KEY[args[0]].format(key)}" = [{_toml_value(value)}]\n')
    rc = main(["campaign", str(spec), "--workers", "1", "--output-dir", str(tmp_path / "o")])
    assert_bad_input(rc, capsys, match)


#: ``auvcosim study <args>``: refused before any run.
BAD_STUDY = [
    (["--seeds", "0"], "--seeds 0"),
    (["--stop-time", "-1"], "--stop-time"),
    (["--stop-time", "nan"], "--stop-time"),
    (["--stop-time", "0.0015"], "not a whole number"),
    (["--workers", "0"], "--workers 0"),
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--scheduler"),
]


@pytest.mark.parametrize(("args", "match"), BAD_STUDY)
def test_study_refuses_bad_options(args, match, tmp_path, capsys):
    out = tmp_path / "study"
    rc = main(["study", "--quick", "--output-dir", str(out), "--quiet", *args])
    assert_bad_input(rc, capsys, match)
    assert not list(out.glob("campaigns/*/runs.jsonl"))  # no campaign started
    assert not (out / "study.json").exists()
