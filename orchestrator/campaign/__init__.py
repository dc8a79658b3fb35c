"""Campaigns: many co-simulations of one SSP system over a design of factors, run on Dask.

- :mod:`orchestrator.campaign.spec`: the campaign file (TOML), its design (full factorial or
  Latin hypercube) and the key of each run (a hash of its full parameter set);
- :mod:`orchestrator.campaign.engine`: one run as one Dask task, the results table, resume;
- :mod:`orchestrator.campaign.stats`: statistics, figures and ``campaign_report.md``.
"""
