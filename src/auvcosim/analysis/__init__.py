"""What the runs mean: stability, the paper's claims, and the reports (result files and the
summary metrics are :mod:`auvcosim.results`).

* :mod:`~auvcosim.analysis.stability`: python-control checks of A_C, Lyapunov and the bounds;
* :mod:`~auvcosim.analysis.claims`: the paper's claims, one definition each;
* :mod:`~auvcosim.analysis.bank`: every candidate's cost over a run (an observer);
* :mod:`~auvcosim.analysis.report`: self-contained HTML pages and embedded figures;
* :mod:`~auvcosim.analysis.verify`: ``auvcosim verify``, over ``verify_records`` (its typed
  inputs and results), ``verify_sections`` and ``verify_claims`` (pure section functions
  returning records), ``verify_figures`` and ``verify_html`` (one function per figure and per
  HTML section);
* :mod:`~auvcosim.analysis.reproduce`: ``auvcosim reproduce``.
"""
