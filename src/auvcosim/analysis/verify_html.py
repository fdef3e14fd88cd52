"""The ``auvcosim verify`` page: one function per section, :func:`page` lists them.

Each ``_html_*`` function reads the report's JSON layout (``Verification.report``) and returns
``(title, body)``: the set-up, the error dynamics ``A_C`` of eq. 19, the Lyapunov equation
(eq. 27), chi and its bound (eq. 23, 29), the ultimate bounds against the simulated
``||zeta||`` (eq. 28-30), the linearized loops, the paper's claims and what is and is not
verified. Sections the report does not have (nothing simulated or analysable) are left out.
"""

from __future__ import annotations

import html
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .. import __version__
from ..model.parameters import PARAMETER_ORDER, UNITS
from ..model.variables import DOF
from . import report as rp
from .verify_sections import STATES

__all__ = ["page"]

Section = tuple[str, str]
Report = Mapping[str, Any]
Figures = Mapping[str, str]


def _cplx_rows(eig: np.ndarray, wn: np.ndarray, zeta: np.ndarray) -> list[list[Any]]:
    return [[i + 1, complex(x), w, z] for i, (x, w, z) in enumerate(zip(eig, wn, zeta,
                                                                     strict=True))]


def _html_intro(r: Report, failures: Sequence[str]) -> str:
    ok = not failures
    intro = (f"<p>{'Verified' if ok else 'Verification failed'}: "
             f"system <code>{html.escape(r['system'])}</code>, settings "
             f"<code>{html.escape(' '.join(r['settings']) or '(none)')}</code>.</p>")
    if failures:
        intro += "<ul>" + "".join(f"<li>{html.escape(f)}</li>" for f in failures) + "</ul>"
    return intro + rp.paragraph(
        "Exit codes: 0 verified (A_C Hurwitz, P > 0 solves the Lyapunov equation, the run "
        "completed and every proven bound held on the tail); 1 verification failed (reasons "
        "above); 2 bad input. Claims of the paper that the data contradict are reported below "
        "and do not change the exit code.")


def _steps_text(steps: Mapping[str, float]) -> str:
    return ", ".join(f"{name} {rp.fmt(1e3 * h)} ms" for name, h in steps.items())


def _html_setup(r: Report, figs: Figures) -> Section:
    par = r["parameters"]
    rows = [["Lambda1 [1/s]", par["Lambda1"]], ["Lambda2 [1/s2]", par["Lambda2"]],
            ["T_E [N, N, N, N.m]", ", ".join(rp.fmt(x) for x in par["T_E"])],
            ["Q diagonal", ", ".join(rp.fmt(x) for x in np.diag(par["Q"]))]]
    rows += [[f"plant {k} [{UNITS[k]}]", rp.fmt(val)] for k, val in par["plant"].items()]
    rows += [[f"bounds {k} [{UNITS[k]}]", f"{rp.fmt(lo)} to {rp.fmt(hi)}"]
             for k, (lo, hi) in par["bounds"].items()]
    rows += [[f"supervisor {k}", rp.fmt(val) if isinstance(val, float) else str(val)]
             for k, val in par["supervisor"].items()]
    sim = r["simulation"]
    if sim.get("simulated"):
        rows += [["engine", "native (in-process cores)"],
                 ["communication steps", _steps_text(sim["steps"])],
                 ["final time [s]", rp.fmt(sim["final_time"])]]
    return "Set-up", rp.facts(rows)


def _certified_summary(r: Report, verdicts: list[tuple[str, object]],
                       numbers: list[tuple[str, str]]) -> None:
    """The certified bound for the candidate in the loop, first in the result box: the bound on
    the tail maximum of ||zeta||, what the loop did, their ratio (or that there is none)."""
    c = r.get("certified")
    st = (c or {}).get("statements") or []
    if not st:
        return
    s1 = st[0]
    zeta = next((e for e in s1["entries"] if e["quantity"] == "||zeta||"), None)
    if s1["status"] != "certified" or zeta is None or zeta["value"] is None:
        verdicts.append(("certified bound for the candidate in the loop", False))
        numbers.append(("certified bound on ||zeta||", "none (see Certified bounds)"))
        return
    verdicts.append(("the certified bound held on the simulated tail", zeta["held"]))
    sim = zeta["simulated"]
    numbers.append(("certified bound on the tail max of ||zeta|| (a priori)",
                    rp.fmt(zeta["value"]) + ("" if sim is None else
                                             f" vs {rp.fmt(sim)} simulated"
                                             + ("" if zeta["ratio"] is None else
                                                f" ({rp.fmt(zeta['ratio'])}x)"))))


def _summary(r: Report, failures: Sequence[str]) -> str:
    """The result box: the verdicts and the numbers a reader came for."""
    ac, ly = r["error_dynamics"], r["lyapunov"]
    verdicts: list[tuple[str, object]] = [
        ("verified (exit 0)" if not failures else "verification failed (exit 1)",
         not failures),
        ("A_C of eq. 19 is Hurwitz", ac["hurwitz"]),
        ("P > 0 solves P A_C + A_C^T P = -Q", ly.get("positive_definite")
         if ly.get("solvable") else False)]
    numbers: list[tuple[str, str]] = []
    _certified_summary(r, verdicts, numbers)
    eig = complex(ac["eigenvalues"][0])
    numbers += [("eigenvalues of A_C [1/s]",
                f"{rp.fmt(eig.real)} ± {rp.fmt(abs(eig.imag))}j"),
               ("damping ratio, natural frequency",
                f"{rp.fmt(float(ac['damping_ratio'][0]))}, "
                f"{rp.fmt(float(ac['natural_frequency'][0]))} rad/s")]
    if ly.get("solvable"):
        numbers.append(("||P||_2, Lyapunov residual",
                        f"{rp.fmt(ly['norm'])}, {rp.fmt(ly['residual'])}"))
    b = r.get("bounds")
    if b and not b["tail"]["empty"]:
        proven = [e for e in b["entries"] if e["valid"] and e["chi_source"] == "box"]
        held = all(e["held"] for e in b["entries"] if e["valid"])
        verdicts.append(("every proven bound held on the tail", held))
        tl = b["tail"]
        numbers.append((f"max ||zeta|| on the tail [{rp.fmt(tl['t_tail'])}, "
                        f"{rp.fmt(tl['t_end'])}] s", rp.fmt(b["zeta_norm_max_tail"])))
        if proven:
            best = min(proven, key=lambda e: e["value"])
            numbers.append((f"tightest proven bound ({best['name']})",
                            f"{rp.fmt(best['value'])} ({rp.fmt(best['ratio'])}x the tail "
                            "maximum)"))
    held_claims = [c for c in r.get("claims", ())]
    if held_claims:
        n_ok = sum(bool(c["holds"]) for c in held_claims)
        verdicts.append((f"{n_ok} of {len(held_claims)} of the paper's claims hold",
                         rp.badge(None, unknown=f"{n_ok}/{len(held_claims)}")))
    return rp.summary_box(numbers, verdicts, note=(
        "zeta = [e; e_d] mixes units (m, rad, m/s, rad/s), as in the paper. Details below; "
        "the set-up is the last section."))


def _html_error_dynamics(r: Report, figs: Figures) -> Section:
    ac = r["error_dynamics"]
    body = rp.pre(ac["formula"])
    body += rp.matrix(ac["A_C"], row_labels=STATES, col_labels=STATES, digits=4,
                      caption="A_C (built with control.ss)")
    body += rp.table(_cplx_rows(ac["eigenvalues"], ac["natural_frequency"],
                                ac["damping_ratio"]),
                     header=["#", "eigenvalue", "natural frequency [rad/s]", "damping ratio"],
                     caption="Eigenvalues (control.damp)")
    body += ("<p>" + rp.badge(ac["hurwitz"], "Hurwitz", "not Hurwitz") + html.escape(
        f" max Re = {ac['max_real_part']:.6g}; decay rate {ac['decay_rate']:.6g} 1/s; the "
        f"roots of s^2 + L1 s + L2 agree to {ac['closed_form_max_abs_diff']:.2g}.") + "</p>")
    return "Error dynamics A_C (eq. 19)", body + figs.get("poles", "")


def _html_lyapunov(r: Report, figs: Figures) -> Section:
    ly = r["lyapunov"]
    body = rp.pre(ly["equation"] + "\nclosed form per DOF (A = [[0, 1], [-L2, -L1]], "
                  "Q = diag(q_e, q_ed)):\n  p12 = q_e/(2 L2), p22 = (q_e/L2 + q_ed)/(2 L1), "
                  "p11 = L1 q_e/(2 L2) + (q_e + L2 q_ed)/(2 L1)")
    if not ly.get("solvable"):
        return "Lyapunov equation (eq. 27)", body + rp.paragraph(ly.get("reason", "no solution"))
    body += rp.matrix(ly["P"], row_labels=STATES, col_labels=STATES, digits=5, caption="P")
    rows = [
        ["residual ||P A_C + A_C^T P + Q||_F", ly["residual"]],
        ["relative residual (/ ||Q||_F)", ly["relative_residual"]],
        ["symmetry max|P - P^T|", ly["symmetry_error"]],
        ["positive definite", rp.badge(ly["positive_definite"], "yes", "no")],
        ["eigenvalues of P", ", ".join(rp.fmt(x, 6) for x in ly["eigenvalues"])],
        ["||P||_2", ly["norm"]],
        ["condition number", ly["condition_number"]],
        ["max |P - scipy solve_continuous_lyapunov|", ly["scipy_max_abs_diff"]],
        ["max |P - Kronecker solve|", ly["kron_max_abs_diff"]],
        ["max |P - closed form|", ly.get("closed_form_max_abs_diff")],
        ["method", ly["method"]],
    ]
    body += rp.table(rows, header=["check", "value"], digits=4)
    return "Lyapunov equation (eq. 27)", body


def _html_chi(r: Report, figs: Figures) -> Section:
    c = r["chi"]
    body = rp.paragraph(c["definition"])
    body += rp.paragraph(
        f"Gamma = max ||Mh^-1|| over the box = {c['Gamma']:.6g} 1/kg; T_Emax = "
        f"||T_E|| = {c['T_E_max']:.6g}. The box is the candidate bounds, widened to contain "
        "every bank row; max ||Y e_phi|| over it is exact (rows of Y use disjoint "
        "parameters, and each row is largest at a corner).")
    rows = [[lv["name"], lv["formula"], lv["sup_run"], lv["sup_window"], lv["sup_tail"]]
            for lv in c["levels"].values()]
    body += rp.table(rows, header=["chi level", "formula", "sup over the run [m/s2]",
                                   "sup over the forcing window [m/s2]",
                                   "sup over the tail [m/s2]"])
    pw = c["pointwise"]
    le_sel = all(s["chi_le_selected_bound"] for s in pw.values())
    le_box = all(s["selected_bound_le_box_bound"] for s in pw.values())
    body += rp.paragraph(
        "Pointwise checks of eq. 29 at every sample (both sides): ||chi|| <= selected bound: "
        f"{le_sel}; selected bound <= box bound: {le_box}. Eq. 17 identity (chi from the "
        "regressor vs e_dd + L1 e_d + L2 e, at the supervisor's communication points): max "
        "relative "
        f"error {c['eq17_identity_max_rel_error']:.3g}.")
    return "chi and its bound (eq. 23, 29)", body + figs.get("chi", "")


def _html_certified(r: Report, figs: Figures) -> Section:
    c = r["certified"]
    title = "Certified bounds (a priori, the loop as simulated)"
    body = rp.paragraph(c["definition"])
    if c["status"] == "not covered":
        body += rp.paragraph("Not covered by the certified statement: " + "; ".join(
            c["reasons"]) + ".")
        return title, body + _assumptions(c)
    tg = c["targets_met"]
    body += rp.table([[t["target"], t["limit"], t["measured"], rp.badge(t["met"], "met",
                                                                         "not met")]
                      for t in tg], header=["target", "limit", "measured", ""],
                     caption="Targets (measured by this report)")
    for st in c["statements"]:
        body += f"<h3>{html.escape('Statement ' + st['name'])}</h3>"
        if st["status"] != "certified":
            body += ("<p>" + rp.badge(False, no="no certified bound") + " "
                     + html.escape("; ".join(st["reasons"]) + " (the DOFs that are certified "
                                   "are in the table; ||zeta|| is not)") + "</p>")
        rows = [[e["quantity"], "no certified bound" if e["value"] is None else e["value"],
                 e["ultimate"], e["simulated"], e["ratio"],
                 rp.badge(e["held"], "held", "violated", unknown="-")] for e in st["entries"]]
        cmp_ = st.get("compared_with") or "-"
        body += rp.table(rows, header=["quantity", "bound on the tail", "ultimate (t -> inf)",
                                       "simulated max", "bound / simulated", "on the tail"],
                         caption=f"compared with {cmp_}; computed in {st['seconds']:.3g} s")
        if st.get("grid"):
            body += rp.paragraph(st["grid"]["note"] + ".")
    x = c["cross_check"]
    body += "<h3>Closed-form cross-check</h3>" + rp.paragraph(x["formula"] + ".")
    body += rp.table([[d["dof"], d["e"], d["e_dot"]] for d in x["dofs"]]
                     + [["||zeta||", x["zeta_norm"], ""]],
                     header=["DOF", "|e| bound", "|e_dot| bound"],
                     caption=f"simulated tail max ||zeta|| {rp.fmt(x['simulated'])}, ratio "
                             f"{rp.fmt(x['ratio'])}")
    body += rp.paragraph(
        f"Bounds computed in {c['seconds']:.3g} s; the corners simulated in "
        f"{c['corner_seconds']:.3g} s. Disturbance: {c['disturbance']['source']}.")
    chk = c["disturbance"].get("run_current_check")
    if chk:
        body += "<p>" + rp.badge(chk["held"], "assumption held on the run",
                                 "assumption violated on the run") + " " + html.escape(
            "The run's current (a check of the assumption, not an input of the bound): largest "
            "deviation from the mean " + ", ".join(rp.fmt(x) for x in chk["max_deviation"])
            + " m/s (bound " + ", ".join(rp.fmt(x) for x in chk["bound"]) + "); largest "
            "|c(t + d) - c(t)| / sqrt(d) over lags d = 2^j h up to 1 s "
            + ", ".join(rp.fmt(x) for x in chk["max_holder_ratio"]) + " (Hoelder constant "
            + ", ".join(rp.fmt(x) for x in chk["holder"]) + ").") + "</p>"
    body += rp.paragraph(c["before_the_statement"])
    return title, body + _assumptions(c)


def _assumptions(c: Report) -> str:
    return ("<p>Assumptions of every certified statement:</p><ul>"
            + "".join(f"<li>{html.escape(a)}</li>" for a in c["assumptions"]) + "</ul>")


def _html_bounds(r: Report, figs: Figures) -> Section:
    b = r["bounds"]
    tl = b["tail"]
    body = rp.paragraph(tl["definition"])
    body += rp.paragraph(
        f"Tail [{tl['t_tail']:.4g}, {tl['t_end']:.4g}] s, forcing window from "
        f"{tl['t_forcing']:.4g} s (tau = {tl['time_constant']:.4g} s, last switch "
        f"{tl['last_switch']:.4g} s). ||zeta(0)|| = {b['zeta_norm_initial']:.4g}, "
        f"max ||zeta|| over the run {b['zeta_norm_max_run']:.4g}, over the tail "
        f"{rp.fmt(b['zeta_norm_max_tail'])}. ||P B|| = {rp.fmt(b['norm_PB'])}, "
        f"sqrt(lambda_max(P)/lambda_min(P)) = {rp.fmt(b['level_set_factor'])}, "
        f"lambda_min(Q) = {b['lambda_min_Q']:.4g}, gamma_1 = "
        f"{r['peak_to_peak_gain']['gain']:.6g} (quadrature error "
        f"{r['peak_to_peak_gain']['quadrature_error_estimate']:.2g}).")
    rows = [[e_["name"], e_["formula"], e_["chi_source"] or "-", e_["chi_max"], e_["value"],
             rp.badge(e_["valid"], "proven", "not a bound"), e_["zeta_tail_max"],
             rp.badge(e_["held"], "held", "violated") if e_["valid"] else
             rp.badge(None, unknown="not tested (no bound)"), e_["ratio"]]
            for e_ in b["entries"]]
    body += rp.table(rows, header=["bound", "formula", "chi from", "chi_max [m/s2]",
                                   "value", "status", "max ||zeta|| on the tail",
                                   "on the tail", "value / max"])
    body += "<ul>" + "".join(
        f"<li><b>{html.escape(e_['name'])}</b>: {html.escape(e_['assumptions'])}</li>"
        for e_ in b["entries"] if e_["chi_source"] in (None, "box")) + "</ul>"
    ft = b["finite_time_peak_to_peak"]
    body += ("<p>" + rp.badge(ft["held"], "held", "violated") + " " + html.escape(
        f"{ft['statement']}: max ||zeta|| / envelope = {ft['max_ratio']:.4g} from "
        f"t1 = {ft['t1']:.4g} s.") + "</p>")
    return ("The paper's bounds: ultimate bounds vs the simulated ||zeta|| (eq. 28-30)",
            body + figs.get("zeta", ""))


def _html_linearization(r: Report, figs: Figures) -> Section:
    li = r["linearization"]
    body = rp.paragraph(li["method"])
    body += rp.paragraph(
        f"Points t = {', '.join(rp.fmt(x) for x in li['t'])} s. Linearized plant vs "
        f"analytic Jacobian: max deviation {li['plant_jacobian_max_abs_diff']:.2g}; closed "
        f"loops: {li['closed_loop_jacobian_max_abs_diff']:.2g}; the linearized closed loop "
        f"with the true parameters equals A_C to "
        f"{li['true_parameters_jacobian_vs_A_C_max_abs_diff']:.2g} at every point.")
    mr = li["candidates_max_real_part"]
    bank = r["bank"]
    rows = [[i, *(rp.fmt(x, 5) for x in bank[i]), float(np.max(mr[i])),
             float(np.min(mr[i])), rp.badge(bool(li["candidates_hurwitz_all"][i]),
                                            "yes", "no")]
            for i in range(len(mr))]
    body += rp.table(rows, header=["candidate", *PARAMETER_ORDER, "max Re (worst point)",
                                   "max Re (best point)", "Hurwitz at all points"])
    w = li["worst"]
    body += rp.paragraph(
        f"Worst case in the bank: max Re = {w['max_real_part']:.5g} (candidate "
        f"{w['candidate']}, t = {w['t']:.4g} s). Worst case over the whole candidate box "
        "(41 x 41 grid per DOF) at each point: "
        + ", ".join(rp.fmt(x, 5) for x in li["box_worst_max_real_part"])
        + f". Selected candidate at the points: {li['selected_at_points']}.")
    il = li["in_loop"]
    body += rp.paragraph(
        "The candidate actually in the loop: " + il["method"] + ". Closed loops vs analytic "
        f"Jacobian: max deviation {il['jacobian_max_abs_diff']:.2g}.")
    rows = [[rp.fmt(t, 4), " / ".join(str(int(r)) for r in il["rows_per_dof"][j]),
             *(rp.fmt(x, 5) for x in il["max_real_part_per_dof"][j]),
             rp.badge(bool(il["max_real_part"][j] < 0), "yes", "no")]
            for j, t in enumerate(li["t"])]
    body += rp.table(rows, header=["t [s]", "rows x / y / z / psi (-1: continuous)",
                                   *(f"max Re {d}" for d in DOF), "Hurwitz"])
    return "Linearized plant and candidate closed loops", body


def _html_claims(r: Report, figs: Figures) -> Section:
    rows = [[c["claim"], c["paper"], c["measured"], c["criterion"],
             rp.badge(c["holds"])] for c in r["claims"]]
    body = rp.table(rows, header=["claim", "paper", "measured", "criterion", "verdict"])
    notes = [c for c in r["claims"] if c.get("note")]
    body += "<ul>" + "".join(f"<li><b>{html.escape(c['claim'])}</b>: "
                             f"{html.escape(c['note'])}</li>" for c in notes) + "</ul>"
    return "The paper's claims", body + figs.get("costs", "") + figs.get("errors", "")


def _html_scope(r: Report, figs: Figures) -> Section:
    return "What is and is not verified", rp.paragraph(
        "All analysis is of the continuous-time error dynamics of eq. 19 evaluated on the "
        "sampled simulation (plant RK4, force held over each supervisor step): chi is evaluated "
        "on both sides of each sample but not between samples; frozen-time linearizations are "
        "evidence, not a proof, for the time-varying switched loop; the claims are measured "
        "over the simulated horizon only.")


#: The page's sections in order, each with the report key it needs (``None``: always shown).
SECTIONS: tuple[tuple[str | None, Callable[[Report, Figures], Section]], ...] = (
    ("certified", _html_certified),
    (None, _html_error_dynamics),
    (None, _html_lyapunov),
    ("chi", _html_chi),
    ("bounds", _html_bounds),
    ("linearization", _html_linearization),
    ("claims", _html_claims),
    (None, _html_scope),
    (None, _html_setup),
)


def page(report: Report, failures: Sequence[str], figs: Figures) -> str:
    """The self-contained HTML page of a verification (``figs`` from
    :func:`auvcosim.analysis.verify_figures.figures`)."""
    sections = [fn(report, figs) for key, fn in SECTIONS if key is None or key in report]
    return rp.html_page("auvcosim stability verification", sections,
                        intro=_html_intro(report, failures),
                        summary=_summary(report, failures),
                        footer=f"auvcosim {__version__}; python-control analysis of section 4.4 "
                               "of Rasul and Mukherjee (JEMS 2024)")
