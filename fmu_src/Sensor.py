"""FMU Sensor: noise, quantisation, delay and dropouts on the plant's eta, eta_d, eta_dd
(T*_applied delayed with the acceleration), between the plant and the controller.

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.model.sensor.Sensor`: the variables
come from ``auvcosim.model.variables``, the FMI behaviour from
:class:`auvcosim.model.slave.CoreSlave`. ``python build_fmus.py`` builds it and puts the
auvcosim cores into the FMU's resources.
"""

from auvcosim.model.sensor import Sensor as SensorCore
from auvcosim.model.slave import CoreSlave, keep_module_alive

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class Sensor(CoreSlave):
    core_class = SensorCore
