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

_COLORS = {"paper_eq30_literal": rp.PALETTE[7], "paper_eq30_chi": rp.PALETTE[1],
           "lyapunov_correct": rp.PALETTE[6], "lyapunov_PB": rp.PALETTE[5],
           "peak_to_peak": rp.PALETTE[3]}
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
        ax.scatter(eig.real.ravel(), eig.imag.ravel(), s=8, alpha=0.35, color=rp.PALETTE[2],
                   label="candidates' frozen-time closed loops (all points)")
        pe = np.concatenate([p["eigenvalues"] for p in a["lin"]["plant"]])
        ax2.scatter(pe.real, pe.imag, marker="s", s=14, color=rp.PALETTE[5])
        ax2.set_xscale("symlog", linthresh=1.0)
        ax2.axvline(0, color="k", lw=0.8)
        ax2.set_xlabel("Re [1/s] (symlog)")
        ax2.set_title("open-loop plant, linearized at the points")
    else:
        ax = fig.add_subplot()
    ax.scatter(ac["eigenvalues"].real, ac["eigenvalues"].imag, marker="x", s=80,
               color=rp.PALETTE[6], label="A_C (eq. 19)", zorder=3)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("Re [1/s]")
    ax.set_ylabel("Im [rad/s]")
    ax.set_title("error dynamics and closed loops")
    ax.legend(fontsize=8)
    return rp.figure(fig, "Eigenvalues of A_C, of the linearized plant and of every "
                          "candidate's frozen-time closed loop.")


_CHI_SOURCES = {"box": "chi bounded over the candidate box (proven)",
                "selected": "chi bounded for the candidate in the loop",
                "measured": "chi as measured along the run"}


def _figure_zeta(b: Mapping[str, Any], a: Mapping[str, Any]) -> str:
    """One panel per source of chi (small multiples: each legend holds a few entries)."""
    tail = b["tail"]
    sources = list(dict.fromkeys(e_["chi_source"] or "box" for e_ in b["entries"])) or ["box"]
    fig = rp.new_figure(4.4 * len(sources), 5.2)
    axes = np.atleast_1d(fig.subplots(1, len(sources), sharey=True))
    tb, zb = _bins_max(a["t"], a["zeta_norm"])
    te, ee = _bins_max(a["envelope_t"], a["envelope"])
    for ax, source in zip(axes, sources, strict=True):
        ax.semilogy(tb, zb, color="k", lw=1.2, label="simulated ||zeta(t)||")
        if source == "measured":
            ax.semilogy(te, ee, color=rp.PALETTE[3], lw=0.9, ls="--",
                        label="finite-time envelope")
        if not tail["empty"]:
            ax.axvspan(tail["t_tail"], tail["t_end"], color=rp.PALETTE[2], alpha=0.12,
                       label="tail (where bounds are tested)")
            for e_ in b["entries"]:
                if (e_["chi_source"] or "box") != source:
                    continue
                ax.hlines(e_["value"], tail["t_tail"], tail["t_end"],
                          color=_COLORS.get(e_["key"], rp.PALETTE[7]),
                          linestyles="-" if e_["valid"] else ":", lw=1.8,
                          label=e_["name"] + ("" if e_["valid"] else " (not a bound)"))
        ax.set_xlabel("time [s]")
        ax.set_title(_CHI_SOURCES.get(source, source), fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("||zeta|| (m, rad, m/s, rad/s mixed)")
    return rp.figure(fig, "Simulated ||zeta(t)|| (bin maxima) and each bound, drawn over the "
                          "tail on which it is tested; one panel per way of bounding chi. "
                          "Dotted: not a valid bound.")


def _figure_chi(tail: Mapping[str, Any], a: Mapping[str, Any]) -> str:
    t = a["t"]
    fig = rp.new_figure(9, 4.5)
    ax = fig.add_subplot()
    for y, lab, c in ((a["bound_box"], "bound over the candidate box", rp.PALETTE[6]),
                      (a["bound_sel"], "bound for the candidate in the loop", rp.PALETTE[1]),
                      (a["w_norm"], "measured ||chi|| = ||e_dd + L1 e_d + L2 e||", "k")):
        tb, yb = _bins_max(t, np.maximum(y, 1e-16))
        ax.semilogy(tb, yb, color=c, lw=1, label=lab)
    if not tail["empty"]:
        ax.axvspan(tail["t_forcing"], tail["t_end"], color=rp.PALETTE[2], alpha=0.12,
                   label="forcing window")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("||chi|| [m/s2, rad/s2]")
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
    ax1.set_ylabel("cost J_i(t), eq. 31 [1]")
    ax1.legend(fontsize=8)
    ax2.step(t, sel, where="post", color="k")
    ax2.set_ylabel("candidate in the loop")
    ax2.set_xlabel("time [s]")
    return rp.figure(fig, "Every candidate's cost J_i(t) and the selected candidate. "
                          "Cost detectability (Lemma 4) needs each J_i monotone.")


def _figure_errors(a: Mapping[str, Any]) -> str:
    fig = rp.new_figure(9, 4.5)
    ax = fig.add_subplot()
    for i, d in enumerate(DOF):
        tb, yb = _bins_max(a["t"], np.maximum(np.abs(a["e"][:, i]), 1e-16))
        ax.semilogy(tb, yb, lw=0.9, label=f"error in {d}")
    for thr in (0.1, 0.01, 0.001):
        ax.axhline(thr, color="gray", lw=0.6, ls=":")
    ax.axvline(PAPER_CONVERGENCE_TIME, color=rp.PALETTE[6], lw=0.8, ls="--",
               label="paper: converged at 7 s")
    ax.set_ylim(bottom=1e-9)
    ax.set_xlabel("time [s]")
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
