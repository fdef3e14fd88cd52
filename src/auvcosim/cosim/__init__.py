"""Co-simulation: the fixed-step master algorithm and the units it steps.

* :mod:`~auvcosim.cosim.algorithm`: Gauss-Seidel and Jacobi over any units, drift-free time,
  multi-rate steps, the exchange plan;
* :mod:`~auvcosim.cosim.native`: the model cores as units, in process (the native engine);
* :mod:`~auvcosim.cosim.fmi`: FMI 2.0 co-simulation FMUs as units, through fmpy (the FMI engine);
* :mod:`~auvcosim.cosim.fmilog`: FMU log routing and pythonfmu's process-wide state;
* :mod:`~auvcosim.cosim.libcosim`: the Open Simulation Platform's engine on a packed ``.ssp``.

Nothing here reads SSP: :mod:`auvcosim.simulation` turns a loaded system into units.
"""

from __future__ import annotations

from .algorithm import ALGORITHMS, CosimResult, check_steps, dependency_order, run

__all__ = ["ALGORITHMS", "CosimResult", "check_steps", "dependency_order", "run"]
