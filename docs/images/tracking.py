"""The README's picture, from a real run: ``python docs/images/tracking.py RESULT.csv``.

RESULT.csv is the paper's scenario as ``auvcosim simulate`` (or ``auvcosim reproduce``, its
``paper_scenario.csv``) writes it; the figure goes to ``docs/images/tracking.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from auvcosim.analysis import report
from auvcosim.results.summary import tracking_error


def main(result: Path, out: Path) -> None:
    data = np.genfromtxt(result, delimiter=",", names=True, deletechars="", comments="#")
    t = data["time"]
    fig = report.new_figure(10, 4.2)
    path, err = fig.subplots(1, 2, width_ratios=[1, 1.6])
    path.plot(data["plant.x"], data["plant.y"], color=report.PALETTE[1], lw=2.4, label="vehicle")
    path.plot(data["trajectory.x_des"], data["trajectory.y_des"], color="k", ls=(0, (4, 3)),
              lw=1.1, label="desired", zorder=3)
    path.plot(data["plant.x"][:1], data["plant.y"][:1], "o", color=report.PALETTE[6],
              label="start")
    path.set_aspect("equal")
    path.set_xlabel("x [m]")
    path.set_ylabel("y [m]")
    path.legend(fontsize=7, loc="lower left", framealpha=0.9)
    path.set_title("path in the horizontal plane", fontsize=10)
    e = np.linalg.norm(tracking_error(data), axis=1)
    err.semilogy(t, e + 1e-12, color=report.PALETTE[5], lw=1.2,
                 label="tracking error ||eta_des - eta||")
    for level, text in ((0.1, "0.1 m"), (0.01, "1 cm"), (0.001, "1 mm")):
        err.axhline(level, color="0.5", ls=":", lw=0.8)
        err.text(t[-1], level, text, ha="right", va="bottom", fontsize=8, color="0.3")
    err.set_ylim(1e-4, 20)
    err.set_xlabel("time [s]")
    err.set_ylabel("tracking error [m, rad]")
    err.legend(fontsize=8, loc="upper right")
    err.set_title("below 0.1 m from 0.37 s; a periodic error of about 1 cm remains",
                  fontsize=10)
    report.figure_to_data_uri(fig, dpi=100, save_to=out)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(__file__).resolve().parent / "tracking.png")
