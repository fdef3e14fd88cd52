"""The paper's claims that both reports evaluate, each with one stated criterion.

``reproduce`` and ``verify`` call these, so a claim gets the same verdict in both.
"""

from __future__ import annotations

import numpy as np

from ..model.variables import DOF
from ..results.summary import settle_time

__all__ = ["PAPER_CONVERGENCE_TIME", "CONVERGENCE_THRESHOLD", "verdict", "convergence",
           "switching"]

#: "absolute convergence is attained in 7 s" (the paper's section 5)
PAPER_CONVERGENCE_TIME = 7.0
#: The tracking error [m] below which (and staying there) convergence counts as absolute.
CONVERGENCE_THRESHOLD = 1e-3


def verdict(ok: bool | None) -> str:
    return "not evaluated" if ok is None else ("holds" if ok else "does not hold")


def _mm(dof: str, v: float) -> str:
    """An rms error in mm (mrad for yaw), to three significant figures."""
    return f"{1e3 * v:.3g} {'mrad' if dof == 'psi' else 'mm'}"


def convergence(t: np.ndarray, e: np.ndarray, tail_mask: np.ndarray) -> dict:
    """Absolute convergence in 7 s: the tracking error ``e`` (n, 4) stays below 1 mm from some
    t <= 7 s on. Settle times to 0.1 m and 1 cm and the tail RMS are reported beside it."""
    e_norm = np.linalg.norm(e, axis=1)
    st = {thr: settle_time(t, e_norm, thr) for thr in (0.1, 0.01, CONVERGENCE_THRESHOLD)}
    rms = np.sqrt(np.mean(e[tail_mask] ** 2, axis=0))
    one_mm = st[CONVERGENCE_THRESHOLD]
    ok = one_mm is not None and one_mm <= PAPER_CONVERGENCE_TIME

    def s(v):
        return "never (within the run)" if v is None else f"{v:.3g} s"

    tt = np.asarray(t)[np.asarray(tail_mask)]
    window = f"[{tt[0]:.3g}, {tt[-1]:.3g}] s" if tt.size else "an empty window"
    return {
        "key": "convergence_time",
        "claim": "absolute convergence of the tracking error in 7 s (section 5)",
        "paper": f"{PAPER_CONVERGENCE_TIME:g} s",
        "measured": (f"||eta_des - eta|| stays below 0.1 m from {s(st[0.1])}, below 1 cm from "
                     f"{s(st[0.01])}, below 1 mm from {s(one_mm)}; rms error over "
                     f"{window} per DOF "
                     + ", ".join(f"{d} {_mm(d, v)}" for d, v in zip(DOF, rms, strict=True))),
        "criterion": "holds if the error stays below 1 mm from some t <= 7 s on",
        "settle_time_0_1m": st[0.1], "settle_time_1cm": st[0.01], "settle_time_1mm": one_mm,
        "tail_rms": rms,
        "holds": bool(ok),
        "verdict": verdict(ok),
    }


def switching(t: np.ndarray, selected: np.ndarray, n: int) -> dict:
    """Finite switching: at most n - 1 switches within the run (section 4.5)."""
    sel = np.asarray(selected).astype(int)
    changes = np.nonzero(np.diff(sel) != 0)[0] + 1
    visited, revisits, seen = [int(sel[0])], 0, {int(sel[0])}
    for k in changes:
        c = int(sel[k])
        revisits += c in seen
        seen.add(c)
        visited.append(c)
    n_sw = len(changes)
    ok = n_sw <= n - 1
    return {
        "key": "finite_switching",
        "claim": "finite switching: at most n - 1 switches (section 4.5)",
        "paper": f"<= n - 1 = {n - 1}",
        "measured": (f"{n_sw} switches in {t[-1] - t[0]:g} s at t = "
                     + ", ".join(f"{t[k]:.4g}" for k in changes[:10])
                     + (" ..." if n_sw > 10 else "")
                     + f"; candidates visited {visited[:12]}{' ...' if len(visited) > 12 else ''}"
                     f"; {revisits} switches back to an earlier candidate"),
        "criterion": "holds if n_switches <= n - 1 within the run",
        "n_switches": n_sw, "switch_times": [float(t[k]) for k in changes],
        "visited": visited, "revisits": revisits,
        "holds": bool(ok), "verdict": verdict(ok),
    }
