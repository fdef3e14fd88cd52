"""``auvcosim reproduce``: the paper's experiment, its tables, figures and claims, measured.

Runs the paper's scenario (20 candidates drawn uniformly in the bounds of Tables 1 and 2, 20 s,
L1 = 25, L2 = 625, eta(0) = [1, 1, 0.5, 0.1]) with the working defaults, the paper's own cost
weighting (alpha = 1e-8) beside it, and a study of the supervisor's communication step, and
writes ``index.html`` with everything, the figures as PNG, and the numbers as JSON/CSV. The
section "Beyond the paper" (the supervisor's modes, a changing plant) is
:mod:`auvcosim.analysis.beyond`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .. import packaged
from ..errors import RunInterrupted
from ..files import write_atomic
from ..model.parameters import (
    BOUNDS,
    NOMINAL,
    PAPER_COST,
    PAPER_ESTIMATES,
    PARAMETER_ORDER,
    SUPERVISOR_DEFAULTS,
    UNITS,
)
from ..model.variables import DOF
from ..progress import Stages
from ..results.summary import (
    summary,
    tracking_error,
    write_csv,
    write_json,
    write_rows,
    write_summary,
)
from ..ssp.read import load_system
from . import bank_study as bank_study_
from . import claims as claims_
from . import report
from .bank import BankRecorder
from .beyond import beyond as beyond_section
from .claims import PAPER_CONVERGENCE_TIME, verdict
from .roles import SHIPPED_NAMES, loop_names, simulate_by_role

__all__ = ["run_scenario", "step_study", "reproduce"]

STUDY_STEPS = (1e-3, 2e-3, 5e-3, 1e-2)
STUDY_SEEDS = (1, 2, 3, 4)


def run_scenario(system, settings=(), steps=None, record_costs=False):
    """One run on the native engine (it agrees with the FMUs to 1e-9, see tests/cosim/test_master.py
    and it exposes every candidate's cost); returns (result, summary, (t, J) or None, bank).

    ``settings`` and ``steps`` name the components as the shipped loop does
    (``supervisor.seed=2``); the result's columns are named so too, whatever the system calls
    its components (:mod:`auvcosim.analysis.roles`)."""
    names = loop_names(system)
    sup = names["supervisor"]
    rec = BankRecorder(sup) if record_costs else None
    banks = {}

    def observer(k, t, units):
        if k == 0:
            banks["bank"] = units[sup].core.bank.copy()
        if rec is not None:
            rec(k, t, units)

    res = simulate_by_role(system, settings, steps, names, observer=observer)
    summ = summary(res.data, res.wall_time_s, roles=SHIPPED_NAMES)
    return res, summ, ((res["time"], rec.arrays()["J"]) if rec else None), banks.get("bank")


def _settle_match(ref: dict, s: dict) -> bool:
    """Same candidate, settle time (0.1 m) within 20 ms and steady errors within 25 %."""
    if s["selected"] != ref["selected"] or s["settle_time_0_1m"] is None:
        return False
    if abs(s["settle_time_0_1m"] - ref["settle_time_0_1m"]) > 0.02:
        return False
    return all(abs(s["steady_error_rms"][d] - ref["steady_error_rms"][d])
               <= 0.25 * ref["steady_error_rms"][d] + 1e-6 for d in ("x", "y"))


def step_study(system, steps=STUDY_STEPS, seeds=STUDY_SEEDS) -> list[dict]:
    """Selection, settle time and steady error against the supervisor's step, per seed."""
    rows = []
    for seed in seeds:
        ref = None
        for h in steps:
            _, s, _, _ = run_scenario(system, settings=[f"supervisor.seed={seed}"],
                                      steps={"supervisor": h})
            ref = ref or s
            rows.append({
                "seed": seed, "supervisor_step_ms": round(h * 1e3, 6),
                "selected": s["selected"], "n_switches": s["n_switches"],
                "settle_time_0_1m": s["settle_time_0_1m"], "settle_time_1cm": s["settle_time_1cm"],
                "steady_rms_x_mm": 1e3 * s["steady_error_rms"]["x"],
                "steady_rms_y_mm": 1e3 * s["steady_error_rms"]["y"],
                "matches_1ms": _settle_match(ref, s),
            })
    return rows


# ----------------------------------------------------------------------------- figures


def _figures(res, t_J, out: Path) -> list[str]:
    """Figures 3 to 7 and the costs, as embedded ``<figure>`` HTML; each also saved as PNG."""
    d, t = res.data, res.data["time"]
    html = []

    def save(fig, name, caption):
        html.append(report.figure(fig, caption, dpi=110, save_to=out / name))

    for fig_no, prefix, title in ((3, "M", "mass"), (4, "D", "damping")):
        fig = report.new_figure(7, 7)
        axes = fig.subplots(4, 1, sharex=True)
        for ax, i in zip(axes, range(1, 5), strict=True):
            p = f"{prefix}{i}{i}"
            ax.plot(t, d[f"supervisor.{p}_hat"], color=report.PALETTE[5], lw=1.6,
                    label="estimate in the loop")
            ax.axhline(NOMINAL[p], color="k", ls="--", lw=1.2, label="the plant (nominal)")
            ax.axhline(PAPER_ESTIMATES[p], color=report.PALETTE[6], ls=":", lw=1.4,
                       label="the paper's estimate")
            ax.set_ylabel(f"{p} [{UNITS[p]}]")
            ax.set_ylim(*BOUNDS[p])
        axes[0].legend(fontsize=7, loc="upper right")
        axes[0].set_xscale("symlog", linthresh=0.1)
        axes[0].set_xlim(0.0, t[-1])
        axes[-1].set_xlabel("time [s] (symlog)")
        fig.suptitle(f"Figure {fig_no}: {title} parameter switching")
        save(fig, f"fig{fig_no}_{title}_switching.png",
             f"Figure {fig_no}: {title} estimates of the candidate in the loop")

    fig = report.new_figure(7, 7)
    axes = fig.subplots(4, 1, sharex=True)
    for ax, dof in zip(axes, DOF, strict=True):
        ax.plot(t, d[f"plant.{dof}"], color=report.PALETTE[1], lw=2.4, label="vehicle")
        ax.plot(t, d[f"trajectory.{dof}_des"], color="k", ls=(0, (4, 3)), lw=1.1,
                label="desired", zorder=3)
        ax.set_ylabel(dof + (" [rad]" if dof == "psi" else " [m]"))
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Figure 5: tracking per DOF")
    save(fig, "fig5_tracking.png", "Figure 5: tracking along x, y, z and psi")

    fig = report.new_figure(5.5, 5.5)
    ax = fig.add_subplot()
    ax.plot(d["plant.x"], d["plant.y"], color=report.PALETTE[1], lw=2.4, label="vehicle")
    ax.plot(d["trajectory.x_des"], d["trajectory.y_des"], color="k", ls=(0, (4, 3)), lw=1.1,
            label="desired", zorder=3)
    ax.plot(d["plant.x"][:1], d["plant.y"][:1], "o", color=report.PALETTE[6],
            label="start of the vehicle")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend()
    ax.set_title("Figure 6: circular trajectory")
    save(fig, "fig6_circle.png", "Figure 6: the circle in the x-y plane")

    err = tracking_error(d)
    fig = report.new_figure(7, 4)
    ax = fig.add_subplot()
    for i, dof in enumerate(DOF):
        ax.semilogy(t, np.abs(err[:, i]) + 1e-12, lw=1,
                    label=f"error in {dof}" + (" [rad]" if dof == "psi" else " [m]"))
    ax.semilogy(t, np.linalg.norm(err, axis=1) + 1e-12, "k", lw=1.5, label="norm of the error")
    ax.axhline(0.1, color="0.5", ls="--", lw=0.8)
    ax.axhline(0.01, color="0.5", ls=":", lw=0.8)
    ax.axvline(PAPER_CONVERGENCE_TIME, color=report.PALETTE[6], ls=":", lw=1.2,
               label="the paper's 7 s")
    ax.set_ylim(1e-8, 10)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tracking error |eta_des - eta| [m, rad]")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title("Figure 7: error convergence")
    save(fig, "fig7_error.png", "Figure 7: tracking error (log scale), 0.1 m and 1 cm lines")

    if t_J is not None:
        tj, J = t_J
        fig = report.new_figure(7, 4)
        ax = fig.add_subplot()
        ax.semilogy(tj[1:], J[1:] + 1e-300, lw=0.8, color=report.PALETTE[2], alpha=0.8)
        ax.plot([], [], color=report.PALETTE[2], label="every candidate")
        ax.semilogy(t[1:], d["supervisor.J_selected"][1:] + 1e-300, "k", lw=2,
                    label="the candidate in the loop")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("cost J_i(t), eq. 31 [1]")
        ax.set_title(f"Costs of all {J.shape[1]} candidates "
                     f"(final: {int(d['supervisor.selected'][-1])})")
        ax.legend()
        save(fig, "costs.png", "Cost J_i(t) of every candidate; black: the one in the loop")
    return html


# ----------------------------------------------------------------------------- tables


def _parameter_table(summ: dict) -> list[dict]:
    rows = []
    for p in PARAMETER_ORDER:
        est = summ["estimates"][p]
        rows.append({
            "parameter": p, "unit": UNITS[p], "nominal": NOMINAL[p], "min": BOUNDS[p][0],
            "max": BOUNDS[p][1], "estimate": est, "abs_error": abs(est - NOMINAL[p]),
            "paper_estimate": PAPER_ESTIMATES[p],
            "paper_abs_error": abs(PAPER_ESTIMATES[p] - NOMINAL[p]),
        })
    return rows


def _nearness(bank: np.ndarray, selected: int) -> dict:
    """Distance of each candidate to nominal, normalised by the bound widths; rank of the
    selected one (0 = the candidate closest to nominal)."""
    nominal = np.array([NOMINAL[p] for p in PARAMETER_ORDER])
    width = np.array([BOUNDS[p][1] - BOUNDS[p][0] for p in PARAMETER_ORDER])
    dist = np.linalg.norm((bank - nominal) / width, axis=1)
    order = np.argsort(dist)
    return {"distance": float(dist[selected]), "rank": int(np.nonzero(order == selected)[0][0]),
            "best": int(order[0]), "best_distance": float(dist[order[0]]),
            "median_distance": float(np.median(dist))}


def cost_spread(t_J) -> float:
    """``max J / min J - 1`` over the bank at the end of the run: below the hysteresis constant
    the supervisor can no longer switch."""
    _, J = t_J
    return float(J[-1].max() / J[-1].min() - 1.0)


def _claims(data, summ: dict, paper_summ: dict | None, near: dict, n: int, spreads: dict,
            hysteresis: float) -> list[dict]:
    """Claim, measured, criterion, verdict. Convergence and switching are the shared
    definitions of :mod:`auvcosim.analysis.claims` (the verification report gives the same
    verdicts)."""
    t = data["time"]
    keys = ("claim", "measured", "criterion", "verdict")
    near_ok = near["distance"] <= near["median_distance"]
    claims = [
        {"claim": "Parameter estimates near nominal (Tables 1, 2)",
         "measured": f"selected candidate {summ['selected']}: normalised distance to nominal "
                     f"{near['distance']:.3f} (position {near['rank'] + 1} of {n}; closest "
                     f"candidate {near['best']} at {near['best_distance']:.3f}, median "
                     f"{near['median_distance']:.3f})",
         "criterion": "holds if the selected candidate is at most the median distance from "
                      "nominal (distance normalised by the bound widths)",
         "verdict": verdict(near_ok)},
        {k: v for k, v in claims_.convergence(t, tracking_error(data), t >= t[-1] - 5.0).items()
         if k in keys},
        {k: v for k, v in claims_.switching(t, data["supervisor.selected"], n).items()
         if k in keys},
    ]
    if paper_summ is not None:
        def err(s):
            e = s["steady_error_rms"]
            return f"steady error x {1e3 * e['x']:.2f} mm, y {1e3 * e['y']:.2f} mm rms"

        frozen = spreads["paper"] < hysteresis
        claims.append({
            "claim": "The paper's cost weighting (alpha = 1e-8) discriminates the candidates",
            "measured": f"alpha = 1e-8 ends on candidate {paper_summ['selected']} "
                        f"({err(paper_summ)}; final cost spread max/min - 1 = "
                        f"{spreads['paper']:.2g}) vs candidate "
                        f"{summ['selected']} with alpha = 1e-14 ({err(summ)}; spread "
                        f"{spreads['working']:.2g}). The alpha int|T|^2 term is the same for "
                        "every candidate and swamps int|e|^2, so the costs differ by less than "
                        "the hysteresis and the supervisor freezes on its early choice.",
            "criterion": f"holds if the final cost spread exceeds the hysteresis {hysteresis}",
            "verdict": verdict(not frozen)})
    return claims


#: Column -> header in words, with its unit.
HEADERS = {
    "claim": "claim (paper)", "measured": "measured", "criterion": "criterion",
    "verdict": "verdict", "parameter": "parameter", "unit": "unit", "nominal": "nominal",
    "min": "lower bound", "max": "upper bound", "estimate": "estimate at 20 s",
    "abs_error": "|estimate - nominal|", "paper_estimate": "the paper's estimate",
    "paper_abs_error": "the paper's |error|", "seed": "bank seed",
    "supervisor_step_ms": "supervisor step [ms]", "selected": "selected",
    "n_switches": "switches", "settle_time_0_1m": "settle to 0.1 m [s]",
    "settle_time_1cm": "settle to 1 cm [s]", "steady_rms_x_mm": "steady rms x [mm]",
    "steady_rms_y_mm": "steady rms y [mm]", "matches_1ms": "matches 1 ms",
}


def _table(rows: list[dict]) -> str:
    if not rows:
        return report.paragraph("(none)")
    cells = [[report.badge(v == "holds", "holds", "does not hold") if k == "verdict"
              and v in ("holds", "does not hold") else v for k, v in r.items()] for r in rows]
    return report.table(cells, header=[HEADERS.get(k, k) for k in rows[0]], digits=4)


def reproduce(output_dir: Path, system=None, paper_cost: bool = False, study: bool = True,
              beyond: bool = True, bank_study: Path | None = None) -> int:
    """Run everything and write the report; returns the exit code. ``beyond``: also the section
    "Beyond the paper" (about 30 runs). ``bank_study`` is the folder of a finished bank-size
    campaign (:mod:`auvcosim.analysis.bank_study`) whose section the report adds.

    Progress on stderr, one stage per section (:mod:`auvcosim.progress`). Interrupted
    (``KeyboardInterrupt``, :class:`~auvcosim.errors.RunInterrupted`), it writes an
    ``index.html`` marked partial that lists the sections done and their files, and re-raises.
    ``system`` defaults to the packaged one (:func:`auvcosim.packaged.system`)."""
    if system is None:
        system = packaged.system()
    out = Path(output_dir)
    names = ["the paper's scenario"] + (["the paper's cost weighting"] if paper_cost else []) \
        + (["the supervisor step study (16 runs)"] if study else []) + ["figures"] \
        + (["beyond the paper (about 30 runs)"] if beyond else [])
    stages = Stages("reproduce", len(names), unit="section", announce=True)
    try:
        with stages:
            return _reproduce(out, system, (paper_cost, study, beyond), bank_study, stages)
    except (KeyboardInterrupt, RunInterrupted):
        if out.is_dir():
            _write_partial(out, names[:stages.count], len(names))
        raise


def _write_partial(out: Path, done: list[str], total: int) -> None:
    files = sorted(p.name for p in out.iterdir() if p.is_file() and p.name != "index.html")
    text = (f"PARTIAL: reproduce was interrupted after {len(done)} of {total} sections"
            + (f" ({', '.join(done)})" if done else "") + ". Files written: "
            + (", ".join(files) if files else "none") + ". Run it again for the report.")
    write_atomic(out / "index.html", report.html_page(
        "auvcosim: the paper's experiment (partial)", [("Interrupted", report.paragraph(text))]))


def _reproduce(out: Path, system: Any, parts: tuple[bool, bool, bool], bank_study: Path | None,
               stages: Stages) -> int:
    paper_cost, study, beyond = parts
    stages.start("the paper's scenario")
    res, summ, t_J, bank = run_scenario(system, record_costs=True)
    stages.done("the paper's scenario")
    out.mkdir(parents=True, exist_ok=True)  # after the first run has checked the input
    spec = load_system(system)
    hysteresis = float(spec.components[spec.roles()["controller"]].parameters.get(
        "hysteresis", SUPERVISOR_DEFAULTS["hysteresis"]))
    spec.close()
    write_csv(res.data, out / "paper_scenario.csv")
    write_summary(summ, out / "summary.json")
    paper, spreads = None, {"working": cost_spread(t_J)}
    if paper_cost:
        stages.start("the paper's cost weighting")
        _, paper, paper_J, _ = run_scenario(system, record_costs=True,
                                            settings=[f"supervisor.{k}={v}" for k, v in
                                                      PAPER_COST.items()])
        spreads["paper"] = cost_spread(paper_J)
        write_summary(paper, out / "summary_paper_cost.json")
        stages.done("the paper's cost weighting")
    table = _parameter_table(summ)
    write_rows(out / "tables_1_2.csv", table)
    near = _nearness(bank, summ["selected"])
    claims = _claims(res.data, summ, paper, near, len(bank), spreads, hysteresis)
    study_rows = []
    if study:
        stages.start("the supervisor step study (16 runs)")
        study_rows = step_study(system)
        write_rows(out / "step_study.csv", study_rows)
        stages.done("the supervisor step study (16 runs)")
    stages.start("figures")
    figures = _figures(res, t_J, out)
    stages.done("figures")
    extra = []
    if beyond:
        stages.start("beyond the paper (about 30 runs)")
        extra.append(beyond_section(system, out))
        stages.done("beyond the paper (about 30 runs)")
    write_json({"claims": claims, "nearness": near, "summary": summ,
                "paper_cost_summary": paper, "step_study": study_rows}, out / "claims.json")
    if bank_study is not None:
        extra.append(bank_study_.section(bank_study, out))
    _write_html(out / "index.html", summ, table, claims, study_rows, paper, figures, extra)
    print(f"wrote {out / 'index.html'}")
    return 0


def _summary(summ: dict, claims: list[dict]) -> str:
    """The result box: what the supervisor chose, how well it tracked, and the claims."""
    rms = summ["steady_error_rms"]
    settle = summ["settle_time_0_1m"]
    numbers = [
        ("candidate in the loop at 20 s", f"{summ['selected']} (after {summ['n_switches']} "
                                          "switches)"),
        ("settle to 0.1 m", "never" if settle is None else f"{report.fmt(settle)} s"),
        ("settle to 1 cm", "never" if summ["settle_time_1cm"] is None
         else f"{report.fmt(summ['settle_time_1cm'])} s"),
        ("steady rms error x, y (last 5 s)",
         f"{report.fmt(1e3 * rms['x'])} mm, {report.fmt(1e3 * rms['y'])} mm"),
    ]
    verdicts = [(c["claim"], None if c["verdict"] == "not evaluated" else
                 c["verdict"] == "holds") for c in claims]
    return report.summary_box(numbers, verdicts, note=(
        "The paper's scenario, 20 candidates (seed 1), 20 s, working cost alpha = 1e-14, all "
        "steps 1 ms, native engine (equal to the FMUs to 1e-9). Each claim's time window is in "
        "its row below."))


def _write_html(path, summ, table, claims, study_rows, paper, figures, extra=()) -> None:
    switches = ", ".join(f"{float(x):.4g}" for x in summ["switch_times"]) or "none"
    intro = report.paragraph(
        "Scenario: 20 candidates uniform in the bounds of Tables 1 and 2 (seed 1), 20 s, "
        "L1 = 25, L2 = 625, eta(0) = [1, 1, 0.5, 0.1], psi_des = pi/3 (garbled in the paper's "
        "eq. 37), working cost alpha = 1e-14, rho = 1, hysteresis 0.05, all steps 1 ms, native "
        f"engine. Final candidate: {summ['selected']}, {summ['n_switches']} switches at "
        f"{switches} s.")
    sections = [("Claims against measurements", _table(claims)),
                ("Tables 1 and 2: estimates", _table(table))]
    if paper:
        sections.append(("The paper's cost weighting", report.paragraph(
            f"With alpha = 1e-8 the supervisor ends on candidate {paper['selected']} (estimates "
            + ", ".join(f"{k} {report.fmt(v)}" for k, v in paper["estimates"].items())
            + "); settle to 0.1 m: "
            + ("never" if paper["settle_time_0_1m"] is None
               else f"{report.fmt(paper['settle_time_0_1m'])} s") + ".")))
    if study_rows:
        sections.append(("Supervisor step", report.paragraph(
            "Selection, settle time and steady error against the supervisor's communication "
            "step (plant 1 ms). Matches 1 ms: same candidate, settle time within 20 ms, steady "
            "error within 25 %.") + _table(study_rows)))
    sections.append(("Figures", "".join(figures)))
    sections.extend(extra)
    write_atomic(path, report.html_page("auvcosim: the paper's experiment reproduced",
                                        sections, intro=intro,
                                        summary=_summary(summ, claims)))
