"""auvcosim: FMI/SSP co-simulation of the adaptive unfalsified AUV controller.

The cores (``parameters``, ``plant``, ``trajectory``, ``controller``, ``supervisor``) are numpy
only; ``fmu_src/`` wraps them as pythonfmu FMUs; :mod:`auvcosim.simulation` runs a system from
its SSP description on the native or the FMI engine.
"""

__version__ = "0.1.0"
