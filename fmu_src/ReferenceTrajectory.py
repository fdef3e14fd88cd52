"""FMU ReferenceTrajectory: the paper's circle (eq. 37) and its first two derivatives.

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.trajectory.Trajectory`: the
variables come from ``auvcosim.variables``, the FMI behaviour from
:class:`auvcosim.fmu_adapter.CoreSlave`. ``python build_fmus.py`` builds it and puts the
auvcosim cores into the FMU's resources.
"""

from auvcosim.fmu_adapter import CoreSlave, keep_module_alive
from auvcosim.trajectory import Trajectory

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class ReferenceTrajectory(CoreSlave):
    core_class = Trajectory
