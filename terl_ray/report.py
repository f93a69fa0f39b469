"""``python -m terl_ray.report RUNS... --out DIR``: Table 2 and the figures from run folders.

The entry point only; the report is built in :mod:`terl_ray.analysis.report`.
"""

from __future__ import annotations

import sys

from terl_ray.analysis.report import main

if __name__ == "__main__":
    sys.exit(main())
