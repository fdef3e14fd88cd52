"""Verify the closed loop: ``python verify.py [OUT_DIR]``.

The python-control checks of the error dynamics (A_C Hurwitz, the Lyapunov equation
P A_C + A_C^T P = -Q, the ultimate bounds) next to what a simulation of the packaged system did
(here 2 s), written as ``index.html`` and ``verification.json``: the same as
``auvcosim verify --stop-time 2``. The report's matrices are plain lists; the Lyapunov
equation is checked again here with numpy.
"""

import sys
from pathlib import Path

import numpy as np

from auvcosim.analysis.verify import VerifyOptions, run_verification, write_report

out = Path(sys.argv[1] if len(sys.argv) > 1 else "build/verify-example")
v = run_verification(None, VerifyOptions(stop_time=2.0))  # no system: the packaged one
data, html = write_report(v, out)

ed, ly = v.report["error_dynamics"], v.report["lyapunov"]
A, P, Q = (np.array(m, dtype=float) for m in (ed["A_C"], ly["P"], ly["Q"]))
residual = np.abs(P @ A + A.T @ P + Q).max()
print(f"A_C Hurwitz: {ed['hurwitz']} (max Re {ed['max_real_part']:.4g}); "
      f"P > 0: {ly['positive_definite']}; |P A_C + A_C^T P + Q| = {residual:.2g}")
print("verdict:", ("failed: " + "; ".join(v.failures)) if v.failures else "verified")
print(f"wrote {html} and {data}")
