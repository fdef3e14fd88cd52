"""Simulate the paper's scenario and plot the tracking: ``python simulate_and_plot.py [OUT.png]``.

The packaged system on the native engine (no FMUs to build; it equals the FMUs bit for bit),
5 s of the 20 s scenario; the plot shows x and y against the reference and the candidate the
supervisor selects.
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no window
import matplotlib.pyplot as plt  # noqa: E402

from auvcosim.packaged import system  # noqa: E402
from auvcosim.simulation import RunOptions, simulate  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tracking.png")
res = simulate(system(), RunOptions(engine="native", stop_time=5.0))  # system(): the packaged ssp/
d = res.data

fig, (pos, sel) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for dof in ("x", "y"):
    pos.plot(d["time"], d[f"plant.{dof}"], label=f"{dof} (plant)")
    pos.plot(d["time"], d[f"trajectory.{dof}_des"], "--", label=f"{dof}_des (reference)")
pos.set_ylabel("position (m)")
pos.legend(loc="lower left", fontsize="small")
sel.step(d["time"], d["supervisor.selected"], where="post")
sel.set_ylabel("selected candidate")
sel.set_xlabel("time (s)")
fig.tight_layout()
fig.savefig(out, dpi=100)

err = ((d["trajectory.x_des"] - d["plant.x"]) ** 2 + (d["trajectory.y_des"] - d["plant.y"]) ** 2
       ) ** 0.5
print(f"wrote {out}; final planar error {err[-1]:.4g} m, "
      f"candidate {int(d['supervisor.selected'][-1])}")
