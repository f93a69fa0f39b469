"""What every method runs on, knowing no method: plain Python (torch and numpy, no Ray).

Nothing here imports :mod:`terl_ray.algorithms`, :mod:`terl_ray.loops`, the Ray edge or a
CLI module (the import contracts in pyproject.toml).

- :mod:`.config`: the run's dataclasses (run, TD3, PSO, TERL, the methods' sections,
  resources), validation with errors that name the fix, YAML, ``--set`` items;
- :mod:`.envs`: supported environments, space checks, seeding;
- :mod:`.td3`: ``TD3Learner`` (the learner of every method here but ERL-Re2) and its
  kernels, actor weights as one vector; :mod:`.nets`: the encoder of ERL-Re2's learner and
  its policy files, and the authors' LayerNorm actor network ERL and PDERL may use (its
  learner is :mod:`terl_ray.algorithms.erl.actor`);
- :mod:`.buffer`: the shared replay buffer (numpy ring, idempotent episode insertion);
- :mod:`.checkpoints`: checkpoint folders (write, list, manifests, verify, choose on resume);
- :mod:`.outputs`: the event log and the run folder's files (tests.csv, summary, plots,
  TensorBoard); :mod:`.policy`: the policy files and ``load_policy``;
- :mod:`.errors`, :mod:`.faults`, :mod:`.progress`, :mod:`.procinfo`: stop reasons, fault
  hooks for tests, progress lines, process facts.

The loops that carry the methods out (the individual, TERL's coordinator, the generation
loop) are :mod:`terl_ray.loops`; :mod:`.coordinator` here only keeps ``list_checkpoints``
for ``benchmarks/kill_drill.py``.
"""
