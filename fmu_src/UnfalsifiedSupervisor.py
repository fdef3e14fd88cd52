"""FMU UnfalsifiedSupervisor: candidate bank, fictitious references, costs, hysteresis switching
and the selected candidate's computed-torque force (direct feedthrough from the measurements).

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.model.supervisor.Supervisor`: the
variables come from ``auvcosim.model.variables``, the FMI behaviour from
:class:`auvcosim.model.slave.CoreSlave`. ``python build_fmus.py`` builds it and puts the
auvcosim cores into the FMU's resources. ``bank_file`` is a path, absolute or relative to the
host's working directory.
"""

from auvcosim.model.slave import CoreSlave, keep_module_alive
from auvcosim.model.supervisor import Supervisor

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class UnfalsifiedSupervisor(CoreSlave):
    core_class = Supervisor
