"""The C FMUs under a comma-decimal locale: a host that sets ``LC_NUMERIC=de_DE.UTF-8`` (as a
German desktop application may) gets the same messages and the same results as under the C
locale, numbers written ``1.5`` and bank files read the same (the FMUs call no
``localeconv``; the layer writes every number of a message in the C locale's form and the bank
reader turns the file's '.' into the locale's point before ``strtod``).

The locale is made with ``localedef`` into a temporary ``LOCPATH`` when the system has none;
the test is skipped, saying so, when no comma locale can be made."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

COMMA_LOCALE = "de_DE.UTF-8"

#: The host: argv[1] the locale to set ("" none), argv[2] the C FMU folder, argv[3] a work
#: folder; prints a JSON object of every message and a digest of the results.
HOST = r'''
import ctypes, hashlib, json, locale, sys
from pathlib import Path
if sys.argv[1]:
    locale.setlocale(locale.LC_NUMERIC, sys.argv[1])
point = locale.localeconv()["decimal_point"]
import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

fmus, work = Path(sys.argv[2]), Path(sys.argv[3])
out = {"point": point}


def slave(model, params, messages):
    path = str(fmus / f"{model}.fmu")
    md = read_model_description(path)
    vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    def log(env, instance, status, category, text):
        messages.append(text.decode())
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier)
    s.cb = cb
    s.instantiate(callbacks=cb, loggingOn=False)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for k, v in params.items():
        ref, typ = vr[k]
        {"Real": s.setReal, "Integer": s.setInteger, "String": s.setString}[typ]([ref], [v])
    try:
        s.exitInitializationMode()
    except FMICallException:
        return None, vr
    return s, vr


def messages_of(model, params, step=None):
    messages = []
    s, vr = slave(model, params, messages)
    if s is not None and step is not None:
        try:
            s.doStep(0.0, step)
        except FMICallException:
            pass
    return messages


header = "M11,D11,M22,D22,M33,D33,M44,D44\n"
(work / "good.csv").write_text(header + "100.5,10.25,109.5,400.18,125.5,10.5,28.8,1.8\n"
                               "90,8,110,395,120,8,30,2\n")
(work / "bad.csv").write_text(header + "100.5,10.25,109.5,-2.5,125.5,10.5,28.8,1.8\n")
(work / "comma.csv").write_text(header + '"100,5",10,109,400,125,10,28.8,1.8\n')
out["messages"] = {
    "Lambda1": messages_of("UnfalsifiedSupervisor", {"Lambda1": -1.5}),
    "hysteresis": messages_of("UnfalsifiedSupervisor", {"hysteresis": -0.25}),
    "bounds": messages_of("UnfalsifiedSupervisor", {"M22_min": 130.5}),
    "bank": messages_of("UnfalsifiedSupervisor", {"bank_file": str(work / "bad.csv")}),
    "comma": messages_of("UnfalsifiedSupervisor", {"bank_file": str(work / "comma.csv")}),
    "step": messages_of("UnfalsifiedSupervisor", {}, step=-0.5),
    "h_int": messages_of("AuvPlant", {"h_int": 1.5e-9}, step=0.25),
    "plant": messages_of("AuvPlant", {"M11": -0.5}),
    "environment": messages_of("Environment", {"gamma": 0.5}),
}
# the good bank's estimates after a few steps, and a short closed loop of the C FMUs
s, vr = slave("UnfalsifiedSupervisor", {"bank_file": str(work / "good.csv")}, [])
for k in range(5):
    s.doStep(k * 0.01, 0.01)
out["estimates"] = s.getReal([vr[n][0] for n in ("M11_hat", "D11_hat", "D22_hat")])
from auvcosim.simulation import RunOptions, simulate
from auvcosim.ssp.pack import pack
ssp = pack(work / "c.ssp", fmu_dir=fmus, system=Path(sys.argv[4]))
res = simulate(ssp, RunOptions(stop_time=1.0))
out["results"] = hashlib.sha256(np.ascontiguousarray(res.data).tobytes()).hexdigest()
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def comma_env(tmp_path_factory) -> dict[str, str]:
    """An environment in which ``setlocale(LC_NUMERIC, COMMA_LOCALE)`` gives ',' as the point."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    probe = ("import locale, sys; locale.setlocale(locale.LC_NUMERIC, sys.argv[1]); "
             "print(locale.localeconv()['decimal_point'])")

    def works(e):
        p = subprocess.run([sys.executable, "-c", probe, COMMA_LOCALE], env=e,
                           capture_output=True, text=True)
        return p.returncode == 0 and p.stdout.strip() == ","

    if works(env):
        return env
    localedef = shutil.which("localedef")
    if localedef is None:
        pytest.skip(f"no {COMMA_LOCALE} locale and no localedef to make one")
    where = tmp_path_factory.mktemp("locales")
    proc = subprocess.run([localedef, "-i", "de_DE", "-f", "UTF-8", str(where / COMMA_LOCALE)],
                          capture_output=True, text=True)
    env["LOCPATH"] = str(where)
    if not works(env):
        pytest.skip(f"{COMMA_LOCALE} cannot be made here (localedef: "
                    f"{(proc.stderr or proc.stdout).strip()[:200]})")
    return env


def _host(env, locale_name, c_fmus, folder: Path) -> dict:
    folder.mkdir(exist_ok=True)
    fmu_dir = Path(c_fmus["AuvPlant"]).parent
    proc = subprocess.run([sys.executable, "-c", HOST, locale_name, str(fmu_dir), str(folder),
                           str(REPO / "ssp" / "SystemStructure.ssd")], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


def test_a_comma_locale_in_the_host_changes_no_message_and_no_result(comma_env, c_fmus,
                                                                      tmp_path):
    plain = _host(comma_env, "", c_fmus, tmp_path / "c")
    comma = _host(comma_env, COMMA_LOCALE, c_fmus, tmp_path / "c")  # the same file names
    assert plain["point"] == "." and comma["point"] == ","
    assert comma["messages"] == plain["messages"]
    assert comma["estimates"] == plain["estimates"]
    assert comma["results"] == plain["results"]
    m = plain["messages"]
    # the numbers as the numpy core writes them (Python's repr), and the bank read with '.'
    assert m["Lambda1"] == ["parameter Lambda1 must be > 0, got -1.5"]
    assert m["bank"] == [f"bank_file {tmp_path / 'c' / 'bad.csv'}, line 2: D22 = -2.5 must "
                         "be > 0"]
    assert m["comma"] == [f"bank_file {tmp_path / 'c' / 'comma.csv'}, line 2: not a number"]
    assert any("h = -0.5 must be > 0" in x for x in m["step"]), m["step"]
    assert any("h_int = 1.5e-09 s splits a 0.25 s step" in x for x in m["h_int"]), m["h_int"]
    assert plain["estimates"][:2] in ([100.5, 10.25], [90.0, 8.0])
