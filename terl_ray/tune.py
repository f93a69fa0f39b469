"""``python -m terl_ray.tune CONFIG.yaml``: an experiment grid on Ray Tune.

The entry point only; the trainable and the grid runner are in :mod:`terl_ray.service.tune`.
"""

from __future__ import annotations

import sys

from terl_ray.service.tune import main

if __name__ == "__main__":
    sys.exit(main())
