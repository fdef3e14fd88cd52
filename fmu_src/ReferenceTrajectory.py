"""FMU ReferenceTrajectory: the paper's circle (eq. 37) and its first two derivatives.

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.model.trajectory.Trajectory`: the
variables come from ``auvcosim.model.variables``, the FMI behaviour from
:class:`auvcosim.model.slave.CoreSlave`. ``python build_fmus.py`` builds it and puts the
auvcosim cores into the FMU's resources.
"""

from auvcosim.model.slave import CoreSlave, keep_module_alive
from auvcosim.model.trajectory import Trajectory

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class ReferenceTrajectory(CoreSlave):
    core_class = Trajectory
