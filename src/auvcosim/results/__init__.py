"""Result files and the summary contract: what a run leaves behind.

* :mod:`~auvcosim.results.writers`: result files streamed as the run goes (CSV, MAT), renamed
  into place only when whole, with an ``# INCOMPLETE`` marker after a failure;
* :mod:`~auvcosim.results.summary`: whole-result CSV/MAT/JSON helpers and the summary metrics of
  the interface contract (selected candidate, estimates, settle times, steady errors, forces),
  found by each component's role, whatever it is called.

Used by the command line, campaigns, the study and the reports alike.
"""
