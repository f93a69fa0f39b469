"""One individual: an environment, a test environment and a complete learner (TD3's, or
the method's: :func:`terl_ray.algorithms.workers.make_learner`), plus each method's own
verbs (``algorithms/<method>/worker.py``, gathered in
:class:`~terl_ray.algorithms.workers.MethodWork`).

Plain Python. The Ray service wraps this class as an actor (``actors.py``); the unit
tests and the in-process mode use it directly. The replay buffer is passed in as any
object with ``add_episode(episode)`` and ``sample_many(k, batch_size, seed)``: the
:class:`~terl_ray.core.buffer.ReplayBuffer` itself in-process, a thin client of the buffer
actor under Ray.
"""

from __future__ import annotations

import io
import time
from typing import Any, Protocol

import numpy as np
import torch

from terl_ray.algorithms.config import RunConfig
from terl_ray.algorithms.interface import busy
from terl_ray.algorithms.workers import MethodWork, make_learner
from terl_ray.core.checkpoints import load_tensors
from terl_ray.core.errors import NonFiniteError
from terl_ray.core.envs import EnvSpec, check_env, env_rng_state, make_env, set_env_rng_state
from terl_ray.core.procinfo import peak_rss_mib


class BufferLike(Protocol):
    def add_episode(self, episode: dict[str, np.ndarray], key: Any = None, fitness: float = 0.0) -> Any: ...

    def length(self) -> int: ...

    def sample_many(self, num_batches: int, batch_size: int, seed: int) -> dict[str, np.ndarray]: ...


def individual_seeds(master_seed: int, index: int) -> dict[str, int]:
    """Seeds of individual ``index`` derived from the run's master seed."""
    ss = np.random.SeedSequence([int(master_seed), int(index)])
    a, b, c, d = (int(x) for x in ss.generate_state(4, dtype=np.uint32))
    return {"net": a, "env": b, "test_env": c, "rng": d}


class Individual(MethodWork):
    """An individual of the TERL population (paper, Fig. 1: actor + critic), and the worker
    of every other method's population member: its learner is the method's
    (:func:`~terl_ray.algorithms.workers.make_learner`) and it carries each method's own
    verbs (:class:`~terl_ray.algorithms.workers.MethodWork`).

    Args:
        index: position in the population.
        cfg: the run's config.
        buffer: the shared replay buffer (or a client of it).
        spec: the run's resolved environment (None: resolved here from ``cfg.env``).
        total_steps_before: environment steps the whole run had taken before this
            individual's first evaluation; only used for ``td3.random_steps``.
    """

    def __init__(self, index: int, cfg: RunConfig, buffer: BufferLike | None = None, spec: EnvSpec | None = None):
        self.index = int(index)
        self.cfg = cfg
        self.buffer = buffer
        torch.set_num_threads(cfg.td3.torch_threads)
        spec = spec if spec is not None else check_env(cfg.env)
        self.spec = spec
        seeds = individual_seeds(cfg.seed, index)
        self.env = make_env(cfg.env, seeds["env"], spec=spec)
        self.test_env = make_env(cfg.env, seeds["test_env"], spec=spec)
        self.rng = np.random.default_rng(seeds["rng"])
        self.learner = make_learner(cfg, spec, seeds["net"])
        self.episodes = 0
        self.env_steps = 0
        self.updates_done = 0
        # Wall time split: inside buffer calls (Ray transfers under Ray) vs everything else.
        self.timing = {"buffer_s": 0.0, "busy_s": 0.0}
        self._depth = 0
        self._extra: dict[str, Any] = {}  # what the last _episode measured beside its transitions

    def ping(self) -> int:
        """Liveness check used by the Ray population before restoring an actor."""
        return self.index

    def _buffer_call(self, method: str, *args):
        t = time.perf_counter()
        try:
            return getattr(self.buffer, method)(*args)
        finally:
            self.timing["buffer_s"] += time.perf_counter() - t

    def set_buffer(self, buffer: BufferLike) -> None:
        self.buffer = buffer

    # ----------------------------------------------------------------- Algorithm 2

    def _check_finite(self, quantity: str, *values: Any) -> None:
        for v in values:
            if not np.all(np.isfinite(v)):
                raise NonFiniteError(self.index, quantity)

    @busy
    def evaluate(self, random_actions: bool = False, key: Any = None) -> tuple[float, int]:
        """Algorithm 2: one episode with exploration noise; every transition goes to the
        shared buffer. Returns (fitness, steps).

        ``random_actions`` takes uniform actions instead (spec: optional random_steps).
        ``key`` names this evaluation in the run (the coordinator's (iteration, slot)): a
        call retried after this individual was lost and restored offers its episode under
        the same key, and the buffer keeps only the first one that reached it; the
        evaluation then returns that episode's fitness and steps, so the buffer holds
        exactly the ``t`` transitions the controller counted.

        Raises:
            NonFiniteError: a non-finite action, observation or reward; the episode is
                dropped, nothing of it enters the buffer.
        """
        fitness, steps, episode = self._episode(self.cfg.terl.sigma, random_actions)
        added = self._store([episode], key, fitness)
        if isinstance(added, tuple):  # (fitness, steps) of the episode first added under `key`
            return float(added[0]), int(added[1])
        return fitness, steps

    def _episode(self, sigma: float, random_actions: bool = False, max_steps: int | None = None,
                 discount: float | None = None) -> tuple[float, int, dict[str, np.ndarray]]:
        """One episode with Gaussian noise N(0, sigma * max_action) (none when sigma = 0);
        returns (return, steps, the episode's transitions), nothing stored yet.

        ``max_steps`` cuts the episode after that many steps (ERL-Re2's short fitness
        rollouts); the transitions keep their ``terminated`` flags. The episode dict then
        also holds ``"cut"`` (whether it was cut, i.e. did not end by itself first, or
        ended exactly at the cut) and ``"last_obs"`` (the observation after the last
        step); with ``discount`` it holds ``"discounted"``, sum_t discount^t r_t."""
        env, pol = self.env, self.learner
        obs, _ = env.reset()
        cap = env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else 100_000
        if max_steps is not None:
            cap = min(cap, int(max_steps))
        O = np.empty((cap, self.spec.obs_dim), np.float32)
        A = np.empty((cap, self.spec.act_dim), np.float32)
        R = np.empty((cap, 1), np.float32)
        N = np.empty((cap, self.spec.obs_dim), np.float32)
        T = np.zeros((cap, 1), np.float32)
        low, high = np.asarray(self.spec.act_low, np.float32), np.asarray(self.spec.act_high, np.float32)
        fitness, steps, disc, weight = 0.0, 0, 0.0, 1.0
        while True:
            if random_actions:
                a = self.rng.uniform(low, high).astype(np.float32)
            else:
                a = pol.act(obs, sigma, self.rng)
                if not np.all(np.isfinite(a)):  # NaN survives np.clip: a poisoned actor
                    raise NonFiniteError(self.index, "action")
            next_obs, r, terminated, truncated, _ = env.step(a)
            if steps >= len(O):  # an env without a time limit: grow the episode arrays
                O, A, R, N, T = (np.concatenate([x, np.zeros_like(x)]) for x in (O, A, R, N, T))
            O[steps], A[steps], R[steps, 0], N[steps] = obs, a, r, next_obs
            T[steps, 0] = float(terminated)  # truncation keeps T = 0: still bootstraps
            fitness += float(r)
            if discount is not None:
                disc += weight * float(r)
                weight *= discount
            steps += 1
            obs = next_obs
            if max_steps is not None and steps >= max_steps:
                break
            if terminated or truncated:
                break
        episode = {"obs": O[:steps], "act": A[:steps], "rew": R[:steps], "next_obs": N[:steps], "term": T[:steps]}
        self._check_finite("observation", episode["obs"], episode["next_obs"])
        self._check_finite("reward", episode["rew"], fitness)
        extra = {}
        if max_steps is not None:
            # agent.py evaluate: the bootstrap is added whenever H steps were taken, even when
            # the H-th step also ended the episode.
            extra = {"cut": steps >= max_steps, "last_obs": np.array(obs, np.float32)}
        if discount is not None:
            extra["discounted"] = disc
        self._extra = extra
        return fitness, steps, episode

    def _store(self, episodes: list[dict[str, np.ndarray]], key: Any = None, fitness: float = 0.0) -> Any:
        """Every transition of ``episodes`` to the shared buffer in one call, under ``key``
        (see :meth:`evaluate`); returns what the buffer returns: its size, or (fitness,
        steps) of what was first added under ``key``."""
        if self.buffer is None:
            raise RuntimeError("individual has no replay buffer attached")
        batch = episodes[0] if len(episodes) == 1 else {k: np.concatenate([e[k] for e in episodes]) for k in episodes[0]}
        added = self._buffer_call("add_episode", batch, key, fitness)
        self.episodes += len(episodes)
        self.env_steps += sum(len(e["rew"]) for e in episodes)
        return added

    @busy
    def rollout(self, episodes: int, sigma: float = 0.0, actor: np.ndarray | None = None, key: Any = None,
                keep_obs: bool = False, max_steps: int | None = None, discount: float | None = None,
                random_actions: bool = False) -> dict:
        """Load ``actor`` (a flat vector; None keeps this individual's own), play ``episodes``
        episodes with noise ``sigma`` (0: noise-free, the EA fitness of ERL and CEM-RL) and
        store them all in the buffer in one call under ``key`` (the generation loop's
        (generation, job)). Returns ``{"fitness": mean return, "returns", "steps": total,
        "episode_steps"}``; a retried call whose first attempt reached the buffer returns
        that attempt's fitness and steps (``returns`` and ``episode_steps`` None,
        ``retried`` True), so the buffer holds exactly the steps the loop counts.

        Options of the other methods: ``keep_obs`` also returns the observations of every
        step (``"obs"``, PDERL's genetic memory); ``max_steps`` cuts each episode after
        that many steps and ``discount`` returns each episode's discounted return
        (ERL-Re2's short fitness rollouts: ``"discounted"``, ``"cut"``, ``"last_obs"``, one
        entry per episode); ``random_actions`` plays uniform random actions (ERL-Re2's RL
        agent before its ``init_steps``). On a retried call these come from the retry's
        own episodes (the buffer keeps the first attempt's transitions and step count).

        Raises:
            NonFiniteError: as :meth:`evaluate`; nothing of the rollout enters the buffer.
        """
        if actor is not None:
            self.set_actor(actor)
        runs, extras = [], []
        for _ in range(int(episodes)):
            runs.append(self._episode(sigma, random_actions, max_steps, discount))
            extras.append(self._extra)
        returns = [float(r[0]) for r in runs]
        fitness = float(np.mean(returns))
        added = self._store([r[2] for r in runs], key, fitness)
        out: dict[str, Any] = {}
        if keep_obs:
            out["obs"] = np.concatenate([r[2]["obs"] for r in runs])
        for name in ("cut", "last_obs", "discounted"):
            if extras and name in extras[0]:
                out[name] = [e[name] for e in extras]
        if isinstance(added, tuple):
            return {"fitness": float(added[0]), "returns": None, "steps": int(added[1]), "episode_steps": None,
                    "retried": True, **out}
        return {"fitness": fitness, "returns": returns, "steps": int(sum(r[1] for r in runs)),
                "episode_steps": [int(r[1]) for r in runs], **out}

    def _sample_chunks(self, num_updates: int, batch_size: int | None = None):
        """Batches for ``num_updates`` updates, ``td3.sample_chunk`` at a time (one buffer
        call each), seeded from this individual's generator as :meth:`train` does."""
        done, chunk = 0, self.cfg.td3.sample_chunk
        bs = int(batch_size or self.cfg.td3.batch_size)
        while done < num_updates:
            k = min(chunk, num_updates - done)
            yield self._buffer_call("sample_many", k, bs, int(self.rng.integers(0, 2**63 - 1)))
            done += k

    @busy
    def train(self, num_updates: int) -> int:
        """``num_updates`` TD3 updates on batches sampled from the shared buffer.

        Batches are fetched ``td3.sample_chunk`` updates at a time (one buffer call per
        chunk), with seeds drawn from this individual's generator.
        """
        done = 0
        chunk = self.cfg.td3.sample_chunk
        while done < num_updates:
            k = min(chunk, num_updates - done)
            seed = int(self.rng.integers(0, 2**63 - 1))
            batches = self._buffer_call("sample_many", k, self.cfg.td3.batch_size, seed)
            done += self.learner.updates(batches)
            # One check per chunk (the update loop itself never syncs with the host): the
            # mean critic loss (Q against its target) and the actor loss (-Q) carry any
            # NaN/inf of the chunk; the weights catch an overflow the losses round away.
            for name, v in self.learner.last_losses.items():
                self._check_finite(name, v)
            self._check_finite("actor weights", self.learner.get_actor_flat())
        self.updates_done += done
        return done

    @busy
    def run_slot(self, train_updates: bool, learning_starts: int, t_before: int, key: Any = None) -> dict:
        """Evaluate, then train on the same number of steps if asked and learning has
        started (one remote call per slot in the parallel schedule).

        ``t_before`` is the run's step count known when the slot was launched; learning
        has started when the buffer reports at least ``learning_starts`` transitions.
        ``key``: as for :meth:`evaluate`.
        """
        fitness, steps = self.evaluate(random_actions=t_before < self.cfg.td3.random_steps, key=key)
        updates = 0
        if train_updates:
            size = self.buffer_size()
            if size >= learning_starts:
                updates = self.train(steps)
        return {"fitness": fitness, "steps": steps, "updates": updates}

    def buffer_size(self) -> int:
        return int(self._buffer_call("length"))

    # ----------------------------------------------------------------- tests

    @busy
    def test(self, episodes: int) -> list[float]:
        """Noise-free returns of ``episodes`` episodes on the separate test env
        (spec, "Reported performance"). Nothing goes to the buffer."""
        out = []
        for _ in range(episodes):
            obs, _ = self.test_env.reset()
            total, done = 0.0, False
            while not done:
                a = self.learner.act(obs)
                if not np.all(np.isfinite(a)):
                    raise NonFiniteError(self.index, "action (test)")
                obs, r, terminated, truncated, _ = self.test_env.step(a)
                total += float(r)
                done = terminated or truncated
            self._check_finite("test return", total)
            out.append(total)
        return out

    @busy
    def test_actor(self, actor: np.ndarray, episodes: int) -> list[float]:
        """:meth:`test` of the given flat actor (ERL's champion, CEM-RL's mean); this
        individual's own actor is put back afterwards."""
        own = self.get_actor()
        self.set_actor(actor)
        try:
            return self.test(episodes)
        finally:
            self.set_actor(own)

    # ----------------------------------------------------------------- weights

    def get_actor(self) -> np.ndarray:
        """The actor as a flat vector; refused if it is not finite (PSO and the stage-2
        copy must never spread non-finite weights)."""
        flat = self.learner.get_actor_flat()
        self._check_finite("actor weights", flat)
        return flat

    def set_actor(self, flat: np.ndarray) -> None:
        self._check_finite("actor weights received", flat)
        self.learner.set_actor_flat(flat)

    def release_critic(self) -> None:
        self.learner.release_critic()

    def set_threads(self, n: int) -> int:
        """Torch intra-op threads of this process from now on (b in stage 2); returns the
        count torch took."""
        torch.set_num_threads(int(n))
        return torch.get_num_threads()

    def info(self) -> dict:
        return {
            "index": self.index,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "updates": self.updates_done,
            "has_critic": self.learner.critic is not None,
            "losses": dict(self.learner.last_losses),
            "timing": dict(self.timing),
            "torch_threads": torch.get_num_threads(),
            # td3.precision as this learner resolved it ('auto' decides per machine);
            # ERL-Re2's learner has no bf16 path.
            "precision": getattr(self.learner, "precision", "float32"),
            "peak_rss_mib": peak_rss_mib(),
        }

    # ----------------------------------------------------------------- checkpoints

    def get_state(self) -> bytes:
        """Learner, RNGs and counters, serialised with ``torch.save`` (bytes travel well)."""
        state: dict[str, Any] = {
            "learner": self.learner.state_dict(),
            "rng": self.rng.bit_generator.state,
            "env_rng": env_rng_state(self.env),
            "test_env_rng": env_rng_state(self.test_env),
            "counters": (self.episodes, self.env_steps, self.updates_done),
        }
        bio = io.BytesIO()
        torch.save(state, bio)
        return bio.getvalue()

    def set_state(self, blob: bytes) -> None:
        # weights_only: tensors and plain data (the RNG states are dicts of ints), never a
        # pickled object, so a forged checkpoint file cannot run code here.
        state = load_tensors(blob, f"individual {self.index}'s state", map_location=self.learner.device)
        self.learner.load_state_dict(state["learner"])
        self.rng.bit_generator.state = state["rng"]
        set_env_rng_state(self.env, state["env_rng"])
        set_env_rng_state(self.test_env, state["test_env_rng"])
        self.episodes, self.env_steps, self.updates_done = state["counters"]
