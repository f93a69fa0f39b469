"""The loops that carry the methods out, above the algorithms and below the Ray edge.

- :mod:`.individual`: one individual, an environment plus a learner: evaluate, train,
  test, and the method-specific work its worker does (PDERL's operators, CEM-RL's shared
  critic, ERL-Re2's heads);
- :mod:`.coordinator`: the population interface, the in-process population, TERL's
  iteration loop (``Coordinator``);
- :mod:`.generations`: the generation loop that drives ERL, CEM-RL, PDERL and ERL-Re2
  (``GenerationLoop``, the ``Ops`` their method classes call);
- :mod:`.coordinator_service`: ``CoordinatorService``, any loop plus its event log,
  checkpoint rule and policy files (in-process, or inside the Ray coordinator actor).

Nothing here imports Ray: :mod:`terl_ray.service` plugs actor handles into the same
population interface.
"""
