"""The study's numbers: every run's metrics, each cell's median and spread over the seeds, the
verdict on the paper's "7 s against 10 s", and where the supervisor beats the baseline.

A *cell* is a (controller, scenario) pair; it holds one run per seed (one run if the scenario
is not seeded). Per run (:data:`METRICS`, from the run's summary and its ``study`` analysis,
:mod:`auvcosim.analysis.run_metrics`): settle times to 0.1 m, 1 cm and 1 mm (None: never
within the run, counted as infinite in medians), the steady rms tracking error over the last
5 s (``sqrt(sum_d rms_d^2)``, all four DOFs, and x and y alone), the estimate error (all eight
parameters, and those of x and y), the peak commanded force (largest ``|T_d|`` of x, y, z), the
control energy ``int |T|^2 dt`` of the applied force, and the number of switches. Per cell and
metric: the median, the minimum and the maximum over the seeds (the spread), and how many runs
never settled.

**Verdict** (:func:`verdict`). The paper claims "absolute convergence in 7 s against 10 s for
a classical adaptive controller" (Sahu and Subudhi 2014). One criterion for both controllers,
the one :func:`auvcosim.analysis.claims.convergence` applies: the tracking error stays below
1 mm from some t on, to the end of the run. On the paper's scenario (``nominal``), the claim
holds if the paper's supervisor converges by 7 s *and* before the classical adaptive
controller (the Slotine-Li baseline). The 1 cm and 0.1 m times are reported beside it. A part
is not evaluated (None) when the runs end before its time without converging, or when a run
it needs failed.

**Comparison** (:func:`comparison`). Per scenario, each supervisor against the baseline, seed
by seed (the same seed drives the same disturbance in both): on how many seeds its metric is
lower, and the median of the ratio supervisor / baseline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..analysis.claims import CONVERGENCE_THRESHOLD, PAPER_CONVERGENCE_TIME
from ..analysis.run_metrics import SETTLE_THRESHOLDS
from ..scenarios.catalogue import SCENARIOS
from .design import BEST_MODE, Controller, seed_key, worst_candidate

__all__ = ["METRICS", "COMPARED", "PAPER_BASELINE_TIME", "metrics_of", "cell_stats",
           "verdict", "comparison", "assemble"]

#: The time the paper gives for the classical adaptive controller [s].
PAPER_BASELINE_TIME = 10.0
#: Metric -> (label, unit, scale from SI to the unit).
METRICS: dict[str, tuple[str, str, float]] = {
    "settle_time_0_1m": ("settle 0.1 m", "s", 1.0),
    "settle_time_1cm": ("settle 1 cm", "s", 1.0),
    "settle_time_1mm": ("settle 1 mm", "s", 1.0),
    "steady_rms": ("steady rms error", "mm", 1e3),
    "steady_rms_x": ("steady rms x", "mm", 1e3),
    "steady_rms_y": ("steady rms y", "mm", 1e3),
    "estimate_distance": ("estimate error", "", 1.0),
    "estimate_distance_xy": ("estimate error x, y", "", 1.0),
    "peak_force": ("peak force", "MN", 1e-6),
    "control_energy": ("control energy", "MN^2 s", 1e-12),
    "n_switches": ("switches", "", 1.0),
}
_SETTLE = tuple(f"settle_time_{k}" for k in SETTLE_THRESHOLDS)
#: The metrics the comparison with the baseline covers.
COMPARED = ("steady_rms", "settle_time_1cm", "settle_time_1mm", "estimate_distance_xy",
            "peak_force", "control_energy")


def metrics_of(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`METRICS` of one completed run from its summary (with ``study``)."""
    st, rms = summary["study"], summary["steady_error_rms"]
    return {
        **{k: st[k] for k in _SETTLE},
        "steady_rms": math.sqrt(sum(v ** 2 for v in rms.values())),
        "steady_rms_x": rms["x"], "steady_rms_y": rms["y"],
        "estimate_distance": st["estimate_distance"],
        "estimate_distance_xy": st["estimate_distance_xy"],
        "peak_force": max(summary["peak_force"][d] for d in ("x", "y", "z")),
        "control_energy": st["control_energy_total"],
        "n_switches": summary["n_switches"],
    }


def _value(rec: Mapping[str, Any], metric: str) -> float:
    v = rec["metrics"][metric]
    return math.inf if v is None else float(v)


def cell_stats(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Median, minimum and maximum of every metric over a cell's completed runs (settle
    times never reached count as infinite: reported as None, with ``never`` counting them)."""
    ok = [r for r in records if r["status"] == "ok"]
    out: dict[str, Any] = {"runs": len(records), "ok": len(ok),
                           "seeds": [r["seed"] for r in ok]}
    for m in METRICS:
        v = np.array([_value(r, m) for r in ok])
        out[m] = {"median": float(np.median(v)) if len(v) else None,
                  "min": float(np.min(v)) if len(v) else None,
                  "max": float(np.max(v)) if len(v) else None,
                  "never": int(np.sum(np.isinf(v)))}
    return out


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else v


def _within(t: float | None, limit: float, stop: float) -> bool | None:
    """Converged by ``limit``? None when the run ended before ``limit`` without converging."""
    if t is None or not math.isfinite(t):
        return None if stop < limit else False
    return t <= limit


def verdict(cells: Mapping[tuple[str, str], Mapping[str, Any]], stop: float) -> dict[str, Any]:
    """The paper's "7 s against 10 s" on ``nominal`` (module docstring)."""
    def times(ctrl: str) -> dict[str, float | None]:
        cell = cells.get((ctrl, "nominal"))
        return {k: (_finite(cell[f"settle_time_{k}"]["median"]) if cell else None)
                for k in SETTLE_THRESHOLDS}

    t = {c: times(c) for c in ("paper", "best", "baseline")}
    sup, base = t["paper"]["1mm"], t["baseline"]["1mm"]
    ran = all(cells.get((c, "nominal"), {}).get("ok") for c in ("paper", "baseline"))
    first = None if not ran or (sup is None and base is None) else (
        (sup if sup is not None else math.inf) < (base if base is not None else math.inf))
    within = _within(sup, PAPER_CONVERGENCE_TIME, stop) if ran else None
    holds = None if within is None or first is None else bool(within and first)
    per_scenario = {s: {c: {k: _finite(cells[(c, s)][f"settle_time_{k}"]["median"])
                            for k in SETTLE_THRESHOLDS}
                        for c in ("paper", "best", "baseline") if (c, s) in cells}
                    for s in SCENARIOS}
    return {
        "claim": "absolute convergence in 7 s against 10 s for a classical adaptive controller "
                 "(Sahu and Subudhi 2014)",
        "criterion": f"||eta_des - eta|| below {CONVERGENCE_THRESHOLD * 1e3:g} mm from some t "
                     "on, to the end of the run (analysis/claims.py), the same for both "
                     "controllers; on the paper's scenario (nominal)",
        "paper_times": {"supervisor": PAPER_CONVERGENCE_TIME, "classical": PAPER_BASELINE_TIME},
        "measured": t, "stop_time": stop,
        "supervisor_within_7s": within,
        "baseline_within_10s": _within(base, PAPER_BASELINE_TIME, stop) if ran else None,
        "supervisor_first": first, "holds": holds, "per_scenario": per_scenario,
    }


def comparison(records: Sequence[Mapping[str, Any]], against: str = "baseline"
               ) -> dict[str, dict[str, dict[str, Any]]]:
    """Scenario -> controller -> metric -> ``{"lower", "pairs", "ratio_median"}`` against
    ``against``, paired by seed."""
    ok = {(r["controller"], r["scenario"], r["seed"]): r for r in records
          if r["status"] == "ok"}
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for (ctrl, scen, seed), rec in sorted(ok.items(), key=lambda kv: str(kv[0])):
        ref = ok.get((against, scen, seed))
        if ctrl == against or ref is None:
            continue
        for m in COMPARED:
            entry = out.setdefault(scen, {}).setdefault(ctrl, {}).setdefault(
                m, {"lower": 0, "pairs": 0, "ratios": []})
            a, b = _value(rec, m), _value(ref, m)
            entry["pairs"] += 1
            entry["lower"] += int(a < b)
            if math.isfinite(a) and math.isfinite(b) and b > 0:
                entry["ratios"].append(a / b)
    for by_ctrl in out.values():
        for by_metric in by_ctrl.values():
            for entry in by_metric.values():
                ratios = entry.pop("ratios")
                entry["ratio_median"] = float(np.median(ratios)) if ratios else None
    return out


def _setup(controllers: Sequence[Controller], setup: Mapping[str, Any]) -> dict[str, Any]:
    from .design import paper_bank

    bank = paper_bank()
    return {
        **setup,
        "controllers": [{"key": c.key, "label": c.label, "baseline": c.baseline,
                         "settings": dict(c.settings), "bank": c.bank,
                         "parameter_set": c.parameter_set} for c in controllers],
        "scenarios": [{"name": s, "description": SCENARIOS[s][0], "seed": seed_key(s)}
                      for s in SCENARIOS],
        "best_mode": dict(BEST_MODE),
        "worst_candidate": {"row": worst_candidate(bank), "definition":
                            "the row of the paper's bank (20 candidates, seed 1) farthest from "
                            "the nominal plant in ||(theta_i - theta) / bound widths||"},
    }


def assemble(records: Sequence[dict[str, Any]], controllers: Sequence[Controller],
             setup: Mapping[str, Any]) -> dict[str, Any]:
    """``study.json``: set-up, runs (metrics, no summaries), cells, traces (the first seed's
    error envelope per cell), verdict and comparison."""
    runs: list[dict[str, Any]] = []
    traces: dict[str, Any] = {}
    for rec in records:
        summ = rec.pop("summary", None)
        rec["metrics"] = metrics_of(summ) if summ is not None else None
        if summ is not None:
            rec["estimates"] = summ["study"]["estimates"]
            rec["true_parameters"] = summ["study"]["true_parameters"]
            key = f"{rec['controller']}/{rec['scenario']}"
            traces.setdefault(key, summ["study"]["error_envelope"])
        runs.append(rec)
    cells = {(c.key, s): cell_stats([r for r in runs if r["controller"] == c.key
                                     and r["scenario"] == s])
             for c in controllers for s in SCENARIOS}
    return {
        "setup": _setup(controllers, setup),
        "metrics": {k: {"label": v[0], "unit": v[1], "scale": v[2]} for k, v in METRICS.items()},
        "runs": runs,
        "cells": [{"controller": c, "scenario": s, **v} for (c, s), v in cells.items()],
        "traces": traces,
        "verdict": verdict(cells, float(setup["stop_time"])),
        "comparison": comparison(runs),
    }
