"""``index.html`` of a campaign: one self-contained page (figures embedded, no network).

It opens with a summary box (runs completed, and the medians of the key metrics with their
units). Sections: the set-up (spec, counts, time), the distribution of each key metric over
the runs that completed, each key metric against each factor (box plots per value of a factor
with few values, else a point per run; a seed is a replicate and is drawn as points only), a
heatmap of the median of key metrics over two factors (the first two, seeds excluded, with 2
to 40 distinct values), the failed runs with their messages, and the runs themselves (the
first 200; all are in ``runs.csv``). Figures use matplotlib's Agg canvas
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
#: A factor with at most this many values is drawn as box plots, one per value.
_BOX_VALUES = 12


def _is_seed(factor: str) -> bool:
    """A seed is a replicate, not a factor whose effect a curve or a heatmap could show."""
    return factor.rsplit(".", 1)[-1].endswith("seed")


def _factor_label(factor: str) -> str:
    """``supervisor.n_candidates`` -> ``n_candidates of supervisor`` (with the unit of the
    variable when the component has a shipped model)."""
    from ..model.variables import COMPONENT_MODELS, INTERFACES

    component, _, name = factor.rpartition(".")
    model = COMPONENT_MODELS.get(component)
    unit = ""
    if model is not None:
        try:
            unit = INTERFACES[model][name].unit
        except KeyError:
            unit = ""
    text = f"{name} of {component}" if component else factor
    return text + (f" [{unit}]" if unit else "")


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _values(rows: Sequence[dict[str, Any]], col: str) -> list[float]:
    return [float(r[col]) for r in rows if isinstance(r.get(col), (int, float))
            and not isinstance(r.get(col), bool) and math.isfinite(float(r[col]))]


def _log_ok(values: Sequence[float], log: bool) -> bool:
    """A log axis for a positive metric that spans a decade or more (over less, a log axis
    has no labelled major tick)."""
    return log and len(values) > 0 and min(values) > 0 and max(values) >= 10 * min(values)


def _distributions(ok: Sequence[dict[str, Any]], save: Path) -> str:
    fig = html.new_figure(10, 5.5)
    axes = fig.subplots(2, 3).ravel()
    for ax, (col, (label, log)) in zip(axes, KEY_METRICS.items(), strict=True):
        v = _values(ok, col)
        if not v:
            ax.set_title(f"{label}: no value", fontsize=9)
            continue
        bins: Any = 20
        if _log_ok(v, log):
            bins = np.geomspace(min(v), max(v), 21)
            ax.set_xscale("log")
        ax.hist(v, bins=bins, color=html.PALETTE[5], alpha=0.85)
        _readable_ticks(ax)
        ax.set_xlabel(label, fontsize=9)
        ax.set_ylabel("runs", fontsize=9)
    fig.suptitle(f"Distribution over {len(ok)} completed runs")
    return html.figure(fig, "Distribution of each key metric over the runs that completed",
                       save_to=save / "distributions.png")


def _readable_ticks(ax: Any) -> None:
    """At most about five labelled ticks on x, none on the minor ticks of a log axis."""
    from matplotlib.ticker import LogLocator, MaxNLocator, NullFormatter

    ax.yaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
    if ax.get_xscale() == "log":
        ax.xaxis.set_major_locator(LogLocator(numticks=5))
        ax.xaxis.set_minor_formatter(NullFormatter())
    else:
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.tick_params(axis="x", labelsize=8)


def _readable_x(ax: Any) -> None:
    from matplotlib.ticker import MaxNLocator

    if ax.get_xscale() != "log":
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
    ax.tick_params(axis="x", labelsize=8)


def _positions(values: Sequence[Any]) -> tuple[list[float], list[Any] | None]:
    """x positions of factor values: the values if numeric, else category indices."""
    if _numeric(values):
        return [float(v) for v in values], None
    cats = list(dict.fromkeys(map(str, values)))
    return [float(cats.index(str(v))) for v in values], cats


def _against(ok: Sequence[dict[str, Any]], factor: str, save: Path) -> str:
    fig = html.new_figure(10, 5.5)
    axes = fig.subplots(2, 3).ravel()
    values = list(dict.fromkeys(r[factor] for r in ok))
    boxes = not _is_seed(factor) and len(values) <= _BOX_VALUES
    if boxes and _numeric(values):
        values.sort()
    for ax, (col, (label, log)) in zip(axes, KEY_METRICS.items(), strict=True):
        pts = [(r[factor], float(r[col])) for r in ok if isinstance(r.get(col), (int, float))
               and math.isfinite(float(r[col]))]
        if not pts:
            ax.set_title(f"{label}: no value", fontsize=9)
            continue
        y = [p[1] for p in pts]
        if boxes:
            groups = [[yi for xi, yi in pts if xi == v] for v in values]
            ax.boxplot(groups, positions=range(len(values)), widths=0.5,
                       medianprops={"color": "k"}, showfliers=False)
            for i, g in enumerate(groups):
                ax.plot(np.full(len(g), float(i)), g, ".", color=html.PALETTE[5], alpha=0.6)
            ax.set_xticks(range(len(values)), [html.fmt(v) if not isinstance(v, str) else
                                                (v or "(none)") for v in values],
                          fontsize=8, rotation=15 if not _numeric(values) else 0)
        else:
            x, cats = _positions([p[0] for p in pts])
            ax.plot(x, y, ".", color=html.PALETTE[5], alpha=0.6)
            if cats is not None:
                ax.set_xticks(range(len(cats)), [c or "(none)" for c in cats], fontsize=7,
                              rotation=15)
            else:
                _readable_x(ax)
        if _log_ok(y, log):
            ax.set_yscale("log")
        ax.set_xlabel(_factor_label(factor), fontsize=9)
        ax.set_ylabel(label, fontsize=9)
    how = "box plots: quartiles and range; dots: runs" if boxes else "one dot per run"
    fig.suptitle(f"Key metrics against {_factor_label(factor)} ({how})")
    return html.figure(fig, f"Each key metric against {_factor_label(factor)}",
                       save_to=save / f"against_{_slug(factor)}.png")


def heatmap_factors(factors: Sequence[str], rows: Sequence[dict[str, Any]]) -> list[str]:
    """The first two factors with 2 to 40 distinct values (or fewer, if there are none);
    seeds are replicates, not factors, and are left out."""
    picked = []
    for f in factors:
        if _is_seed(f):
            continue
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
        ax.set_xlabel(_factor_label(fx), fontsize=9)
        ax.set_ylabel(_factor_label(fy), fontsize=9)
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
        ["run wall time [s]", f"total {html.fmt(float(sum(walls)))}, median "
                              f"{html.fmt(float(statistics.median(walls)))}" if walls else "-"],
        ["workers", len(workers)],
    ]
    return html.facts(facts)


def _summary(result: Any, ok: Sequence[dict[str, Any]]) -> str:
    rows = result.rows
    numbers = [("runs completed", f"{len(ok)} of {len(result.spec.runs)}")]
    scales = {"steady_rms_x": (1e3, "mm"), "steady_rms_y": (1e3, "mm")}
    for col in ("settle_time_0_1m", "steady_rms_x", "steady_rms_y", "estimate_distance"):
        v = _values(ok, col)
        if v:
            label = KEY_METRICS[col][0]
            scale, unit = scales.get(col, (1.0, ""))
            if unit:
                label = label.replace("[m]", f"[{unit}]")
            numbers.append((f"median {label}", html.fmt(scale * float(statistics.median(v)))))
    failed = len(rows) - len(ok)
    verdicts = [("every run completed", failed == 0 and result.missing == 0)]
    return html.summary_box(numbers, verdicts, note=(
        f"Medians over the {len(ok)} completed runs; the distributions and each metric against "
        "each factor are below, every run in runs.csv."))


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
                         html.paragraph("Needs two factors with 2 to 40 values each (seeds "
                                        "are replicates, not factors).")))
    sections.append(("Failed runs", _rows_table(result, failed, ["message"]) if failed
                     else html.paragraph("None.")))
    sections.append(("Runs", _rows_table(result, rows, [
        "selected", "n_switches", "settle_time_0_1m", "steady_rms_x", "steady_rms_y",
        "estimate_distance", "wall_time_s"])))
    partial = "" if result.complete else (
        f"PARTIAL: {result.missing} of {len(spec.runs)} runs are missing (interrupted); "
        "--resume runs them. ")
    page = html.html_page(f"auvcosim campaign: {spec.title}", sections,
                          summary=_summary(result, ok), intro=html.paragraph(
        f"{partial}{len(rows)} of {len(spec.runs)} runs of {spec.path.name}; the table is "
        "runs.csv / runs.parquet beside this page, each run's summary in "
        "runs/<id>/summary.json."))
    write_atomic(result.output_dir / "index.html", page)
