"""An independent replay of ERL-Re2's generation records (terl_ray.algorithms.erl_re2).

Re-derives what ``yeshenpy/ERL-Re2``'s ``Agent.train`` must have done each generation: the
warm-up (no EA evaluation and zero fitnesses until the RL agent has taken ``init_steps``
steps of its own, which it takes with random actions), the fitness of a full episode or
of a short rollout (at most H steps; discounted return plus gamma^H times the PeVFA's
bootstrap exactly when H steps were taken), the epoch on the heads (rank, elites, their
copies unchanged, untouched slots unchanged, new elites not mutated), the training
condition and its update count (every step of the generation), the injection of the RL
head into the worst slot, and (replay_protocol) every step counted, with the champion
and the RL agent both tested at each test point. Imports nothing from terl_ray.
"""

from __future__ import annotations

import math

from .replay_protocol import ReplayError, check_cut_generation, check_protocol, expect


def check_erl_re2_log(events: list[dict], pop_size: int, num_evals: int, elite_fraction: float, synch_period: int,
                      init_steps: int, time_steps: int, discount: float, train_min_buffer: int, capacity: int,
                      total_steps: int, test_every: int, complete: bool = True) -> dict:
    k = int(pop_size)
    ne = max(1, int(elite_fraction * k))
    events = [e for e in events if e.get("kind") in ("generation", "test", "algorithm", "budget")]
    prev = None
    rl_frames = evo = injections = updates_total = 0
    modes = {"warm-up": 0, "episode": 0, "short": 0}
    for idx, ev in enumerate(events):
        if ev["kind"] == "algorithm":
            s = ev["settings"]
            expect(s["pop_size"] == k and s["init_steps"] == init_steps and s["time_steps"] == time_steps
                   and s["synch_period"] == synch_period, "settings", idx, ev)
            expect(ev["rl_individual"] == k and ev["ea_individuals"] == list(range(k)), "roles", idx, ev)
            continue
        if ev["kind"] != "generation":
            continue
        f = ev["fitness"]
        expect(len(f) == k, "one fitness per head", idx, ev)
        if prev is not None:
            expect(ev["digests_before"] == prev["digests_after"], "the heads are not the last ones", idx, ev)
        ea_on = rl_frames >= init_steps
        if ev.get("cut_by_budget"):  # the budget stopped the EA's evaluation (a warm-up is never cut)
            expect(ea_on and ev["mode"] in ("episode", "short"), "only an EA evaluation can be cut", idx, ev)
            evo += 1
            expect(ev["evo_times"] == evo, "EA evaluations counted", idx, ev)
            mode = ev["mode"]
            modes[mode] += 1
            asked = [num_evals if mode == "episode" else 1] * k + [1]
            if mode == "episode":
                partial = [sum(r) / len(r) if r else None for r in ev["member_returns"]]
                for r, fi in zip(ev["member_returns"], f):
                    if fi is not None:
                        expect(abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean return", idx, ev)
            else:
                g_h = discount ** time_steps
                for i in range(k):
                    if f[i] is None:
                        continue
                    cut, boot = ev["cut"][i], ev["bootstrap"][i]
                    expect(ev["member_steps"][i] <= time_steps and cut == (ev["member_steps"][i] == time_steps)
                           and (boot is not None) == cut, "a short rollout and its bootstrap", idx, ev)
                    want = ev["discounted"][i] + (g_h * boot if cut else 0.0)
                    expect(math.isclose(f[i], want, rel_tol=1e-9, abs_tol=1e-9), "short fitness", idx, ev)
                partial = f
            check_cut_generation(ev, idx, asked, partial, prev["champion"] if prev else None)
            if ev.get("rl"):
                rl_frames += ev["rl"]["steps"]
            expect(ev["rl_frames"] == rl_frames, "the RL agent's steps", idx, ev)
            expect(not any(x in ev for x in ("rank", "updates", "injected", "digests_after")),
                   "a cut generation ran its epoch, training or injection", idx, ev)
            prev = ev
            continue
        expect(ev["rl"]["random"] == (rl_frames < init_steps), "random RL actions exactly before init_steps", idx, ev)
        mode = ev["mode"]
        modes[mode] += 1
        if not ea_on:
            expect(mode == "warm-up" and ev["member_steps"] == [] and f == [0.0] * k, "warm-up: no EA", idx, ev)
        else:
            evo += 1
            expect(mode in ("episode", "short") and len(ev["member_steps"]) == k, "the EA evaluates", idx, ev)
        expect(ev["evo_times"] == evo, "EA evaluations counted", idx, ev)
        if mode == "episode":
            for r, fi in zip(ev["member_returns"], f):
                expect(len(r) == num_evals and abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean return", idx, ev)
        elif mode == "short":
            g_h = discount ** time_steps
            for i in range(k):
                steps, cut, boot = ev["member_steps"][i], ev["cut"][i], ev["bootstrap"][i]
                expect(steps <= time_steps and cut == (steps == time_steps), "a short rollout is at most H steps",
                       idx, ev)
                expect((boot is not None) == cut, "bootstrap exactly when H steps were taken", idx, ev)
                want = ev["discounted"][i] + (g_h * boot if cut else 0.0)
                expect(math.isclose(f[i], want, rel_tol=1e-9, abs_tol=1e-9), "short fitness", idx, ev)
        rl_frames += ev["rl"]["steps"]
        expect(ev["rl_frames"] == rl_frames, "the RL agent's steps", idx, ev)
        # the epoch on the heads
        rank = sorted(range(k), key=lambda i: (f[i], i), reverse=True)
        expect(ev["rank"] == rank and ev["elites"] == rank[:ne], "rank / elites", idx, ev)
        expect(ev["champion"] == f.index(max(f)), "the champion is the fittest", idx, ev)
        u, o = list(ev["unselected"]), list(ev["selected"])
        expect(sorted(u) == sorted(set(range(k)) - set(o) - set(rank[:ne])), "unselected", idx, ev)
        new_elites = [u.pop(0) if u else o.pop(0) for _ in range(ne)]
        expect(ev["new_elites"] == new_elites, "new elites", idx, ev)
        expect(not set(ev["mutated"]) & set(new_elites), "a new elite mutated", idx, ev)
        before, epoch = ev["digests_before"], ev["digests_epoch"]
        clones = ev["clones"]
        expect(clones[:ne] == [[e, r] for e, r in zip(rank[:ne], new_elites)], "elite copies", idx, ev)
        for j, (e, slot) in enumerate(zip(rank[:ne], new_elites)):
            if all(r != e for _, r in clones[:j]):
                expect(epoch[slot] == before[e], "an elite's copy changed", idx, ev)
        touched = {r for _, r in clones} | {s for c in ev["crossovers"] for s in c} | set(ev["mutated"])
        for slot in range(k):
            if slot not in touched:
                expect(epoch[slot] == before[slot], f"head {slot} changed though no operator made it", idx, ev)
        # training, then the injection
        trained = rl_frames >= init_steps and min(ev["t"], capacity) >= train_min_buffer
        expect(ev["trained"] == trained, f"trained {ev['trained']}, replay {trained}", idx, ev)
        want_updates = ev["t"] - ev["t_start"] if trained else 0
        expect(ev["updates"] == want_updates, "one update per step of the generation", idx, ev)
        updates_total += want_updates
        after = ev["digests_after"]
        if rl_frames >= init_steps and (ev["generation"] + 1) % synch_period == 0:
            worst = f.index(min(f))
            slot = (worst + 1) % k if worst == new_elites[0] else worst
            expect(ev["injected"] == slot and after[slot] == ev["rl_digest"], "the RL head replaces the worst", idx, ev)
            expect(all(after[i] == epoch[i] for i in range(k) if i != slot), "only the injected slot changes", idx, ev)
            injections += 1
        else:
            expect(ev["injected"] is None and after == epoch, "no injection due", idx, ev)
        prev = ev

    out = check_protocol(events, total_steps, test_every, lambda g: [("champion", g["champion"]), ("rl", k)],
                         complete=complete)
    out.update(injections=injections, updates=updates_total, modes=modes, rl_frames=rl_frames)
    return out


__all__ = ["ReplayError", "check_erl_re2_log"]
