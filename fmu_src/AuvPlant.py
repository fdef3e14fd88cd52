"""FMU AuvPlant: the 4-DOF AUV, M eta_dd + D |eta_d| eta_d = T + T_E, integrated with RK4.

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.plant.Plant`: the variables come
from ``auvcosim.variables``, the FMI behaviour from :class:`auvcosim.fmu_adapter.CoreSlave`.
``python build_fmus.py`` builds it and puts the auvcosim cores into the FMU's resources.
"""

from auvcosim.fmu_adapter import CoreSlave, keep_module_alive
from auvcosim.plant import Plant

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class AuvPlant(CoreSlave):
    core_class = Plant
