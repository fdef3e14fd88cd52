"""FMU Environment: the sea state, a constant or Gauss-Markov current and first-order wave
forces from a JONSWAP spectrum, at the vehicle's position (direct feedthrough from it).

A thin FMI 2.0 co-simulation wrapper over :class:`auvcosim.model.environment.Environment`: the
variables come from ``auvcosim.model.variables``, the FMI behaviour from
:class:`auvcosim.model.slave.CoreSlave`. ``python build_fmus.py`` builds it and puts the
auvcosim cores into the FMU's resources.
"""

from auvcosim.model.environment import Environment as EnvironmentCore
from auvcosim.model.slave import CoreSlave, keep_module_alive

keep_module_alive(globals())  # pythonfmu 0.7 reference-count workaround: see its docstring


class Environment(CoreSlave):
    core_class = EnvironmentCore
