"""TERL as plain Python (no torch, no Ray): Algorithm 1's controller and PSO.

- :class:`TwoStageController`: Algorithm 1's bookkeeping as a state machine. It decides *who* is
  evaluated, *who* is trained, when the best actor is copied, and when PSO and tests are
  due. It never touches networks: the coordinator (:mod:`terl_ray.loops.coordinator`) asks
  it and carries the answers out. Every rule is tagged with the line of Algorithm 1 or the
  rule of ``TERL-SPEC.md`` ("spec: ...") it implements.
- :func:`pso_step`, :func:`pso_population`: the particle swarm update on flattened actor
  weights (TERL-SPEC, "PSO on actor weights"), pure functions of vectors and a generator.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# The two readings of the stage-2 copy into b (``terl.copy_rule``, docs/algorithm.md):
# ``population_best``: Algorithm 1 line 17, the episode's new best B[i] exceeds
# max(B) = B[b] taken before it; then B[b] = B[i].
# ``own_best``: the exploitation-stage prose ("if P_i's fitness is greater than the
# previous best fitness"), the episode beats i's own previous best B[i]; then
# B[b] = max(B[b], B[i]).
from terl_ray.algorithms.config import COPY_RULES


@dataclass(frozen=True)
class Outcome:
    """What one evaluation changed, and what the coordinator must do next."""

    iteration: int
    slot: int
    stage: int
    individual: int
    fitness: float
    steps: int
    t: int
    B: list[float]
    L: list[int]
    e: int
    b: int
    improved: bool
    copied_to_best: bool
    """Stage 2: copy ``individual``'s actor into ``b`` (spec: actor only; b keeps its
    critic). When it happens depends on ``copy_rule`` (:data:`COPY_RULES`)."""
    trained: int | None
    """Who makes ``updates`` gradient updates now (None before learning starts)."""
    updates: int
    pso_due: bool
    test_points: list[int]
    """The test points (multiples of test_every) this evaluation crossed, usually none or one."""
    done: bool
    """t reached total_steps: the run stops after this slot."""

    @property
    def tests_due(self) -> int:
        """How many test points this evaluation crossed."""
        return len(self.test_points)


class TwoStageController:
    """TERL's two-stage controller (Algorithm 1 with the spec's fixes).

    Drive it as::

        while not c.done:
            c.begin_iteration()
            while c.has_next():
                i = c.next_individual()
                fitness, steps = evaluate(i)
                out = c.record(fitness, steps)
                ...carry out out.copied_to_best / out.trained / out.pso_due / out.test_points
                if out.done: break
            c.end_iteration()
    """

    def __init__(
        self,
        pop_size: int,
        total_steps: int,
        ratio: float = 0.25,
        learning_starts: int = 10_000,
        pso_interval_stage1: int = 10_000,
        pso_interval_stage2: int = 1_000,
        test_every: int = 5_000,
        copy_rule: str = "population_best",
    ):
        if pop_size < 1:
            raise ValueError(f"pop_size must be at least 1, got {pop_size}")
        if not 0.0 <= ratio <= 1.0:
            raise ValueError(f"ratio must be in [0, 1], got {ratio}")
        if copy_rule not in COPY_RULES:
            raise ValueError(f"copy_rule must be one of {', '.join(COPY_RULES)}, got {copy_rule!r}")
        self.n = int(pop_size)
        self.total_steps = int(total_steps)
        self.ratio = float(ratio)
        self.learning_starts = int(learning_starts)
        self.pso_intervals = (int(pso_interval_stage1), int(pso_interval_stage2))
        self.test_every = int(test_every)
        self.copy_rule = copy_rule
        # Line 2 (spec fix): B starts at -inf, not 0, so all-negative tasks can improve.
        self.B: list[float] = [-math.inf] * self.n
        self.L: list[int] = [0] * self.n
        self.e = 0
        self.b = 0
        self.t = 0
        self.stage = 0  # 0 = not started; set by begin_iteration
        self.iteration = -1
        self.index_list: list[int] = []
        self.slot = 0
        self.steps_since_pso = 0
        self.next_test_t = self.test_every
        self.stage2_started = False

    # ------------------------------------------------------------------ iteration

    @property
    def done(self) -> bool:
        """Line 3: the run continues while t < m."""
        return self.t >= self.total_steps

    def stage_for(self, t: int) -> int:
        """Lines 4-7: stage 1 while t < ratio * m, else stage 2."""
        return 1 if t < self.ratio * self.total_steps else 2

    def begin_iteration(self) -> dict:
        """Start an iteration: fix the stage and index_list (lines 4-8).

        Returns the iteration record of the event log; ``entered_stage2`` is True the
        first time stage 2 begins (the coordinator emits a ``stage`` event then).
        """
        if self.done:
            raise RuntimeError("the run is over: t >= total_steps")
        if self.slot < len(self.index_list):
            raise RuntimeError("begin_iteration called before the previous iteration ended")
        self.iteration += 1
        self.stage = self.stage_for(self.t)
        entered = self.stage == 2 and not self.stage2_started
        if entered:
            self.stage2_started = True
        # Line 8: n extra evaluations of e, then every individual once (0-based here).
        self.index_list = [self.e] * self.n + list(range(self.n))
        self.slot = 0
        return {
            "kind": "iteration",
            "iteration": self.iteration,
            "stage": self.stage,
            "t": self.t,
            "e": self.e,
            "b": self.b,
            "index_list": list(self.index_list),
            "entered_stage2": entered,
        }

    def has_next(self) -> bool:
        return self.slot < len(self.index_list) and not self.done

    def next_individual(self) -> int:
        """Line 9: the individual evaluated in the current slot."""
        return self.index_list[self.slot]

    def record(self, fitness: float, steps: int) -> Outcome:
        """Apply one evaluation of :meth:`next_individual` (lines 10-25)."""
        if not self.has_next():
            raise RuntimeError("no evaluation is pending in this iteration")
        i = self.index_list[self.slot]
        fitness = float(fitness)
        steps = int(steps)
        # Lines 11-12.
        self.t += steps
        self.L[i] += steps
        # Spec fix: pop_best is max(B) *before* this evaluation's update (the literal
        # `B_i > max(B)` after updating B_i can never hold).
        pop_best = max(self.B)
        improved = copied = False
        # Lines 13-16.
        if fitness > self.B[i]:
            improved = True
            self.B[i] = fitness
            self.L[i] = 0
            self.e = i
            # Lines 17-21.
            if self.stage == 1:
                if self.B[i] > pop_best:
                    self.b = i  # line 19 (stage 1 is the same under both copy rules)
            elif i != self.b:
                if self.copy_rule == "population_best":
                    if self.B[i] > pop_best:
                        # Line 21 (spec): copy i's actor into b and give b that fitness,
                        # since b now holds that actor. b itself never changes in stage 2.
                        copied = True
                        self.B[self.b] = self.B[i]
                else:
                    # own_best (the exploitation-stage prose): i beat its own previous
                    # best, so its actor goes into b; B[b] keeps the population's best
                    # fitness, max(B[b], B[i]) (spec, "Ablations").
                    copied = True
                    self.B[self.b] = max(self.B[self.b], self.B[i])
        # Lines 22-25: stage 1 trains i, stage 2 trains b; `steps` updates once learning
        # has started (spec: "Gradient updates happen only once the buffer holds
        # learning_starts transitions"; every step goes to the buffer, so its size is t).
        learning = self.t >= self.learning_starts
        trained = (i if self.stage == 1 else self.b) if learning else None
        updates = steps if learning else 0
        # Spec: the PSO interval is checked after every evaluation, in total steps since
        # the last PSO update (10,000 in stage 1, 1,000 in stage 2).
        self.steps_since_pso += steps
        pso_due = self.steps_since_pso >= self.pso_intervals[self.stage - 1]
        if pso_due:
            self.steps_since_pso = 0
        # Spec, "Reported performance": test b every test_every total steps.
        test_points = []
        while self.t >= self.next_test_t:
            test_points.append(self.next_test_t)
            self.next_test_t += self.test_every
        out = Outcome(
            iteration=self.iteration,
            slot=self.slot,
            stage=self.stage,
            individual=i,
            fitness=fitness,
            steps=steps,
            t=self.t,
            B=list(self.B),
            L=list(self.L),
            e=self.e,
            b=self.b,
            improved=improved,
            copied_to_best=copied,
            trained=trained,
            updates=updates,
            pso_due=pso_due,
            test_points=test_points,
            done=self.done,
        )
        self.slot += 1
        return out

    def end_iteration(self) -> None:
        """Lines 26-27: if L[e] > L[b] or stage 2, e = b.

        Called after the last slot, or early when the budget ran out mid-iteration.
        """
        if self.L[self.e] > self.L[self.b] or self.stage == 2:
            self.e = self.b
        self.slot = len(self.index_list)

    # ------------------------------------------------------------------ checkpoints

    def state(self) -> dict:
        """A JSON-ready snapshot (-inf written as None); it shares no list with the controller."""
        s = {k: list(v) if isinstance(v, list) else v for k, v in vars(self).items()}
        s["B"] = [None if math.isinf(x) else x for x in self.B]
        s["pso_intervals"] = list(self.pso_intervals)
        return s

    def load_state(self, s: dict) -> None:
        for k, v in s.items():
            setattr(self, k, list(v) if isinstance(v, list) else v)  # copies: s stays untouched
        self.B = [-math.inf if x is None else float(x) for x in s["B"]]
        self.pso_intervals = tuple(s["pso_intervals"])

    @classmethod
    def from_state(cls, s: dict) -> "TwoStageController":
        c = cls(pop_size=s["n"], total_steps=s["total_steps"])
        c.load_state(s)
        return c


def outcome_event(out: Outcome) -> dict:
    """The ``evaluation`` record of the event log (spec, "The event log")."""
    d = asdict(out)
    rec = {
        "kind": "evaluation",
        "iteration": d["iteration"],
        "slot": d["slot"],
        "stage": d["stage"],
        "individual": d["individual"],
        "fitness": d["fitness"],
        "steps": d["steps"],
        "t": d["t"],
        "B": [None if math.isinf(x) else x for x in d["B"]],
        "L": d["L"],
        "e": d["e"],
        "b": d["b"],
        "copied_to_best": d["copied_to_best"],
        "trained": d["trained"],
        "updates": d["updates"],
    }
    return rec


# ---------------------------------------------------------------- PSO on actor weights


def pso_step(
    x: np.ndarray,
    v: np.ndarray,
    gbest: np.ndarray,
    rng: np.random.Generator,
    w: float = 0.0,
    c1: float = 1.0,
    c2: float = 1.0,
    pbest: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One PSO step of a single particle.

    ``v' = w v + c1 r1 (pbest - x) + c2 r2 (gbest - x)``, ``x' = x + v'``, with r1, r2 drawn
    U(0, 1) per parameter. TERL treats the current individual as its own pBest
    (paper, "Exploration Stage"), which is the default ``pbest = x``: the c1 term vanishes.
    r1 is drawn either way, so the random stream does not depend on ``pbest``.

    Returns the new position and velocity (new arrays, float32 like ``x``).
    """
    x = np.asarray(x)
    if pbest is None:
        pbest = x
    r1 = rng.random(x.shape, dtype=np.float32)
    r2 = rng.random(x.shape, dtype=np.float32)
    v_new = (w * v + c1 * r1 * (pbest - x) + c2 * r2 * (gbest - x)).astype(x.dtype, copy=False)
    return x + v_new, v_new


def pso_population(
    actors: list[np.ndarray],
    velocities: list[np.ndarray],
    best: int,
    rng: np.random.Generator,
    w: float = 0.0,
    c1: float = 1.0,
    c2: float = 1.0,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Algorithm 1 line 28: move every actor but ``best`` toward gBest = ``actors[best]``.

    ``best`` itself and its velocity are returned unchanged. Particles are updated in
    index order, so the random stream is fixed for a given generator state.
    """
    gbest = actors[best]
    new_x, new_v = [], []
    for i, (x, v) in enumerate(zip(actors, velocities)):
        if i == best:
            new_x.append(x)
            new_v.append(v)
            continue
        xi, vi = pso_step(x, v, gbest, rng, w=w, c1=c1, c2=c2)
        new_x.append(xi)
        new_v.append(vi)
    return new_x, new_v
