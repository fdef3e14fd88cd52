"""Certified a-priori bounds (auvcosim.analysis.certified): each piece against an independent
reference (python-control impulse responses, scipy quadrature, solve_ivp of the sampled-data
loop, the native engine), and the bounds against simulations of the loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from auvcosim.analysis import certified as cb
from auvcosim.model.variables import NOMINAL

control = pytest.importorskip("control")

ROOT = Path(__file__).resolve().parents[2]
PLANT_M = np.array([NOMINAL[f"M{i}{i}"] for i in range(1, 5)])
PLANT_D = np.array([NOMINAL[f"D{i}{i}"] for i in range(1, 5)])
BOX = {"M11": (90.0, 110.0), "D11": (1.0, 20.0), "M22": (100.0, 120.0),
       "D22": (390.0, 410.0), "M33": (115.0, 135.0), "D33": (1.0, 20.0),
       "M44": (20.0, 40.0), "D44": (1.0, 3.0)}
REF = cb.Reference()
#: The paper's gains at its 1 ms step.
LAW = cb.ControlLaw(25.0, 625.0, 1e-3)
#: The simulations' floor: a position of 10 m moves by at most h |e_d| per step, which rounds
#: away below ulp(10) / 2, so the error settles at up to ulp(10) L1 / (2 h L2) ~ 1e-13..1e-12.
RND = 1e-11


def _l1_numeric(num, den, t_end=1.6, n=120_001):
    t = np.linspace(0.0, t_end, n)
    resp = control.impulse_response(control.tf(num, den), T=t)
    y = np.abs(np.squeeze(resp.outputs))
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


@pytest.mark.parametrize("a,b", [(25.0, 625.0), (20.4, 510.0), (34.7, 868.0)])
def test_l1_gains_match_python_control_impulse_responses(a, b):
    g = cb.l1_gains(a, b)
    assert g.G_e == pytest.approx(_l1_numeric([1.0], [1.0, a, b]), rel=1e-6, abs=1e-9)
    assert g.G_d == pytest.approx(_l1_numeric([1.0, 0.0], [1.0, a, b]), rel=1e-6, abs=1e-9)
    # s^2/(.) = 1 - (a s + b)/(.): the unit impulse plus the smooth part
    smooth = _l1_numeric([-a, -b], [1.0, a, b])
    assert g.G_dd == pytest.approx(1.0 + smooth, rel=1e-6)


def test_overdamped_dynamics_are_refused():
    with pytest.raises(cb.NoBound, match="underdamped"):
        cb.l1_gains(100.0, 625.0)


@pytest.mark.parametrize("amp,C", [(10.0, 0.0), (10.0, -0.5), (3.0, 4.0), (10.0, 2.0)])
def test_fourier_coefficients_match_quadrature(amp, C):
    def g(p):
        q = amp * math.cos(p) + C
        return abs(q) * q

    c, tail = cb.abs_square_coefficients(amp, C, 40)
    pts = [math.acos(-C / amp)] if abs(C) < amp else None
    for n in (0, 1, 2, 3, 7, 40):
        ref = quad(lambda p, n=n: g(p) * math.cos(n * p), 0.0, math.pi, points=pts,
                   epsabs=1e-12 * amp * amp, epsrel=0.0, limit=400)[0] / math.pi
        assert c[n] == pytest.approx(ref, abs=1e-10 * amp * amp)
    # the stated tail bounds the coefficients beyond (checked on the next 200)
    c2, _ = cb.abs_square_coefficients(amp, C, 240)
    assert 2.0 * np.sum(np.abs(c2[41:])) <= tail + 1e-12


def _loop(i, Mh, Dh, h, M=PLANT_M, D=PLANT_D, dist=None):
    return cb.dof_loops(cb.Plant(M, D), cb.Candidate(Mh, Dh), cb.ControlLaw(25.0, 625.0, h), REF,
                        dist or cb.Disturbance())[i]


def _hybrid_reference(loop, t_end, x0):
    """The sampled-data linear error dynamics integrated by solve_ivp, step by step:
    e_dd = u_c(t) + u_h(t_k) - b e_k - a e_d,k (the forcing from the reference directly)."""
    A, B, w = loop.A, loop.B, loop.omega
    DM, DhM = loop.D / loop.M, loop.Dh / loop.M

    def vd(t):
        return A * math.cos(w * t) + B * math.sin(w * t)

    def ad(t):
        return w * (-A * math.sin(w * t) + B * math.cos(w * t))

    def f(v):
        return abs(v) * v

    x = np.array(x0, dtype=float)
    ts, xs = [0.0], [x.copy()]
    n = int(round(t_end / loop.h))
    for k in range(n):
        tk = k * loop.h
        held = -loop.k * ad(tk) - DhM * f(vd(tk)) - loop.b * x[0] - loop.a * x[1]

        def rhs(t, y, held=held):
            return [y[1], ad(t) + DM * f(vd(t) - loop.current_mean) - loop.te0 / loop.M + held]

        sol = solve_ivp(rhs, (tk, tk + loop.h), x, method="DOP853", rtol=1e-11, atol=1e-14,
                        dense_output=True)
        mid = tk + 0.5 * loop.h
        ts.append(mid)
        xs.append(sol.sol(mid))
        x = sol.y[:, -1]
        ts.append(tk + loop.h)
        xs.append(x.copy())
    return np.array(ts), np.array(xs)


@pytest.mark.parametrize("i,h", [(1, 5e-3), (0, 2e-3), (1, 1e-3)])
def test_periodic_response_matches_solve_ivp_to_its_stated_error(i, h):
    Mh = np.array([105.0, 115.0, 120.0, 30.0])
    Dh = np.array([15.0, 405.0, 5.0, 2.0])
    loop = _loop(i, Mh, Dh, h)
    x0, err_e, err_d = cb.periodic_value(loop, np.array([0.0]))
    t_end = 1.6 if h > 1e-3 else 1.2
    ts, xs = _hybrid_reference(loop, t_end, x0[0])
    late = ts >= 1.0  # the initial state's own truncation error has decayed by e^-12
    series, _, _ = cb.periodic_value(loop, ts[late])
    diff = np.abs(series - xs[late])
    assert np.all(diff[:, 0] <= err_e + 1e-9), (diff[:, 0].max(), err_e)
    assert np.all(diff[:, 1] <= err_d + 1e-9), (diff[:, 1].max(), err_d)
    # and the response is not trivially small: the check has teeth
    assert np.abs(xs[late, 0]).max() > 1e3 * (err_e + 1e-9)
    # the certified sup bounds the integrated response
    P = cb.periodic_response(loop, cb.l1_gains(loop.a, loop.b))
    assert np.abs(xs[late, 0]).max() <= P.sup[0] and np.abs(xs[late, 1]).max() <= P.sup[1]
    # and it is tight: within 1 % of the series' max over a whole period
    period = np.linspace(0.0, 2 * math.pi / loop.omega, 700)
    over, _, _ = cb.periodic_value(loop, period)
    assert P.sup[0] <= 1.01 * np.abs(over[:, 0]).max()


@pytest.mark.parametrize("current", [None, (0.5, 0.3, 0.1)])
def test_simulate_fixed_agrees_with_the_native_engine(tmp_path, current):
    from auvcosim.simulation import RunOptions, simulate

    Mh = np.array([102.0, 113.0, 121.0, 25.0])
    Dh = np.array([12.0, 401.0, 9.0, 1.5])
    bank = tmp_path / "bank.csv"
    bank.write_text("M11,D11,M22,D22,M33,D33,M44,D44\n"
                    + ",".join(repr(float(v)) for pair in zip(Mh, Dh, strict=True) for v in pair)
                    + "\n")
    extra = [] if current is None else [f"plant.vc_{d}={v}" for d, v in zip("xyz", current,
                                                                          strict=True)]
    res = simulate(ROOT / "ssp", RunOptions(
        engine="native", stop_time=1.0,
        settings=[f"supervisor.bank_file={bank}", "supervisor.n_candidates=1", *extra]))
    d = res.data
    eta0 = np.array([1.0, 1.0, 0.5, 0.1])
    t, e, ed = cb.simulate_fixed(cb.Plant(PLANT_M, PLANT_D), cb.Candidate(Mh, Dh), LAW, REF,
                                 cb.FixedRun(1.0, eta0, np.zeros(4)),
                                 current=None if current is None else np.array([*current, 0.0]))
    e_native = np.column_stack([d[f"trajectory.{x}_des"] - d[f"plant.{x}"]
                                for x in ("x", "y", "z", "psi")])
    assert len(t) == len(d)
    np.testing.assert_allclose(e[:, 0, :], e_native, rtol=0, atol=1e-9)


def _random_pairs(n, seed):
    rng = np.random.default_rng(seed)
    lo = {p: b[0] for p, b in BOX.items()}
    hi = {p: b[1] for p, b in BOX.items()}
    out = []
    for _ in range(n):
        draw = {p: rng.uniform(lo[p], hi[p]) for p in BOX}
        cand = {p: rng.uniform(lo[p], hi[p]) for p in BOX}
        out.append((np.array([draw[f"M{i}{i}"] for i in range(1, 5)]),
                    np.array([draw[f"D{i}{i}"] for i in range(1, 5)]),
                    np.array([cand[f"M{i}{i}"] for i in range(1, 5)]),
                    np.array([cand[f"D{i}{i}"] for i in range(1, 5)])))
    return out


@pytest.mark.parametrize("h", [1e-3, 2e-3, 5e-3])
def test_bound_holds_for_random_plants_and_candidates(h):
    pairs = _random_pairs(20, seed=int(h * 1e4))
    M, D, Mh, Dh = (np.array([p[j] for p in pairs]) for j in range(4))
    t_end, t_tail = 9.5, 3.0  # the tail covers a period of the reference
    # start on the reference with a small offset: the trapping condition must hold from it
    pos, vel = REF.state(0.0)
    offset = np.array([0.02, -0.02, 0.01, 0.01])
    law = cb.ControlLaw(25.0, 625.0, h)
    t, e, ed = cb.simulate_fixed(cb.Plant(M, D), cb.Candidate(Mh, Dh), law, REF,
                                 cb.FixedRun(t_end, pos - offset, vel, record_from=t_tail))
    z0 = np.concatenate([offset, np.zeros(4)])
    certified = 0
    for j in range(len(pairs)):
        loops = cb.dof_loops(cb.Plant(M[j], D[j]), cb.Candidate(Mh[j], Dh[j]), law, REF,
                             cb.Disturbance())
        st = cb.certify_loop(loops, [(z0, 0.0, t_tail)])
        for i, b in enumerate(st.dofs):  # (RND: the floor of floating-point rounding)
            if not b.certified:
                # only the y DOF (D22/M22 = 3.7 1/s: the plant's own damping acts within the
                # step, which the small-gain argument treats as a disturbance) at h >= 2 ms
                assert h > 1e-3 and b.dof == "y", b.reason
                assert "trapping" in b.reason or "small-gain" in b.reason
                continue
            assert np.abs(e[:, j, i]).max() <= b.tail[0] + RND, (j, i)
            assert np.abs(ed[:, j, i]).max() <= b.tail[1] + RND, (j, i)
        if not st.certified:
            assert st.to_json()["zeta_norm_tail"] is None
            continue
        certified += 1
        zeta = np.sqrt(np.sum(e[:, j] ** 2 + ed[:, j] ** 2, axis=1)).max()
        assert zeta <= st.zeta_tail
        # and it is not vacuous (tight at the paper's 1 ms; the hold's small-gain terms grow
        # with h, so looser at 2 ms)
        assert st.zeta_tail <= (1.5 if h == 1e-3 else 50.0) * zeta
    assert certified >= {1e-3: 20, 2e-3: 15, 5e-3: 0}[h]


def test_constant_disturbance_and_its_bound_hold():
    Mh = np.array([104.0, 112.0, 130.0, 26.0])
    Dh = np.array([8.0, 395.0, 12.0, 2.5])
    te = np.array([50.0, -40.0, 30.0, 2.0])
    pos, vel = REF.state(0.0)
    t, e, ed = cb.simulate_fixed(cb.Plant(PLANT_M, PLANT_D), cb.Candidate(Mh, Dh), LAW, REF,
                                 cb.FixedRun(3.0, pos, vel, record_from=1.5), te=te)
    z0 = np.zeros(8)
    for dist in (cb.Disturbance(te0=te),  # known: in the periodic part
                 cb.Disturbance(te_bound=np.abs(te))):  # unknown, bounded: in the remainder
        loops = cb.dof_loops(cb.Plant(PLANT_M, PLANT_D), cb.Candidate(Mh, Dh), LAW, REF, dist)
        st = cb.certify_loop(loops, [(z0, 0.0, 1.5)])
        assert st.certified
        for i, b in enumerate(st.dofs):
            assert np.abs(e[:, 0, i]).max() <= b.tail[0] + RND
            assert np.abs(ed[:, 0, i]).max() <= b.tail[1] + RND


def test_a_candidate_that_loses_trapping_gets_no_number():
    Mh = np.array([100.0, 2.0, 125.0, 28.8])  # k = 0.018 in y: a 9 m error stays large
    loops = cb.dof_loops(cb.Plant(PLANT_M, PLANT_D), cb.Candidate(Mh, PLANT_D), LAW, REF,
                         cb.Disturbance())
    pos, vel = REF.state(0.0)
    z0 = np.concatenate([pos - np.array([1.0, 1.0, 0.5, 0.1]), vel])
    st = cb.certify_loop(loops, [(z0, 0.0, 5.0)])
    assert not st.certified
    js = st.to_json()
    assert js["status"] == "no certified bound"
    assert js["zeta_norm_tail"] is None and js["zeta_norm_ultimate"] is None
    y = js["dofs"][1]
    assert y["status"] == "no certified bound" and "ultimate_e" not in y
    assert "y:" in js["reasons"][0]


def test_docs_state_each_assumption():
    text = (ROOT / "docs" / "verification.md").read_text(encoding="utf-8")
    flat = " ".join(text.split())
    for a in cb.ASSUMPTIONS:
        assert " ".join(a.split()) in flat, a


# ------------------------------------------------------------------- the verify report


@pytest.fixture(scope="module")
def reports():
    from auvcosim.analysis.verify import VerifyOptions, run_verification

    out = {}
    for name, system, kw in (
            ("te", ROOT / "ssp", {"settings": ["plant.TEx=50", "plant.TEy=-30"],
                                  "te_bound": "5"}),
            ("current", ROOT / "ssp" / "current.ssd", {}),
            ("waves", ROOT / "ssp" / "waves.ssd", {})):
        out[name] = run_verification(system, VerifyOptions(stop_time=6.0, **kw))
    return out


def _held(st):
    for e in st["entries"]:
        if e["value"] is not None:
            assert e["held"], e
            assert e["simulated"] <= e["value"] * (1 + 1e-9) + RND


@pytest.mark.parametrize("name", ["te", "current", "waves"])
def test_verify_certifies_the_bounded_disturbance_variants(reports, name):
    v = reports[name]
    c = v.report["certified"]
    assert c["status"] == "computed"
    s1 = c["statements"][0]
    dist = c["disturbance"]
    if name == "current":
        # 4 sigma = 0.4 m/s of unknown current on y (D22 = 400 at 10 m/s): the quadratic
        # remainder has no small-gain fixed point, and the report says so instead of a number
        assert list(dist["current_mean"][:2]) == [0.5, 0.3] and dist["current_bound"][0] == 0.4
        assert s1["status"] == "no certified bound"
        assert any(r.startswith("y:") for r in s1["reasons"])
        assert s1["zeta_norm_tail"] is None
        x = s1["dofs"][0]
        assert x["status"] == "certified"
    else:
        assert s1["status"] == "certified", s1["reasons"]
    if name == "current":
        # the statement applies only if the run's current stayed within the bound
        vc = np.column_stack([v.result.data[f"environment.vc_{d}"] for d in ("x", "y", "z")])
        assert np.abs(vc - np.array([0.5, 0.3, 0.0])).max() <= 0.4
    _held(s1)
    for st in c["statements"][1:]:
        _held(st)
    assert c["cross_check"]["held"] or name == "current"
    if name == "waves":
        assert dist["T_E_bound"][0] > 0 and dist["T_E_bound"][3] == 0
    if name == "te":
        assert dist["T_E0"][0] == 50.0 and dist["T_E_bound"][1] == 5.0


def test_verify_report_leads_with_the_certified_section(reports, tmp_path):
    from auvcosim.analysis.verify import write_report

    _, h = write_report(reports["te"], tmp_path)
    page = h.read_text(encoding="utf-8")
    assert page.index("Certified bounds") < page.index("The paper&#x27;s bounds") \
        if "&#x27;" in page else page.index("Certified bounds") < page.index("paper's bounds")
    assert "starts after the last switch" in page


def test_verify_refuses_a_bad_te_bound(capsys):
    from auvcosim.cli import main

    assert main(["verify", str(ROOT / "ssp"), "--te-bound", "1,2", "--output-dir",
                 "/nonexistent/x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--te-bound" in err[0]
