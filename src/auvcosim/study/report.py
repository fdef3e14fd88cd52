"""``index.html`` of the study: one self-contained page (figures embedded, also saved as PNGs in
``figures/``), from the content of ``study.json`` alone.

Sections: the set-up (controllers, scenarios, seeds, how to rerun one cell), the verdict on
"7 s against 10 s", the table of every cell (median, and [min, max] over the seeds), the
tracking error of each controller in each scenario, the metrics as bars, the variation with
the noise seed, the comparison with the baseline seed by seed, and the runs that failed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import report as html
from ..files import write_atomic

__all__ = ["write_report", "cell_text"]

#: Okabe-Ito colours, one per controller, distinct from each other (html.PALETTE).
_COLOURS = {"paper": "#D55E00", "best": "#009E73", "baseline": "#0072B2", "ideal": "#000000",
            "worst": "#999999", "baseline_true": "#E69F00"}
#: Legend names in words (the keys are the study's and study.json's).
_NAMES = {"paper": "paper's supervisor", "best": "best supervisor mode",
          "baseline": "adaptive baseline", "ideal": "computed torque, true plant",
          "worst": "worst bank candidate", "baseline_true": "baseline law, true plant"}
_PEAK_NOTE = (
    "The peak forces (several MN for a vehicle of about 100 kg) come from the first 0.3 s: "
    "the initial error is 13 m, and the transient reaches velocities near 100 m/s against the "
    "quadratic damping D22 = 400 N s2/m2 (400 x 100^2 = 4 MN). The model has no thruster "
    "limit; only the saturation scenario makes the forces realistic.")
_BARS = ("steady_rms", "settle_time_1cm", "settle_time_1mm", "estimate_distance_xy",
         "control_energy", "peak_force")
_LOG = ("steady_rms", "estimate_distance_xy", "control_energy")
_TABLE = ("settle_time_0_1m", "settle_time_1cm", "settle_time_1mm", "steady_rms",
          "steady_rms_x", "steady_rms_y", "estimate_distance", "estimate_distance_xy",
          "peak_force", "control_energy", "n_switches")


def _colour(key: str, i: int) -> str:
    return _COLOURS.get(key, html.PALETTE[(i + 2) % len(html.PALETTE)])


def _name(key: str) -> str:
    return _NAMES.get(key, key)


def _scaled(v: float | None, scale: float) -> float | None:
    return None if v is None or not math.isfinite(v) else v * scale


def cell_text(stat: Mapping[str, Any], scale: float, spread: bool) -> str:
    """``median`` or ``median [min, max]`` in the table's unit ("never" for a settle time
    never reached)."""
    def one(v: float | None) -> str:
        s = _scaled(v, scale)
        return "never" if s is None else html.fmt(s, 4)

    if stat["median"] is None and not stat.get("never"):
        return "-"
    text = one(stat["median"])
    if spread and stat["min"] != stat["max"]:
        text += f" [{one(stat['min'])}, {one(stat['max'])}]"
    return text


def _cells(study: Mapping[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(c["controller"], c["scenario"]): c for c in study["cells"]}


def _seeded(study: Mapping[str, Any]) -> dict[str, str | None]:
    return {s["name"]: s["seed"] for s in study["setup"]["scenarios"]}


def _table(study: Mapping[str, Any]) -> str:
    cells, seeded, metrics = _cells(study), _seeded(study), study["metrics"]
    header = ["scenario", "controller", "runs"] + [
        f"{metrics[m]['label']}" + (f" [{metrics[m]['unit']}]" if metrics[m]["unit"] else "")
        for m in _TABLE]
    rows = []
    for s in seeded:
        for c in study["setup"]["controllers"]:
            cell = cells[(c["key"], s)]
            rows.append([s, c["key"], f"{cell['ok']}/{cell['runs']}"]
                        + [cell_text(cell[m], metrics[m]["scale"], bool(seeded[s]))
                           for m in _TABLE])
    return html.table(rows, header=header)


def _legend_below(fig: Any, ax: Any) -> None:
    """One legend of ``ax``'s lines for the whole figure, in a row below the axes."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=max(len(handles), 1),
               fontsize=8)


def _error_figure(study: Mapping[str, Any], out: Path) -> str:
    scen = list(_seeded(study))
    fig = html.new_figure(12, 6.5)
    axes = fig.subplots(2, 3, sharex=True, sharey=True).ravel()
    for ax, s in zip(axes, scen, strict=False):
        for i, c in enumerate(study["setup"]["controllers"]):
            tr = study["traces"].get(f"{c['key']}/{s}")
            if tr:
                ax.step(tr["t"], np.maximum(tr["max"], 1e-9), where="post", lw=0.9,
                        color=_colour(c["key"], i), label=_name(c["key"]))
        for level in (1e-2, 1e-3):
            ax.axhline(level, color="0.6", lw=0.6, ls="--")
        ax.set_yscale("log")
        ax.set_title(s)
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel("||eta_des - eta|| [m]")
    axes[3].set_ylabel("||eta_des - eta|| [m]")
    _legend_below(fig, axes[0])
    fig.suptitle("Tracking error per controller and scenario (largest over each 10 ms; "
                 "first seed; dashed: 1 cm and 1 mm)")
    return html.figure(fig, "Tracking error of each controller in each scenario", dpi=100,
                       save_to=out / "tracking_error.png")


def _bar_values(stats: Sequence[Mapping[str, Any]], scale: float, cap: float
                ) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Bar heights (the medians; ``cap`` where never reached), error bars down to the
    minimum and up to the maximum, and which medians were never reached."""
    def val(v: float | None) -> float:
        s = _scaled(v, scale)
        return cap if s is None else s

    y = np.array([val(st["median"]) for st in stats])
    lo = np.array([val(st["min"]) for st in stats])
    hi = np.array([val(st["max"]) for st in stats])
    err = np.nan_to_num(np.clip(np.array([y - lo, hi - y]), 0.0, None))
    return np.nan_to_num(y), err, [_scaled(st["median"], 1.0) is None for st in stats]


def _bars_figure(study: Mapping[str, Any], out: Path) -> str:
    """Each metric per scenario: a point per controller at the median over the seeds, a line
    from the smallest to the largest; open markers: never settled (drawn at the stop time)."""
    cells, scen, metrics = _cells(study), list(_seeded(study)), study["metrics"]
    ctrls = study["setup"]["controllers"]
    stop = float(study["setup"]["stop_time"])
    fig = html.new_figure(13, 7.5)
    axes = fig.subplots(2, 3).ravel()
    width = 0.8 / max(len(ctrls), 1)
    x = np.arange(len(scen))
    for ax, m in zip(axes, _BARS, strict=True):
        scale, settle = metrics[m]["scale"], m.startswith("settle")
        for i, c in enumerate(ctrls):
            stats = [cells[(c["key"], s)][m] for s in scen]
            y, err, never = _bar_values(stats, scale, stop if settle else math.nan)
            xi = x + (i - (len(ctrls) - 1) / 2) * width
            colour = _colour(c["key"], i)
            ax.errorbar(xi, y, yerr=err, fmt="o", ms=5, color=colour, label=_name(c["key"]),
                        elinewidth=1.0, capsize=2)
            gone = [j for j, nv in enumerate(never) if nv and settle]
            if gone:
                ax.plot(xi[gone], y[gone], "o", ms=7, mfc="white", color=colour)
        ax.set_xticks(x, scen, rotation=30, fontsize=8)
        unit = metrics[m]["unit"]
        ax.set_ylabel(metrics[m]["label"] + (f" [{unit}]" if unit else ""))
        if m in _LOG:
            ax.set_yscale("log")
        if settle:
            ax.axhline(stop, color="0.6", lw=0.6, ls=":")
    _legend_below(fig, axes[0])
    fig.suptitle("Metrics per scenario and controller: median over the seeds (point) and "
                 "smallest to largest (line); open: never settled, drawn at the stop time")
    return html.figure(fig, "Metrics per scenario and controller", dpi=100,
                       save_to=out / "metrics.png")


def _seeds_figure(study: Mapping[str, Any], out: Path) -> str:
    seeded = [s for s, k in _seeded(study).items() if k]
    if not seeded:
        return ""
    ctrls = study["setup"]["controllers"]
    fig = html.new_figure(12, 6)
    axes = fig.subplots(2, len(seeded), squeeze=False)
    for j, s in enumerate(seeded):
        for row, m in enumerate(("steady_rms", "estimate_distance_xy")):
            ax = axes[row][j]
            scale = study["metrics"][m]["scale"]
            for i, c in enumerate(ctrls):
                v = [r["metrics"][m] * scale for r in study["runs"]
                     if r["controller"] == c["key"] and r["scenario"] == s
                     and r["status"] == "ok" and r["metrics"][m] is not None]
                ax.plot(np.full(len(v), float(i)), v, "o", ms=4, alpha=0.7,
                        color=_colour(c["key"], i))
            ax.set_xticks(range(len(ctrls)), [_name(c["key"]) for c in ctrls], fontsize=7,
                          rotation=30, ha="right")
            unit = study["metrics"][m]["unit"]
            ax.set_ylabel(study["metrics"][m]["label"] + (f" [{unit}]" if unit else ""),
                          fontsize=8)
            ax.set_yscale("log")
            ax.set_title(f"{s}: {study['metrics'][m]['label']}", fontsize=9)
    fig.suptitle("Variation with the noise seed: one dot per seed (an estimate error of 0, "
                 "the fixed controllers' own parameters, is off the log scale)")
    return html.figure(fig, "Step-to-step variation with the noise seed", dpi=100,
                       save_to=out / "seeds.png")


def _verdict_section(study: Mapping[str, Any]) -> str:
    v = study["verdict"]

    def t(x: float | None) -> str:
        return "never (within the run)" if x is None else f"{x:.3g} s"

    rows = [[c, t(v["measured"][c]["0_1m"]), t(v["measured"][c]["1cm"]),
             t(v["measured"][c]["1mm"])] for c in ("paper", "best", "baseline")]
    body = html.paragraph(f"Claim: {v['claim']}. Criterion: {v['criterion']}. It holds if the "
                          "paper's supervisor converges by 7 s and before the baseline.")
    body += html.table(rows, header=["controller (nominal)", "settle 0.1 m", "settle 1 cm",
                                     "settle 1 mm"])
    body += html.table([
        ["the paper's supervisor converges by 7 s", html.badge(v["supervisor_within_7s"])],
        ["the classical adaptive controller converges by 10 s",
         html.badge(v["baseline_within_10s"])],
        ["the paper's supervisor converges first", html.badge(v["supervisor_first"])],
        ["the claim", html.badge(v["holds"])]], header=["part", "verdict"])
    rows = [[s, c, t(x["0_1m"]), t(x["1cm"]), t(x["1mm"])]
            for s, by in v["per_scenario"].items() for c, x in by.items()]
    body += html.table(rows, header=["scenario", "controller", "settle 0.1 m", "settle 1 cm",
                                     "settle 1 mm"],
                       caption="The same criterion in every scenario (median over the seeds)")
    return body


def _comparison_section(study: Mapping[str, Any]) -> str:
    metrics, rows = study["metrics"], []
    for s, by in study["comparison"].items():
        for c, ms in by.items():
            rows.append([s, c] + [
                f"{e['lower']}/{e['pairs']}" + (f" (x{e['ratio_median']:.3g})"
                                               if e["ratio_median"] is not None else "")
                for e in (ms[m] for m in ms)])
    if not rows:
        return html.paragraph("No controller to compare with the baseline.")
    first = next(iter(next(iter(study["comparison"].values())).values()))
    header = ["scenario", "controller"] + [metrics[m]["label"] for m in first]
    return html.paragraph(
        "Each controller against the Slotine-Li baseline, seed by seed: on how many seeds its "
        "value is lower (better) and, in brackets, the median ratio controller / baseline.") \
        + html.table(rows, header=header)


def _setup_section(study: Mapping[str, Any], out: Path) -> str:
    st = study["setup"]
    def settings(c: Mapping[str, Any]) -> str:
        parts = [", ".join(f"{k} = {f'{v:.4g}' if isinstance(v, float) else v}"
                           for k, v in c["settings"].items())]
        if c["bank"]:
            parts.append("bank row " + ", ".join(html.fmt(float(x)) for x in c["bank"][0]))
        return "; ".join(p for p in parts if p) or "(none)"

    rows = [[c["key"], c["label"], "yes" if c["baseline"] else "no", settings(c),
             c["parameter_set"] or "(the variant's own)"] for c in st["controllers"]]
    body = html.paragraph(
        f"{st['runs']} runs: every controller in every scenario, {st['stop_time']:g} s, "
        f"{st['engine']} engine; seeded scenarios with seeds 1..{st['seeds']}, the others "
        f"once; {st['wall_time_s']:.0f} s wall. Worst candidate: row "
        f"{st['worst_candidate']['row']}, {st['worst_candidate']['definition']}.")
    body += html.table(rows, header=["controller", "what", "baseline variant",
                                     "settings (bank: M11 D11 M22 D22 M33 D33 M44 D44)",
                                     "parameter set"])
    body += html.table([[s["name"], s["description"], s["seed"] or "-"]
                        for s in st["scenarios"]], header=["scenario", "what", "seed"])
    body += html.paragraph("Rerun one cell (here best, waves, seed 3):")
    body += html.pre(f"auvcosim simulate {out / 'system' / 'waves.ssd'} --engine native "
                     f"--stop-time {st['stop_time']:g} --parameter-set supervisor="
                     f"{out / 'system' / 'resources' / 'study_best.ssv'} --set environment.seed=3")
    return body


def _summary(study: Mapping[str, Any]) -> str:
    """The verdict on "7 s against 10 s" and, in the paper's scenario, the numbers behind it."""
    v, cells, metrics = study["verdict"], _cells(study), study["metrics"]
    st = study["setup"]

    def t(x: float | None) -> str:
        return "never" if x is None else f"{html.fmt(x)} s"

    numbers = [(f"settle to 1 mm, {_name(c)} (nominal)", t(v["measured"][c]["1mm"]))
               for c in ("paper", "best", "baseline") if c in v["measured"]]
    rms = metrics["steady_rms"]
    for c in ("paper", "best", "baseline"):
        cell = cells.get((c, "nominal"))
        if cell and cell["steady_rms"]["median"] is not None:
            numbers.append((f"steady rms error, {_name(c)} [{rms['unit']}]",
                            html.fmt(cell["steady_rms"]["median"] * rms["scale"])))
    n_ok = sum(r["status"] == "ok" for r in study["runs"])
    numbers.append(("runs completed", f"{n_ok} of {len(study['runs'])}"))
    verdicts = [(f"the paper's claim: {v['claim']}", v["holds"]),
                ("the paper's supervisor converges to 1 mm by 7 s", v["supervisor_within_7s"]),
                ("the classical adaptive controller converges by 10 s",
                 v["baseline_within_10s"])]
    return html.summary_box(numbers, verdicts, note=(
        f"{st['stop_time']:g} s runs; settle: ||eta_des - eta|| stays below the threshold to "
        "the end; steady rms over the last 5 s, all four DOFs; medians over the seeds."))


def write_report(study: Mapping[str, Any], out: Path) -> Path:
    """Write ``out/index.html`` (and ``out/figures/*.png``)."""
    out = Path(out)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    failed: Sequence[Mapping[str, Any]] = [r for r in study["runs"] if r["status"] != "ok"]
    sections = [
        ("Set-up", _setup_section(study, out)),
        ('The paper\'s "7 s against 10 s"', _verdict_section(study)),
        ("Every controller in every scenario", html.paragraph(
            "Median over the seeds, [smallest, largest] where the scenario is seeded. Steady "
            "rms: last 5 s, all four DOFs; estimate error: normalised distance to the plant at "
            "the end; energy: int |T|^2 dt of the applied force.") + _table(study)
         + html.paragraph(_PEAK_NOTE)),
        ("Tracking error", _error_figure(study, figs)),
        ("Metrics", _bars_figure(study, figs) + html.paragraph(_PEAK_NOTE)),
        ("Variation with the noise seed", _seeds_figure(study, figs)),
        ("Against the baseline, seed by seed", _comparison_section(study)),
        ("Failed runs", html.table([[r["controller"], r["scenario"], r["seed"], r["message"]]
                                    for r in failed], header=["controller", "scenario", "seed",
                                                              "message"])
         if failed else html.paragraph("None.")),
    ]
    page = html.html_page("auvcosim study: controllers x scenarios", sections,
                          summary=_summary(study))
    return write_atomic(out / "index.html", page)
