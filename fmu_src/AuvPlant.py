"""FMU AuvPlant: the 4-DOF AUV, M eta_dd + D |eta_d| eta_d = T + T_E, integrated with RK4.

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.model.plant.Plant`: the variables come
from ``auvcosim.model.variables``, the FMI behaviour from :class:`auvcosim.model.slave.CoreSlave`.
``python build_fmus.py`` builds it and puts the auvcosim cores into the FMU's resources.
"""

from auvcosim.model.plant import Plant
from auvcosim.model.slave import CoreSlave, keep_module_alive

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class AuvPlant(CoreSlave):
    core_class = Plant
