"""auvcosim: FMI/SSP co-simulation of the adaptive unfalsified AUV controller.

The package is layered; a module imports only from its own layer or those below it (a test
checks the import graph):

* :mod:`auvcosim.model`: the paper's equations as numpy cores, and the pythonfmu slave adapter
  (what goes into an FMU);
* :mod:`auvcosim.errors`, :mod:`auvcosim.files`, :mod:`auvcosim.fmu`: the error hierarchy,
  atomic and reproducible files, FMU model descriptions;
* :mod:`auvcosim.ssp`, :mod:`auvcosim.scenarios`, :mod:`auvcosim.cosim`,
  :mod:`auvcosim.export`: SSP read/write/pack (the file format), the scenario catalogue, the
  co-simulation algorithm and its units, the FMU builds;
* :mod:`auvcosim.results`: result files (CSV, MAT) and the summary contract;
* :mod:`auvcosim.simulation`: load a system, apply settings, pick an engine, run;
* :mod:`auvcosim.analysis`: stability, claims, the verification and reproduction
  reports, run metrics;
* :mod:`auvcosim.campaign`: many runs on Dask (TOML specs, journal, table, report);
* :mod:`auvcosim.study`: controllers x scenarios on campaigns (``auvcosim study``);
* :mod:`auvcosim.cli`: the command line.
"""

from .model import __version__

__all__ = ["__version__"]
