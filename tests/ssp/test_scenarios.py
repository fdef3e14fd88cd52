"""The method's premise in the new scenarios: a candidate equal to the plant is never falsified
(its fictitious error stays zero) when the supervisor sees what the plant did, and only then.

A candidate equal to the plant has the filtered equation error ``w = M^-1 (T - D |v| v) - a``
(paper eq. 20). The plant with thruster limits applies ``sat(T)`` and reports it as
``T*_applied``, so the pair the supervisor filters is still the plant's: ``w = 0``. With a water
current the plant's damping acts on ``v - v_c``: if the supervisor is told ``v_c`` (an ADCP), ``w``
is still 0; if not, ``w = M^-1 D (|v - v_c| (v - v_c) - |v| v)``, the current's own term, and the
true candidate's fictitious error is that filtered (not zero: the issue's "below 1e-6 m under a
current known to the plant only" cannot hold; this test measures what does).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from conftest import known_current_system

from auvcosim.model.parameters import BOUNDS, NOMINAL, PARAMETER_ORDER, vector
from auvcosim.model.supervisor import draw_bank, write_bank
from auvcosim.simulation import RunOptions, simulate

REPO = Path(__file__).resolve().parents[2]
TRUE = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
ROW = 7  # the true candidate's row in the bank
M, D = vector(NOMINAL, "M"), vector(NOMINAL, "D")


def _bank(tmp_path: Path) -> str:
    bank = draw_bank(BOUNDS, 20, 3)
    bank[ROW] = TRUE
    write_bank(tmp_path / "bank.csv", bank)
    return str(tmp_path / "bank.csv")


def _run(system, variant, tmp_path, stop=4.0, settings=()):
    """Native run with the true candidate in the bank; its fictitious error at every point."""
    errors = []

    def observe(k, t, units):
        p = units["supervisor"].core.pending
        if p is not None:
            errors.append(p.E[ROW].copy())

    res = simulate(system, RunOptions(
        engine="native", variant=variant, stop_time=stop,
        settings=[f"supervisor.bank_file={_bank(tmp_path)}", *settings]), observer=observe)
    return res, np.array(errors)


def test_the_true_candidate_stays_unfalsified_under_saturation(tmp_path):
    res, E = _run(REPO / "ssp", "saturation", tmp_path)
    # the limits are hit: the force commanded at t_k-1 is clipped in the one applied up to t_k
    applied, commanded = res["plant.Tx_applied"][1:], res["supervisor.Tx"][:-1]
    assert np.mean(np.abs(commanded) > np.abs(applied) + 1e-9) > 0.2
    assert np.max(np.abs(E)) < 1e-6
    assert res["supervisor.selected"][-1] == ROW


def test_saturation_pairs_the_applied_force_not_the_commanded_one(tmp_path):
    """Teeth: the same run driven by the supervisor's own output (measured_force = 0) pairs
    the unsaturated command with the saturated plant's acceleration."""
    _, E = _run(REPO / "ssp", "saturation", tmp_path, stop=1.0,
                settings=["supervisor.measured_force=0"])
    assert np.max(np.abs(E)) > 1e-3


def test_a_current_known_to_the_supervisor_keeps_the_true_candidate_exact(tmp_path):
    res, E = _run(known_current_system(tmp_path), "current", tmp_path)
    assert np.ptp(res["environment.vc_x"]) > 0.01  # the current varies
    assert np.max(np.abs(E)) < 1e-6
    assert res["supervisor.selected"][-1] == ROW


def test_a_current_unknown_to_the_supervisor_gives_the_true_candidate_the_current_s_term(
        tmp_path):
    """Unknown current: the true candidate's fictitious error is the exact-ZOH filter of
    ``w = M^-1 D (|v - c| (v - c) - |v| v)`` (c: the current held over the interval, v the
    velocity at its end), computed here from the recorded run with scipy's expm, and it is far
    from zero (centimetres: the vehicle's 10 m/s against a current of ~0.5 m/s in D22 = 400)."""
    res, E = _run(REPO / "ssp", "current", tmp_path)
    h, L1, L2 = 1e-3, 25.0, 625.0
    v = np.column_stack([res[f"plant.{d}_dot"] for d in ("x", "y", "z", "psi")])
    c = np.column_stack([res[f"environment.vc_{d}"] for d in "xyz"] + [np.zeros(len(v))])
    phi = scipy.linalg.expm(np.array([[0, 1, 0], [-L2, -L1, 1], [0, 0, 0.0]]) * h)
    z = np.zeros((4, 2))
    expected = [np.zeros(4)]
    for k in range(1, len(v)):
        r = v[k] - c[k - 1]
        w = D * (np.abs(r) * r - np.abs(v[k]) * v[k]) / M
        z = np.array([(phi @ [z[d, 0], z[d, 1], w[d]])[:2] for d in range(4)])
        expected.append(z[:, 0].copy())
    expected = np.array(expected)
    assert len(E) == len(expected)
    np.testing.assert_allclose(E, expected, rtol=1e-7, atol=1e-9)
    assert np.max(np.abs(E)) > 1e-2  # a centimetre or more: the premise fails here


@pytest.mark.parametrize(("delays", "exact"), [((3, 3, 3), True), ((0, 0, 3), False)])
def test_sensor_delays_keep_the_true_candidate_exact_only_if_aligned(tmp_path, delays, exact):
    """A noiseless sensor that delays velocity and acceleration (and, with the acceleration,
    T*_applied) by the same number of samples only delays the fictitious reference: the true
    candidate stays exact. Delaying the acceleration alone breaks the pairing."""
    names = ("position", "velocity", "acceleration")
    quiet = [f"sensor.{k}{d}{s}=0" for k in ("sigma_", "quantum_") for d in ("x", "y", "z", "psi")
             for s in ("", "_dot", "_ddot")] + ["sensor.dropout_velocity=0"]
    delay = [f"sensor.delay_{g}={d}" for g, d in zip(names, delays, strict=True)]
    _, E = _run(REPO / "ssp", "noise", tmp_path, stop=2.0, settings=quiet + delay)
    assert (np.max(np.abs(E)) < 1e-6) == exact, np.max(np.abs(E))
