"""The figures of the ``auvcosim verify`` page, one function each, as embedded ``<figure>``s.

:func:`figures` lists them: the poles of ``A_C`` (eq. 19), of the linearized plant and of the
candidates' frozen-time loops (:func:`_figure_poles`); ``||zeta(t)||`` against the ultimate
bounds of eq. 28-30 (:func:`_figure_zeta`); ``||chi||`` against its bound, eq. 29
(:func:`_figure_chi`); every candidate's cost ``J_i(t)`` of eq. 31 (:func:`_figure_costs`); and
the tracking error per DOF (:func:`_figure_errors`). Each reads the report's JSON layout
(``Verification.report``) and the arrays of ``Verification.arrays``; without arrays (nothing
simulated or analysable) only the poles are drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..model.variables import DOF
from . import report as rp
from .claims import PAPER_CONVERGENCE_TIME

__all__ = ["figures"]

_COLORS = {"paper_eq30_literal": "tab:gray", "paper_eq30_chi": "tab:orange",
           "lyapunov_correct": "tab:red", "lyapunov_PB": "tab:purple",
           "peak_to_peak": "tab:green"}
_STYLES = {"box": "--", "selected": "-.", "measured": ":", None: "-"}


def _bins_max(t: np.ndarray, y: np.ndarray, n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """Max of ``y`` over ``n`` bins of ``t`` (keeps peaks when plotting long series)."""
    t, y = np.asarray(t), np.asarray(y)
    if len(t) <= n:
        return t, y
    edges = np.linspace(0, len(t), n + 1).astype(int)
    return t[edges[:-1]], np.maximum.reduceat(y, edges[:-1])


def _figure_poles(ac: Mapping[str, Any], a: Mapping[str, Any]) -> str:
    fig = rp.new_figure(10, 4.5)
    if a:
        ax, ax2 = fig.subplots(1, 2, width_ratios=[3, 2])
        eig = a["lin"]["candidates"]["eigenvalues"]
        ax.scatter(eig.real.ravel(), eig.imag.ravel(), s=8, alpha=0.35, color="tab:blue",
                   label="candidates' frozen-time closed loops (all points)")
        pe = np.concatenate([p["eigenvalues"] for p in a["lin"]["plant"]])
        ax2.scatter(pe.real, pe.imag, marker="s", s=14, color="tab:gray")
        ax2.set_xscale("symlog", linthresh=1.0)
        ax2.axvline(0, color="k", lw=0.8)
        ax2.set_xlabel("Re (symlog)")
        ax2.set_title("open-loop plant, linearized at the points")
    else:
        ax = fig.add_subplot()
    ax.scatter(ac["eigenvalues"].real, ac["eigenvalues"].imag, marker="x", s=80,
               color="tab:red", label="A_C (eq. 19)", zorder=3)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title("error dynamics and closed loops")
    ax.legend(fontsize=8)
    return rp.figure(fig, "Eigenvalues of A_C, of the linearized plant and of every "
                          "candidate's frozen-time closed loop.")


def _figure_zeta(b: Mapping[str, Any], a: Mapping[str, Any]) -> str:
    tail = b["tail"]
    fig = rp.new_figure(9, 7.5)
    ax = fig.add_subplot()
    tb, zb = _bins_max(a["t"], a["zeta_norm"])
    ax.semilogy(tb, zb, color="k", lw=1.2, label="simulated ||zeta(t)||")
    te, ee = _bins_max(a["envelope_t"], a["envelope"])
    ax.semilogy(te, ee, color="tab:green", lw=0.8, alpha=0.6,
                label="finite-time peak-to-peak envelope (measured chi)")
    if not tail["empty"]:
        ax.axvspan(tail["t_tail"], tail["t_end"], color="tab:blue", alpha=0.07, label="tail")
        for e_ in b["entries"]:
            lab = e_["name"] + (f" [{e_['chi_source']} chi]" if e_["chi_source"] else "")
            ax.hlines(e_["value"], tail["t_tail"], tail["t_end"],
                      color=_COLORS.get(e_["key"], "tab:brown"),
                      linestyles=_STYLES[e_["chi_source"]], lw=1.4, label=lab)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||zeta|| [m, m/s, rad, rad/s mixed]")
    ax.set_title("||zeta(t)|| and the ultimate bounds (over the tail)")
    fig.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="outside lower center", ncol=2)
    return rp.figure(fig, "Simulated ||zeta(t)|| (bin maxima) with every bound drawn "
                          "over the tail window on which it is tested. Line style: "
                          "dashed = box chi, dash-dot = selected-candidate bound, "
                          "dotted = measured chi.")


def _figure_chi(tail: Mapping[str, Any], a: Mapping[str, Any]) -> str:
    t = a["t"]
    fig = rp.new_figure(9, 4.5)
    ax = fig.add_subplot()
    for y, lab, c in ((a["bound_box"], "box bound Gamma(max ||Y e_phi|| + T_Emax)", "tab:red"),
                      (a["bound_sel"], "selected bound ||Mh^-1||(||Y e_phi|| + T_Emax)",
                       "tab:orange"),
                      (a["w_norm"], "measured ||chi|| = ||e_dd + L1 e_d + L2 e||", "k")):
        tb, yb = _bins_max(t, np.maximum(y, 1e-16))
        ax.semilogy(tb, yb, color=c, lw=1, label=lab)
    if not tail["empty"]:
        ax.axvspan(tail["t_forcing"], tail["t_end"], color="tab:blue", alpha=0.07,
                   label="forcing window")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||chi|| [m/s2 mixed]")
    ax.legend(fontsize=8)
    return rp.figure(fig, "The paper's chi bound (eq. 29) for the candidate in the loop "
                          "and over the candidate box, against the measured forcing.")


def _figure_costs(a: Mapping[str, Any]) -> str:
    t = a["t"]
    fig = rp.new_figure(9, 6)
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    J = a["J"]
    tb = _bins_max(t, t)[0]
    for i in range(J.shape[1]):
        jb = _bins_max(t, J[:, i])[1]
        ax1.semilogy(tb[1:], np.maximum(jb[1:], 1e-300), lw=0.7, alpha=0.7)
    sel = a["selected"]
    ax1.semilogy(t[1:], np.maximum(J[np.arange(len(t)), sel][1:], 1e-300), color="k", lw=1.6,
                 label="candidate in the loop")
    ax1.set_ylabel("J_i(t) (eq. 31)")
    ax1.legend(fontsize=8)
    ax2.step(t, sel, where="post", color="k")
    ax2.set_ylabel("selected")
    ax2.set_xlabel("t [s]")
    return rp.figure(fig, "Every candidate's cost J_i(t) and the selected candidate. "
                          "Cost detectability (Lemma 4) needs each J_i monotone.")


def _figure_errors(a: Mapping[str, Any]) -> str:
    fig = rp.new_figure(9, 4.5)
    ax = fig.add_subplot()
    for i, d in enumerate(DOF):
        tb, yb = _bins_max(a["t"], np.maximum(np.abs(a["e"][:, i]), 1e-16))
        ax.semilogy(tb, yb, lw=0.9, label=f"|e_{d}|")
    for thr in (0.1, 0.01, 0.001):
        ax.axhline(thr, color="gray", lw=0.6, ls=":")
    ax.axvline(PAPER_CONVERGENCE_TIME, color="tab:red", lw=0.8, ls="--",
               label="paper: converged at 7 s")
    ax.set_ylim(bottom=1e-9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|eta_des - eta| [m, rad]")
    ax.legend(fontsize=8, ncol=3)
    return rp.figure(fig, "Tracking error per DOF (bin maxima), with 0.1 m, 1 cm, "
                          "1 mm levels and the paper's 7 s.")


def figures(report: Mapping[str, Any], arrays: Mapping[str, Any]) -> dict[str, str]:
    """Figure name (``poles``, ``zeta``, ``chi``, ``costs``, ``errors``) -> ``<figure>`` HTML."""
    figs = {"poles": _figure_poles(report["error_dynamics"], arrays)}
    if not arrays:
        return figs
    tail = report["bounds"]["tail"]
    figs["zeta"] = _figure_zeta(report["bounds"], arrays)
    figs["chi"] = _figure_chi(tail, arrays)
    figs["costs"] = _figure_costs(arrays)
    figs["errors"] = _figure_errors(arrays)
    return figs
