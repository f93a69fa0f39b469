"""An independent replay of PDERL's generation records (terl_ray.algorithms.pderl).

Re-derives from each generation's fitnesses and the draws the record declares what
``crisbodnar/pderl``'s ``Agent.train`` and ``SSNE.epoch`` (``-distil -proximal_mut``) must
have done: the rank, elites, tournament winners, unselected, where the elites' copies go,
the pairs by summed fitness (``sort_groups_by_fitness``, re-implemented here) and which
unselected slot gets which pair's child (the fitter parent imitated, the other the
start), that the new elites are not mutated and are the elites' weights unchanged, that
no other slot changed unless an operator made it, the sizes of every genetic memory
(evaluation, clones, the children's half-and-half memories, the injection), when the RL
agent trains and how much, when its actor is injected and into which slot, and
(replay_protocol) that every step is counted and the champion is tested at the right
points. Imports nothing from terl_ray.
"""

from __future__ import annotations

from .replay_protocol import ReplayError, check_cut_generation, check_protocol, expect


def _groups(genomes, f):
    out = []
    for i in range(len(genomes)):
        for j in range(i + 1, len(genomes)):
            a, b = genomes[i], genomes[j]
            out.append((b, a, f[a] + f[b]) if f[a] < f[b] else (a, b, f[a] + f[b]))
    order = sorted(range(len(out)), key=lambda n: (-out[n][2], n))
    return [out[n] for n in order]


def check_pderl_log(events: list[dict], pop_size: int, num_evals: int, elite_fraction: float, synch_period: int,
                    tournament_size: int, genetic_memory: int, learning_starts: int, capacity: int, total_steps: int,
                    test_every: int, complete: bool = True) -> dict:
    k, cap, half = int(pop_size), int(genetic_memory), int(genetic_memory) // 2
    ne = max(1, int(elite_fraction * k))
    events = [e for e in events if e.get("kind") in ("generation", "test", "algorithm", "budget")]
    prev = None
    injections = updates_total = distillations = mutations = 0
    rl_mem = 0
    for idx, ev in enumerate(events):
        if ev["kind"] == "algorithm":
            s = ev["settings"]
            expect(s["pop_size"] == k and s["num_evals"] == num_evals and s["synch_period"] == synch_period
                   and s["elite_fraction"] == elite_fraction and s["genetic_memory"] == cap, "settings", idx, ev)
            expect(ev["rl_individual"] == k and ev["ea_individuals"] == list(range(k)), "roles", idx, ev)
            continue
        if ev["kind"] != "generation":
            continue
        f = ev["fitness"]
        expect(len(f) == k, "one fitness per member", idx, ev)
        if ev.get("cut_by_budget"):  # the budget stopped it: episodes in job order, the champion, nothing else
            if prev is not None:
                expect(ev["digests_before"] == prev["digests_after"], "the population is not the last one", idx, ev)
                expect(ev["memory_before"] == prev["memory_after"], "the memories are not the last ones", idx, ev)
            partial = [sum(r) / len(r) if r else None for r in ev["member_returns"]]
            check_cut_generation(ev, idx, [num_evals] * k + [1], partial, prev["champion"] if prev else None)
            for r, fi in zip(ev["member_returns"], f):
                if fi is not None:
                    expect(abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean of the returns", idx, ev)
            expect(not any(x in ev for x in ("rank", "updates", "injected", "digests_after", "distillations")),
                   "a cut generation ran its epoch, training or injection", idx, ev)
            prev = ev
            continue
        for r, fi in zip(ev["member_returns"], f):
            if r is not None:
                expect(len(r) == num_evals and abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean of the returns", idx, ev)
        if prev is not None:
            expect(ev["digests_before"] == prev["digests_after"], "the population is not the last one", idx, ev)
            expect(ev["memory_before"] == prev["memory_after"], "the memories are not the last ones", idx, ev)
        else:
            expect(ev["memory_before"] == [0] * k, "memories start empty", idx, ev)
        rank = sorted(range(k), key=lambda i: (f[i], i), reverse=True)
        expect(ev["rank"] == rank and ev["elites"] == rank[:ne], "rank / elites", idx, ev)
        expect(ev["champion"] == f.index(max(f)), "the champion is the fittest", idx, ev)
        draws = ev["draws"]
        expect(len(draws) == k - ne and all(len(d) == tournament_size for d in draws), "tournaments", idx, ev)
        winners = sorted({rank[min(d)] for d in draws})
        sel = ev["selected"]
        expect(sel[:len(winners)] == winners and len(sel) % 2 == 0 and set(sel) == set(winners), "selected", idx, ev)
        unsel = ev["unselected"]
        expect(sorted(unsel) == sorted(set(range(k)) - set(sel) - set(rank[:ne])), "unselected", idx, ev)
        u, o = list(unsel), list(sel)
        new_elites = [u.pop(0) if u else o.pop(0) for _ in range(ne)]
        expect(ev["new_elites"] == new_elites and ev["clones"] == [[e, r] for e, r in zip(rank[:ne], new_elites)],
               "elite copies", idx, ev)
        groups = _groups(new_elites + o, f)
        expect([tuple(g) for g in ev["groups"]] == groups, "pairs by summed fitness", idx, ev)
        want = [[slot, groups[i % len(groups)][0], groups[i % len(groups)][1]] for i, slot in enumerate(u)]
        expect(ev["distillations"] == want, f"distillations {ev['distillations']}, replay {want}", idx, ev)
        expect(all(f[a] >= f[b] for _, a, b in want), "the imitated parent is the fitter", idx, ev)
        mutated = ev["mutated"]
        expect(not set(mutated) & set(new_elites) and set(mutated) <= set(range(k)), "a new elite mutated", idx, ev)
        distillations += len(want)
        mutations += len(mutated)
        # weights: elites copied unchanged; slots no operator touched keep theirs
        before, epoch = ev["digests_before"], ev["digests_epoch"]
        for j, (e, slot) in enumerate(zip(rank[:ne], new_elites)):
            if all(r != e for r in new_elites[:j]):  # its master was not itself overwritten by an earlier copy
                expect(epoch[slot] == before[e], "an elite's copy changed", idx, ev)
        touched = set(new_elites) | set(mutated) | {d[0] for d in want}
        for slot in range(k):
            if slot not in touched:
                expect(epoch[slot] == before[slot], f"slot {slot} changed though no operator made it", idx, ev)
        # genetic memories
        ev_mem = [min(cap, b + s) for b, s in zip(ev["memory_before"], ev["member_steps"])]
        expect(ev["memory_evaluated"] == ev_mem, "memories after the evaluation", idx, ev)
        m = list(ev_mem)
        for e, slot in zip(rank[:ne], new_elites):
            m[slot] = m[e]
        for slot, a, b in want:
            m[slot] = min(cap, min(half, m[a]) + min(half, m[b]))
        expect(ev["memory_epoch"] == m, f"memories after the epoch {ev['memory_epoch']}, replay {m}", idx, ev)
        rl_mem = min(cap, rl_mem + ev["rl"]["steps"])
        expect(ev["rl_memory"] == rl_mem, "the RL agent's memory", idx, ev)
        # RL agent
        trained = min(ev["t"], capacity) > learning_starts
        expect(ev["trained"] == trained, "trained", idx, ev)
        want_updates = ev["t"] - ev["t_start"] if trained else 0
        expect(ev["updates"] == want_updates, f"updates {ev['updates']}, replay {want_updates}", idx, ev)
        updates_total += want_updates
        after = ev["digests_after"]
        if (ev["generation"] + 1) % synch_period == 0:
            worst = f.index(min(f))
            slot = (worst + 1) % k if worst == new_elites[0] else worst
            expect(ev["injected"] == slot, f"the RL actor must replace slot {slot}", idx, ev)
            expect(after[slot] == ev["rl_digest"], "the injected slot does not hold the RL actor", idx, ev)
            expect(all(after[i] == epoch[i] for i in range(k) if i != slot), "only the injected slot changes", idx, ev)
            m[slot] = rl_mem
            injections += 1
        else:
            expect(ev["injected"] is None and after == epoch, "no injection due", idx, ev)
        expect(ev["memory_after"] == m, "memories after the injection", idx, ev)
        prev = ev

    out = check_protocol(events, total_steps, test_every, lambda g: ("champion", g["champion"]), complete=complete,
                         also=("rl", k))  # the RL agent's own test, beside the champion's
    out.update(injections=injections, updates=updates_total, distillations=distillations, mutations=mutations)
    return out


__all__ = ["ReplayError", "check_pderl_log"]
