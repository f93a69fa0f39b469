"""The Ray edge: everything that imports Ray.

- :mod:`.actors`: the individual and coordinator actors, placement, resources, restores
  of lost individuals (``RayPopulation``, the Ray implementation of the population
  interface of :mod:`terl_ray.loops.coordinator`);
- :mod:`.buffer_actor`: the shared replay buffer as an actor;
- :mod:`.driver`: the driver of one run (every check before Ray, then the run on the
  coordinator actor or in this process, writing the outputs), shared by
  ``python -m terl_ray.run``, ``terl_ray.train`` and the Tune trainable;
- :mod:`.experiment`: experiment grids (``tune_configs/*.yaml``) parsed and validated
  (no Ray itself);
- :mod:`.trials`: what every Tune trainable shares (the trial reporter, restoring a trial);
- :mod:`.tune`: the Tune trainables (TERL's family, and RLlib's through
  :mod:`terl_ray.baselines.rllib`) and ``python -m terl_ray.tune``.
"""
