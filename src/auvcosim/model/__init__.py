"""The model: what goes into an FMU, in the paper's symbols. numpy only.

* :mod:`~auvcosim.model.parameters`: nominal values, bounds, units, validation;
* :mod:`~auvcosim.model.variables`: the one declaration of every FMU variable;
* :mod:`~auvcosim.model.rules`: the one declaration of every parameter rule (the cores check
  through it; the C FMUs' checks are generated from it);
* :mod:`~auvcosim.model.core`: the common interface of a core (parameters, inputs, steps);
* :mod:`~auvcosim.model.plant`: the AUV, ``M eta_dd + D |eta_d| eta_d = T + T_E``, RK4
  (with a water current and thruster limits);
* :mod:`~auvcosim.model.trajectory`: the reference circle of eq. 37;
* :mod:`~auvcosim.model.controller`: computed torque, eq. 10 and 13;
* :mod:`~auvcosim.model.supervisor`: bank, fictitious references, costs, switching;
* :mod:`~auvcosim.model.environment`: a Gauss-Markov current and JONSWAP wave forces;
* :mod:`~auvcosim.model.sensor`: noise, quantisation, delay and dropouts on the measurements;
* :mod:`~auvcosim.model.adaptive`: the classical baseline, Slotine and Li's adaptive control;
* :mod:`~auvcosim.model.slave`: a core as a pythonfmu ``Fmi2Slave`` (the only module that
  imports pythonfmu);
* :mod:`~auvcosim.model.errors`: the errors the cores raise.

The build copies this package whole into every pythonfmu FMU, under a private name made of the
version and a hash of its sources (``auvcosim.export``), so an FMU runs the code it carries in
any host, ours included. Nothing here imports from outside the package but numpy, the standard
library and (in ``slave``) pythonfmu; a test checks it. Modules import each other relatively.
"""

__version__ = "0.1.0"
