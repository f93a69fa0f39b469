"""Runs to tables and figures; reads run folders only (no Ray, no training).

- :mod:`.results`: run folders to one pandas table (reads gzipped logs too);
- :mod:`.report`: Table 2, Figures 3 and 4, and the report of ``python -m terl_ray.report``.
"""
