"""The Ray edge: everything that imports Ray.

- :mod:`.actors`: the individual and coordinator actors, placement, resources, restores
  of lost individuals (``RayPopulation``, the Ray implementation of the population
  interface of :mod:`terl_ray.loops.coordinator`);
- :mod:`.buffer_actor`: the shared replay buffer as an actor;
- :mod:`.experiment`: experiment grids (``tune_configs/*.yaml``) parsed and validated
  (no Ray itself);
- :mod:`.trials`: what every Tune trainable shares (the trial reporter, restoring a trial);
- :mod:`.tune`: the Tune trainable and ``python -m terl_ray.tune``.
"""
