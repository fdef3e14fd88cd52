"""A parameter set: the paper's cost weighting against the working default.

``python parameter_set.py [STOP_TIME]``. The packaged system binds each component to an SSV
parameter set in ``ssp/resources/``; ``parameter_sets`` applies another one on top (as
``auvcosim simulate --parameter-set supervisor=FILE.ssv``), ``settings`` single values (as
``--set``). ``supervisor_paper_cost.ssv`` holds the paper's alpha = 1e-8, which biases the
choice of candidate (see the README); the default alpha = 1e-14 does not.
"""

import sys

from auvcosim.packaged import system
from auvcosim.simulation import RunOptions, simulate

stop = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
paper = system() / "resources" / "supervisor_paper_cost.ssv"
runs = {
    "working default": {},
    "paper's cost": {"parameter_sets": {"supervisor": paper}},
    "paper's cost, 100 candidates": {"parameter_sets": {"supervisor": paper},
                                     "settings": ["supervisor.n_candidates=100"]},
}
print(f"{'run':30} {'selected':>8} {'M11_hat':>9} {'D22_hat':>9} {'x error (m)':>12}")
for name, options in runs.items():
    d = simulate(system(), RunOptions(engine="native", stop_time=stop, **options)).data
    print(f"{name:30} {int(d['supervisor.selected'][-1]):8d} "
          f"{d['supervisor.M11_hat'][-1]:9.4g} {d['supervisor.D22_hat'][-1]:9.4g} "
          f"{abs(d['trajectory.x_des'][-1] - d['plant.x'][-1]):12.4g}")
