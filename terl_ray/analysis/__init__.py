"""Runs to tables and figures; reads run folders only (no Ray, no training).

- :mod:`.results`: run folders to one pandas table (reads gzipped logs too);
- :mod:`.report`: the report of ``python -m terl_ray.report``: Table 2, Figures 3-5, the
  event-log diagnostics, and the statistics of
- :mod:`.stats`: IQM, stratified-bootstrap CIs, P(X > Y), power (rliable);
- :mod:`.diagnostics`: per-run counts from the event logs (copies into b, updates, stages).
"""
