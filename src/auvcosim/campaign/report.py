"""``index.html`` of a campaign: one self-contained page (figures embedded, no network).

Sections: the set-up (spec, counts, time), the distribution of each key metric over the runs
that completed, each key metric against each factor (a point per run, the median per value
of the factor as a line), a heatmap of the median of key metrics over two factors (the first
two with 2 to 40 distinct values), the failed runs with their messages, and the runs
themselves (the first 200; all are in ``runs.csv``). Figures use matplotlib's Agg canvas
through :mod:`auvcosim.analysis.report`, never pyplot; each is also saved as a PNG in
``figures/`` beside the page.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import report as html
from ..files import write_atomic

__all__ = ["write_report", "KEY_METRICS", "heatmap_factors"]

#: Metric column -> (label, log scale).
KEY_METRICS: dict[str, tuple[str, bool]] = {
    "settle_time_0_1m": ("settle time to 0.1 m [s]", False),
    "steady_rms_x": ("steady rms error x [m]", True),
    "steady_rms_y": ("steady rms error y [m]", True),
    "estimate_distance": ("distance of the estimates to the plant", False),
    "n_switches": ("switches", False),
    "peak_force_x": ("peak force x [N]", True),
}
_MAX_ROWS = 200


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _values(rows: Sequence[dict[str, Any]], col: str) -> list[float]:
    return [float(r[col]) for r in rows if isinstance(r.get(col), (int, float))
            and not isinstance(r.get(col), bool) and math.isfinite(float(r[col]))]


def _log_ok(values: Sequence[float], log: bool) -> bool:
    return log and len(values) > 0 and min(values) > 0


def _distributions(ok: Sequence[dict[str, Any]], save: Path) -> str:
    fig = html.new_figure(10, 5.5)
    axes = fig.subplots(2, 3).ravel()
    for ax, (col, (label, log)) in zip(axes, KEY_METRICS.items(), strict=True):
        v = _values(ok, col)
        if not v:
            ax.set_title(f"{label}: no value", fontsize=9)
            continue
        bins: Any = 20
        if _log_ok(v, log) and max(v) > min(v):
            bins = np.geomspace(min(v), max(v), 21)
            ax.set_xscale("log")
        ax.hist(v, bins=bins, color="tab:blue", alpha=0.8)
        ax.set_xlabel(label, fontsize=9)
        ax.set_ylabel("runs", fontsize=9)
    fig.suptitle(f"Distribution over {len(ok)} completed runs")
    return html.figure(fig, "Distribution of each key metric over the runs that completed",
                       save_to=save / "distributions.png")


def _positions(values: Sequence[Any]) -> tuple[list[float], list[Any] | None]:
    """x positions of factor values: the values if numeric, else category indices."""
    if _numeric(values):
        return [float(v) for v in values], None
    cats = list(dict.fromkeys(map(str, values)))
    return [float(cats.index(str(v))) for v in values], cats


def _against(ok: Sequence[dict[str, Any]], factor: str, save: Path) -> str:
    fig = html.new_figure(10, 5.5)
    axes = fig.subplots(2, 3).ravel()
    xs_all = [r[factor] for r in ok]
    for ax, (col, (label, log)) in zip(axes, KEY_METRICS.items(), strict=True):
        pts = [(r[factor], float(r[col])) for r in ok if isinstance(r.get(col), (int, float))]
        if not pts:
            continue
        x, cats = _positions([p[0] for p in pts])
        y = [p[1] for p in pts]
        ax.plot(x, y, ".", alpha=0.6)
        groups: dict[float, list[float]] = {}
        for xi, yi in zip(x, y, strict=True):
            groups.setdefault(xi, []).append(yi)
        if len(groups) <= 40:
            gx = sorted(groups)
            ax.plot(gx, [statistics.median(groups[g]) for g in gx], "k-", lw=1.2,
                    label="median")
        if cats is not None:
            ax.set_xticks(range(len(cats)), [c or "(none)" for c in cats], fontsize=7,
                          rotation=15)
        elif _numeric(xs_all) and min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 50:
            ax.set_xscale("log")
        if _log_ok(y, log):
            ax.set_yscale("log")
        ax.set_xlabel(factor, fontsize=9)
        ax.set_ylabel(label, fontsize=9)
    fig.suptitle(f"Key metrics against {factor} (dots: runs; line: median per value)")
    return html.figure(fig, f"Each key metric against {factor}",
                       save_to=save / f"against_{_slug(factor)}.png")


def heatmap_factors(factors: Sequence[str], rows: Sequence[dict[str, Any]]) -> list[str]:
    """The first two factors with 2 to 40 distinct values (or fewer, if there are none)."""
    picked = []
    for f in factors:
        n = len({repr(r.get(f)) for r in rows})
        if 2 <= n <= 40:
            picked.append(f)
    return picked[:2]


def _heatmap(ok: Sequence[dict[str, Any]], fx: str, fy: str, save: Path) -> str:
    metrics = ["settle_time_0_1m", "steady_rms_x", "estimate_distance"]
    xv = sorted({r[fx] for r in ok}, key=lambda v: (str(type(v)), v))
    yv = sorted({r[fy] for r in ok}, key=lambda v: (str(type(v)), v))
    fig = html.new_figure(4.2 * len(metrics), 0.35 * len(yv) + 2.8)
    axes = fig.subplots(1, len(metrics))
    for ax, col in zip(np.atleast_1d(axes), metrics, strict=True):
        grid = np.full((len(yv), len(xv)), np.nan)
        for i, b in enumerate(yv):
            for j, a in enumerate(xv):
                v = _values([r for r in ok if r[fx] == a and r[fy] == b], col)
                if v:
                    grid[i, j] = statistics.median(v)
        im = ax.imshow(grid, aspect="auto", origin="lower", cmap="viridis")
        fig.colorbar(im, ax=ax, shrink=0.9)
        ax.set_xticks(range(len(xv)), [html.fmt(v, 3) for v in xv], fontsize=7, rotation=30)
        ax.set_yticks(range(len(yv)), [html.fmt(v, 3) for v in yv], fontsize=7)
        ax.set_xlabel(fx, fontsize=9)
        ax.set_ylabel(fy, fontsize=9)
        ax.set_title(f"median {KEY_METRICS[col][0]}", fontsize=9)
    return html.figure(fig, f"Median of key metrics over {fx} and {fy} (blank: no completed "
                            "run)", save_to=save / "heatmap.png")


def _setup(result: Any) -> str:
    spec, rows = result.spec, result.rows
    n_ok = sum(r["status"] == "ok" for r in rows)
    walls = _values(rows, "wall_time_s")
    workers = {r.get("worker") for r in rows if r.get("worker")}
    facts = [
        ["spec", str(spec.path)], ["engine / algorithm", f"{spec.engine} / {spec.algorithm}"],
        ["stop time [s]", spec.stop_time if spec.stop_time is not None else "the system's"],
        ["factors", ", ".join(spec.factors) or "(none)"],
        ["runs", f"{len(spec.runs)} in the spec; {len(rows)} done ({n_ok} ok, "
                 f"{len(rows) - n_ok} failed); {result.missing} missing"],
        ["this invocation", f"{result.executed} run, {result.skipped} already done"],
        ["run wall time [s]", f"total {sum(walls):.3g}, median "
                              f"{statistics.median(walls):.3g}" if walls else "-"],
        ["workers", len(workers)],
    ]
    return html.table(facts, header=["", ""])


def _rows_table(result: Any, rows: Sequence[dict[str, Any]], extra: Sequence[str]) -> str:
    cols = ["run_id", *result.spec.factors, "status", *extra]
    body = [[r.get(c) for c in cols] for r in rows[:_MAX_ROWS]]
    note = "" if len(rows) <= _MAX_ROWS else html.paragraph(
        f"The first {_MAX_ROWS} of {len(rows)}; every run is in runs.csv.")
    return html.table(body, header=cols) + note


def write_report(result: Any) -> None:
    """Write ``index.html`` for a :class:`~auvcosim.campaign.runner.CampaignResult`."""
    spec, rows = result.spec, result.rows
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] != "ok"]
    sections = [("Set-up", _setup(result))]
    save = result.output_dir / "figures"
    save.mkdir(exist_ok=True)
    if ok:
        sections.append(("Metric distributions", _distributions(ok, save)))
        varied = [f for f in spec.factors if len({repr(r.get(f)) for r in ok}) > 1]
        if varied:
            sections.append(("Metrics against each factor",
                             "".join(_against(ok, f, save) for f in varied)))
        pair = heatmap_factors(varied, ok)
        sections.append(("Heatmap over two factors",
                         _heatmap(ok, pair[0], pair[1], save) if len(pair) == 2 else
                         html.paragraph("Needs two factors with 2 to 40 values each.")))
    sections.append(("Failed runs", _rows_table(result, failed, ["message"]) if failed
                     else html.paragraph("None.")))
    sections.append(("Runs", _rows_table(result, rows, [
        "selected", "n_switches", "settle_time_0_1m", "steady_rms_x", "steady_rms_y",
        "estimate_distance", "wall_time_s"])))
    partial = "" if result.complete else (
        f"PARTIAL: {result.missing} of {len(spec.runs)} runs are missing (interrupted); "
        "--resume runs them. ")
    page = html.html_page(f"auvcosim campaign: {spec.title}", sections, intro=html.paragraph(
        f"{partial}{len(rows)} of {len(spec.runs)} runs of {spec.path.name}; the table is "
        "runs.csv / runs.parquet beside this page, each run's summary in "
        "runs/<id>/summary.json."))
    write_atomic(result.output_dir / "index.html", page)
