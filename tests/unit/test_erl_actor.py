"""erl.actor / pderl.actor 'authors': the authors' 128-128 tanh actor with their LayerNorm
(terl_ray.core.nets, its learner terl_ray.algorithms.erl.actor), on TD3's critic: shapes, the forward pass against an
independent numpy computation, the learner's update, the flat-vector operators, a
generation loop replayed by the checker, checkpoint resume, policy files, validation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from terl_ray.algorithms.config import erl_settings, run_config
from terl_ray.algorithms.erl.actor import AuthorsActorLearner
from terl_ray.core.config import ConfigError, TD3Config
from terl_ray.core.nets import AUTHORS_HIDDEN, AuthorsActor, authors_layout, authors_normalised
from terl_ray.core.td3 import TD3Learner

OBS, ACT = 3, 1
LOW, HIGH = np.array([-2.0], np.float32), np.array([2.0], np.float32)


def numpy_actor(flat: np.ndarray, obs: np.ndarray, hidden=AUTHORS_HIDDEN) -> np.ndarray:
    """The authors' Actor.forward written out in float64 numpy: per hidden layer
    tanh(gamma (z - mean) / (std_unbiased + 1e-6) + beta), then tanh of the output layer,
    scaled to [-2, 2]."""
    i, h = 0, obs.astype(np.float64)
    dims = [OBS, *hidden]

    def take(*shape):
        nonlocal i
        n = int(np.prod(shape))
        out = flat[i:i + n].astype(np.float64).reshape(shape)
        i += n
        return out

    for a, b in zip(dims, dims[1:]):
        w, bias, g, beta = take(b, a), take(b), take(b), take(b)
        z = h @ w.T + bias
        std = z.std(axis=-1, ddof=1, keepdims=True)
        h = np.tanh(g * (z - z.mean(axis=-1, keepdims=True)) / (std + 1e-6) + beta)
    w, bias = take(ACT, dims[-1]), take(ACT)
    assert i == flat.size
    return np.tanh(h @ w.T + bias) * 2.0


def test_auto_precision_is_float32_for_the_authors_actor():
    # Its update has no bf16 path: 'auto' (bf16 on an AMX CPU) must not pick bf16 for it, and
    # an explicit bf16 is refused before any work (it failed at the first update before).
    lrn = AuthorsActorLearner(OBS, ACT, [-2.0], [2.0], TD3Config(precision="auto"), 0)
    assert lrn.cfg.precision == "float32"
    assert run_config({"algo": "erl", "erl": {"actor": "authors"}, "td3": {"precision": "auto"}}).td3.precision == "auto"
    with pytest.raises(ValueError, match="trains in float32 only"):
        AuthorsActorLearner(OBS, ACT, [-2.0], [2.0], TD3Config(precision="bf16"), 0)


def test_shapes_and_forward_pass():
    m = AuthorsActor(OBS, ACT, (HIGH - LOW) / 2, (HIGH + LOW) / 2)
    assert [tuple(p.shape) for p in m.parameters()] == authors_layout(OBS, ACT)
    assert authors_layout(OBS, ACT) == [(128, 3), (128,), (128,), (128,), (128, 128), (128,), (128,), (128,),
                                        (1, 128), (1,)]
    flat = torch.nn.utils.parameters_to_vector(m.parameters()).detach().numpy()
    assert flat.size == 128 * 3 + 128 * 3 + 128 * 128 + 128 * 3 + 128 + 1
    gen = np.random.default_rng(0)
    flat = flat + gen.normal(0, 0.3, flat.size).astype(np.float32)  # gamma, beta away from 1, 0
    torch.nn.utils.vector_to_parameters(torch.from_numpy(flat.copy()), m.parameters())
    obs = gen.normal(0, 1, (7, OBS)).astype(np.float32)
    with torch.no_grad():
        got = m(torch.from_numpy(obs)).numpy()
        params = [torch.from_numpy(flat.copy())[a:b].reshape(s) for (a, b), s in
                  zip(_bounds(authors_layout(OBS, ACT)), authors_layout(OBS, ACT))]
        fn = authors_normalised(params, torch.from_numpy(obs)).numpy() * 2.0
    want = numpy_actor(flat, obs)
    assert np.allclose(got, want, atol=1e-5) and np.allclose(fn, want, atol=1e-5)
    # ddpg.py Actor(init=True): the output layer starts at a tenth of nn.Linear's range
    m2 = AuthorsActor(OBS, ACT, (HIGH - LOW) / 2, (HIGH + LOW) / 2)
    assert float(m2.net[-1].weight.detach().abs().max()) <= 0.1 / np.sqrt(128) + 1e-7


def _bounds(layout):
    i, out = 0, []
    for s in layout:
        n = int(np.prod(s))
        out.append((i, i + n))
        i += n
    return out


def _batches(k, n=32, seed=0):
    g = np.random.default_rng(seed)
    return {"obs": g.normal(size=(k, n, OBS)).astype(np.float32), "act": g.uniform(-2, 2, (k, n, ACT)).astype(np.float32),
            "rew": g.normal(size=(k, n, 1)).astype(np.float32), "next_obs": g.normal(size=(k, n, OBS)).astype(np.float32),
            "term": (g.random((k, n, 1)) < 0.1).astype(np.float32)}


def test_learner_keeps_td3s_critic_and_trains_the_authors_actor():
    cfg = TD3Config(hidden_sizes=(32, 32), batch_size=32)
    lrn = AuthorsActorLearner(OBS, ACT, LOW, HIGH, cfg, seed=3)
    td3 = TD3Learner(OBS, ACT, LOW, HIGH, cfg, seed=3)
    for a, b in zip(lrn.critic.parameters(), td3.critic.parameters()):  # the critic is TD3's, as initialised
        assert torch.equal(a, b)
    assert lrn.actor_num_params() == sum(int(np.prod(s)) for s in authors_layout(OBS, ACT))
    before = lrn.get_actor_flat()
    target_before = torch.nn.utils.parameters_to_vector(lrn.actor_target.parameters()).detach().clone()
    assert lrn.updates(_batches(6)) == 6
    after = lrn.get_actor_flat()
    assert not np.allclose(before, after) and np.all(np.isfinite(after))
    assert set(lrn.last_losses) == {"critic_loss", "actor_loss"} and all(np.isfinite(list(lrn.last_losses.values())))
    # polyak moved the actor target (LayerNorm's gamma and beta included) toward the actor
    target = torch.nn.utils.parameters_to_vector(lrn.actor_target.parameters()).detach()
    assert not torch.equal(target, target_before)
    # the whole state round-trips: a learner loaded from it continues identically
    twin = AuthorsActorLearner(OBS, ACT, LOW, HIGH, cfg, seed=99)
    twin.load_state_dict(lrn.state_dict())
    lrn.updates(_batches(2, seed=1))
    twin.updates(_batches(2, seed=1))
    assert np.array_equal(lrn.get_actor_flat(), twin.get_actor_flat())
    a = lrn.act(np.zeros(OBS, np.float32))
    assert a.shape == (ACT,) and -2 <= a[0] <= 2
    with pytest.raises(ValueError, match="cuda_graphs"):
        AuthorsActorLearner(OBS, ACT, LOW, HIGH, TD3Config(cuda_graphs=True, device="cuda"), seed=0)


def test_the_flat_vector_operators_on_the_authors_actor():
    from terl_ray.algorithms.operators import MutationParams, erl_crossover, erl_mutate, ssne_epoch
    from terl_ray.algorithms.pderl.operators import distill, proximal_mutation

    layout = authors_layout(OBS, ACT)
    g = np.random.default_rng(1)
    pop = [torch.nn.utils.parameters_to_vector(AuthorsActor(OBS, ACT, np.ones(1), np.zeros(1)).parameters())
           .detach().numpy().copy() for _ in range(4)]
    one_d = [i for i, s in enumerate(layout) if len(s) == 1]
    bounds = _bounds(layout)
    y, made = erl_mutate(pop[0], layout, g, MutationParams(super_prob=0.3, reset_prob=0.3))
    for i in one_d:  # ERL mutates weight matrices only: biases, gamma, beta unchanged
        a, b = bounds[i]
        assert np.array_equal(y[a:b], pop[0][a:b])
    c1, c2 = erl_crossover(pop[0], pop[1], layout, g)
    assert c1.shape == pop[0].shape and np.all(np.isin(c1, np.concatenate([pop[0], pop[1]])))
    new, rec = ssne_epoch(pop, [1.0, 3.0, 2.0, 0.0], layout, g, 0.25)
    assert len(new) == 4 and np.array_equal(new[rec.new_elites[0]], pop[1])
    obs = g.normal(size=(64, OBS)).astype(np.float32)
    m, stats = proximal_mutation(pop[2], layout, obs, 0.05, g, arch="authors")
    changed = [i for i, (a, b) in enumerate(bounds) if not np.array_equal(m[a:b], pop[2][a:b])]
    assert changed and all(len(layout[i]) == 2 for i in changed)  # LayerNorm's gamma, beta left as they are
    targets = np.tanh(g.normal(size=(64, ACT))).astype(np.float32)
    child, st = distill(pop[3], layout, obs, targets, g, epochs=4, batch_size=32, arch="authors")
    assert st["steps"] == 8 and st["mse_last"] < st["mse_first"]


ERL_AUTHORS = {"env": "Pendulum-v1", "algo": "erl", "seed": 0, "total_steps": 1300, "schedule": "sequential",
               "checkpoint_every": 600, "keep_checkpoints": 5,
               "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32, "buffer_capacity": 100_000},
               "terl": {"test_every": 500, "test_episodes": 1},
               "erl": {"pop_size": 2, "synch_period": 1, "actor": "authors"}}


def test_erl_runs_replays_and_resumes_with_the_authors_actor(tmp_path):
    from terl_ray.loops.coordinator import LocalPopulation
    from terl_ray.core.checkpoints import list_checkpoints
    from terl_ray.loops.generations import GenerationLoop, population_config, run_generations_local
    from terl_ray.algorithms.policies import run_policy_record
    from terl_ray.core.policy import Policy
    from terl_ray.core.envs import check_env

    from .replay_erl import check_erl_log

    cfg = run_config(ERL_AUTHORS)
    loop, ev = run_generations_local(cfg, run_dir=tmp_path)
    s = erl_settings(cfg)
    out = check_erl_log(ev, s["pop_size"], s["num_evals"], s["elite_fraction"], s["synch_period"],
                        s["tournament_size"], cfg.td3.learning_starts, cfg.td3.buffer_capacity, cfg.total_steps,
                        cfg.terl.test_every)
    assert out["updates"] > 0 and out["injections"] > 0 and s["actor"] == "authors"
    assert all(x.size == sum(int(np.prod(sh)) for sh in authors_layout(3, 1)) for x in loop.method.pop)
    # resume from the first checkpoint = the straight run
    ckpts = list_checkpoints(tmp_path)
    st = json.loads((ckpts[0] / "coordinator.json").read_text())
    again = GenerationLoop(cfg, LocalPopulation(population_config(cfg)))
    again.load_checkpoint(ckpts[0])
    rest = again.run()
    strip = [{k: v for k, v in e.items() if k != "wall_time"} for e in ev if e["kind"] not in ("checkpoint", "resumed")]
    rest = [{k: v for k, v in e.items() if k != "wall_time"} for e in rest if e["kind"] not in ("checkpoint", "resumed")]
    assert 0 < st["t"] < cfg.total_steps and rest == strip[len(strip) - len(rest):]
    # the deployed champion as a policy file plays what the learner's act plays
    spec = check_env(cfg.env)
    flat = loop.method.champion
    pol = Policy(run_policy_record(cfg, spec, flat, which="final"))
    assert pol.arch == "authors"
    lrn = loop.pop.individuals[0].learner if hasattr(loop.pop, "individuals") else None
    obs = np.array([0.3, -0.2, 0.5], np.float32)
    if lrn is not None:
        lrn.set_actor_flat(flat)
        assert np.array_equal(pol(obs), lrn.act(obs))
    with torch.no_grad():
        m = AuthorsActor(3, 1, np.array([2.0]), np.array([0.0]))
        torch.nn.utils.vector_to_parameters(torch.from_numpy(flat.copy()), m.parameters())
        assert np.allclose(pol(obs), m(torch.from_numpy(obs[None]))[0].numpy())


@pytest.mark.parametrize("over,field", [({"erl.actor": "lstm"}, "erl.actor"), ({"pderl.actor": "TD3"}, "pderl.actor"),
                                        ({"algo": "erl", "erl.actor": "authors", "td3.cuda_graphs": True,
                                          "td3.device": "cuda"}, "td3.cuda_graphs"),
                                        ({"algo": "pderl", "pderl.actor": "authors", "td3.precision": "bf16"},
                                         "td3.precision")])
def test_validation_names_the_field(over, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.") + " = .* is invalid") as err:
        run_config({}, **over)
    assert "\n" not in str(err.value)
    assert run_config({"algo": "pderl", "pderl": {"actor": "authors"}}).pderl.actor == "authors"
    assert run_config({"algo": "erl"}).erl.actor == "td3"
