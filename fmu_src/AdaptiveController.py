"""FMU AdaptiveController: the classical baseline, Slotine and Li's adaptive computed torque
per DOF, with the supervisor's force and estimate outputs (direct feedthrough to the force).

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.model.adaptive.AdaptiveController`:
the variables come from ``auvcosim.model.variables``, the FMI behaviour from
:class:`auvcosim.model.slave.CoreSlave`. ``python build_fmus.py`` builds it and puts the
auvcosim cores into the FMU's resources.
"""

from auvcosim.model.adaptive import AdaptiveController as AdaptiveCore
from auvcosim.model.slave import CoreSlave, keep_module_alive

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class AdaptiveController(CoreSlave):
    core_class = AdaptiveCore
