"""Campaigns: many scripted co-simulation runs at once, on dask.distributed.

>>> from auvcosim.campaign import run
>>> result = run("ssp/campaigns/bank_study.toml", output_dir="build/bank_study")  # doctest: +SKIP
>>> result.rows[0]["steady_rms_x"]  # doctest: +SKIP

A TOML spec names a system, fixed settings and factors (a grid, seeded random samples); every
name is checked against the system before any run starts (:mod:`.spec`). Each run is one task
(:mod:`.execute`), in this process or on dask.distributed: a ``LocalCluster`` on this machine
or an existing scheduler (:mod:`.cluster`); the system travels to each worker once
(:mod:`.payload`). Results are appended to a journal as they arrive and tabled in the spec's
order (:mod:`.table`), so the same spec gives the same table however it was run; ``index.html``
reports them (:mod:`.report`); :func:`run` ties it together (:mod:`.runner`).
"""

from __future__ import annotations

from .runner import CampaignOptions, CampaignResult, run
from .spec import CampaignSpec, RunTask, load_spec, parse_spec
from .table import METRICS, TIMING, columns

__all__ = ["run", "CampaignOptions", "CampaignResult", "CampaignSpec", "RunTask", "load_spec",
           "parse_spec", "METRICS", "TIMING", "columns"]
