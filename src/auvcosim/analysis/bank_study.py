"""The bank-size study: how many candidates does the bank need?

The campaign ``ssp/campaigns/bank_study.toml`` runs the paper's scenario (20 s, the working
defaults) with banks of 20, 100 and 1000 candidates, 20 seeds each (``auvcosim campaign``, or
``auvcosim reproduce --bank-study``, which runs it first). This module reads that campaign's
table (``runs.csv``; it sits below the campaign layer and only reads its output) and writes the
reproduce report's section: per bank size, over the seeds, the steady rms error (last 5 s) in
x and y and its position norm ``sqrt(x^2 + y^2 + z^2)``, the settle time to 0.1 m, and the
distance of the selected candidate's estimates to the plant (normalised by the bound widths,
:data:`auvcosim.campaign.table.METRICS`), as medians with the 10th and 90th percentiles; and,
seed by seed, how often the larger bank did better than 20 candidates.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..results.summary import write_rows
from . import report

__all__ = ["FACTOR", "read_runs", "aggregate", "section"]

FACTOR = "supervisor.n_candidates"
SEED = "supervisor.seed"

#: Column -> (label, scale to the table's unit).
QUANTITIES: dict[str, tuple[str, float]] = {
    "steady_xyz": ("steady rms position error [mm]", 1e3),
    "steady_rms_x": ("steady rms x [mm]", 1e3),
    "steady_rms_y": ("steady rms y [mm]", 1e3),
    "settle_time_0_1m": ("settle time 0.1 m [s]", 1.0),
    "estimate_distance": ("distance of the estimates to nominal [1]", 1.0),
}


def _float(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def read_runs(folder: Path) -> list[dict[str, Any]]:
    """The completed runs of the campaign in ``folder`` (its ``runs.csv``), numbers as floats,
    with ``steady_xyz`` added."""
    path = Path(folder) / "runs.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no campaign table (run the bank study first)")
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["status"] == "ok"]
    out = []
    for r in rows:
        row: dict[str, Any] = {k: _float(v) if k not in ("run_id", "status", "message",
                                                          "worker") else v for k, v in r.items()}
        parts = [row.get(f"steady_rms_{d}") for d in ("x", "y", "z")]
        row["steady_xyz"] = (math.sqrt(sum(p * p for p in parts if p is not None))
                             if all(p is not None for p in parts) else None)
        out.append(row)
    return out


def _stats(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "p10": float(np.percentile(a, 10)),
            "p90": float(np.percentile(a, 90))}


def aggregate(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per bank size: runs, then median [p10, p90] of each quantity, then the share of
    seeds where this size beat the smallest on steady error and on distance to nominal."""
    sizes = sorted({int(r[FACTOR]) for r in rows})
    by = {(int(r[FACTOR]), int(r[SEED])): r for r in rows}
    smallest = sizes[0] if sizes else 0
    out = []
    for n in sizes:
        group = [r for r in rows if int(r[FACTOR]) == n]
        entry: dict[str, Any] = {"n_candidates": n, "runs": len(group)}
        for col, (_, scale) in QUANTITIES.items():
            vals = [r[col] * scale for r in group if r.get(col) is not None]
            never = len(group) - len(vals)
            s = _stats(vals) if vals else {"median": None, "p10": None, "p90": None}
            entry.update({f"{col}_{k}": v for k, v in s.items()})
            if col == "settle_time_0_1m":
                entry["never_settled"] = never
        pairs = [(by[(n, s)], by[(smallest, s)]) for (m, s) in by
                 if m == n and (smallest, s) in by]
        for col in ("steady_xyz", "estimate_distance"):
            wins = sum(a[col] < b[col] for a, b in pairs)
            entry[f"better_{col}_than_{smallest}"] = f"{wins}/{len(pairs)}"
        out.append(entry)
    return out


def _figure(rows: Sequence[Mapping[str, Any]], sizes: Sequence[int], out: Path) -> str:
    cols = ("steady_xyz", "settle_time_0_1m", "estimate_distance")
    fig = report.new_figure(11, 3.8)
    axes = fig.subplots(1, len(cols))
    for ax, col in zip(axes, cols, strict=True):
        label, scale = QUANTITIES[col]
        data = [[r[col] * scale for r in rows if int(r[FACTOR]) == n and r.get(col) is not None]
                for n in sizes]
        ax.boxplot(data, tick_labels=[str(n) for n in sizes])
        for i, d in enumerate(data):
            ax.plot(np.full(len(d), i + 1.0), d, ".", color=report.PALETTE[5], alpha=0.6)
        ax.set_xlabel("candidates in the bank")
        ax.set_ylabel(label)
        values = [v for d in data for v in d if v > 0]
        if col == "steady_xyz" and values and max(values) >= 10 * min(values):
            ax.set_yscale("log")  # only over a decade or more: else its ticks are unreadable
    fig.suptitle("Bank size against steady error, settle time and distance to nominal "
                 "(one dot per seed)")
    return report.figure(fig, "Bank size study: each dot one seed's bank", dpi=110,
                         save_to=out / "bank_study.png")


def _answer(agg: Sequence[Mapping[str, Any]]) -> str:
    if len(agg) < 2:
        return "Only one bank size was run."
    first, parts = agg[0], []
    n0 = first["n_candidates"]
    for e in agg[1:]:
        parts.append(
            f"{e['n_candidates']} candidates: median steady position error "
            f"{e['steady_xyz_median']:.3g} mm against {first['steady_xyz_median']:.3g} mm with "
            f"{n0} (lower on {e[f'better_steady_xyz_than_{n0}']} seeds), median distance to "
            f"nominal {e['estimate_distance_median']:.3g} against "
            f"{first['estimate_distance_median']:.3g} (closer on "
            f"{e[f'better_estimate_distance_than_{n0}']} seeds), median settle time "
            f"{e['settle_time_0_1m_median']:.3g} s against "
            f"{first['settle_time_0_1m_median']:.3g} s")
    return "Measured over the seeds: " + "; ".join(parts) + "."


def _table(agg: Sequence[Mapping[str, Any]]) -> str:
    """One row per bank size: each quantity as ``median [p10, p90]`` in its unit."""
    n0 = agg[0]["n_candidates"]

    def spread(e: Mapping[str, Any], col: str) -> str:
        if e[f"{col}_median"] is None:
            return "-"
        return (f"{report.fmt(e[f'{col}_median'])} [{report.fmt(e[f'{col}_p10'])}, "
                f"{report.fmt(e[f'{col}_p90'])}]")

    header = ["candidates", "runs", *(QUANTITIES[c][0] for c in QUANTITIES),
              "never settled", f"lower error than {n0} [seeds]",
              f"closer to nominal than {n0} [seeds]"]
    rows = [[e["n_candidates"], e["runs"], *(spread(e, c) for c in QUANTITIES),
             e["never_settled"], e[f"better_steady_xyz_than_{n0}"],
             e[f"better_estimate_distance_than_{n0}"]] for e in agg]
    return report.table(rows, header=header, caption="Median [10th, 90th percentile] over "
                                                      "the seeds")


def section(folder: Path, out: Path) -> tuple[str, str]:
    """The reproduce report's section (heading, HTML) from the campaign in ``folder``; also
    writes ``bank_study.csv`` and ``bank_study.png`` to ``out``."""
    rows = read_runs(folder)
    agg = aggregate(rows)
    if agg:
        write_rows(Path(out) / "bank_study.csv", agg)
    sizes = [e["n_candidates"] for e in agg]
    body = report.paragraph(
        f"The paper's scenario (20 s) with banks of {', '.join(map(str, sizes))} candidates "
        f"drawn uniformly in the bounds of Tables 1 and 2, {len(rows)} completed runs (campaign "
        f"{Path(folder) / 'index.html'}). Steady errors are rms over the last 5 s; the distance "
        "is that of the selected candidate's estimates to the plant, each parameter divided by "
        "its bound width. Medians with the 10th and 90th percentiles over the seeds.")
    body += report.paragraph(_answer(agg))
    if agg:
        body += _table(agg)
        body += _figure(rows, sizes, Path(out))
    return "How many candidates does the bank need?", body
