"""``auvcosim study``: controllers x scenarios, on the campaign runner.

>>> from auvcosim.study import run_study
>>> result = run_study("build/study", stop_time=20.0, seeds=5)  # doctest: +SKIP
>>> result.study["verdict"]["holds"]  # doctest: +SKIP

Five controllers (the paper's supervisor, its best mode, the Slotine-Li baseline, the computed
torque with the true parameters and with the worst bank candidate) on every scenario variant,
with seeds for the noisy ones (:mod:`.design`); one campaign per variant, every (controller,
scenario, seed) one run, all on one Dask client (:mod:`.runner`); medians, spreads, the verdict
on the paper's "7 s against 10 s" and the comparison with the baseline (:mod:`.aggregate`);
``index.html`` (:mod:`.report`).
"""

from __future__ import annotations

from .design import BEST_MODE, CONTROLLERS, Controller, worst_candidate
from .runner import DEFAULT_OUTPUT, FULL, QUICK, StudyResult, run_study

__all__ = ["run_study", "StudyResult", "Controller", "CONTROLLERS", "BEST_MODE",
           "worst_candidate", "DEFAULT_OUTPUT", "FULL", "QUICK"]
