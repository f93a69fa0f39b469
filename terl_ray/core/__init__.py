"""The shared machinery every method runs on, plain Python (torch and numpy, no Ray).

- :mod:`.config`: the run's dataclasses (run, TD3, PSO, TERL, ERL, CEM-RL, resources),
  validation with errors that name the fix, YAML;
- :mod:`.envs`: supported environments, space checks, seeding;
- :mod:`.td3`: ``TD3Learner`` (the learner of every method here), actor weights as one vector;
- :mod:`.buffer`: the shared replay buffer (numpy ring, idempotent episode insertion);
- :mod:`.individual`: one individual, an environment plus a learner: evaluate, train, test;
- :mod:`.coordinator`: the population interface, TERL's loop (``Coordinator``), the
  in-process population, checkpoints;
- :mod:`.coordinator_service`: ``CoordinatorService``, any method's loop plus its event
  log, checkpoint rule and policy files;
- :mod:`.generations`: the generation loop that drives ERL and CEM-RL through the same
  population interface;
- :mod:`.outputs`: the event log and the run folder's files (tests.csv, summary, plots,
  TensorBoard); :mod:`.policy`: the policy files and ``load_policy``;
- :mod:`.errors`, :mod:`.faults`, :mod:`.progress`, :mod:`.procinfo`: stop reasons, fault
  hooks for tests, progress lines, process facts.
"""
