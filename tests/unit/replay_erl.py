"""An independent replay of ERL's generation records (terl_ray.algorithms.erl).

Re-derives from each generation's fitnesses, and the random draws the record declares,
what ``run_erl.py`` ``Agent.train`` and ``SSNE.epoch`` (ShawK91/Evolutionary-Reinforcement-
Learning@6019399f) must have done: the rank, the elites, the tournament winners, the
unselected, which slots receive the elite copies, the crossover pairs and their parents,
that the elite copies are unchanged (by replaying every clone on the weight digests),
that members nobody touched are unchanged, that the new elites are not mutated, when
the RL agent trains and for how many updates, when its actor is injected and into which
slot, and (replay_protocol) that every step is counted and tests come at the right
points on the champion. Imports nothing from terl_ray.
"""

from __future__ import annotations

from .replay_protocol import ReplayError, check_cut_generation, check_protocol, expect


def check_erl_log(events: list[dict], pop_size: int, num_evals: int, elite_fraction: float, synch_period: int,
                  tournament_size: int, learning_starts: int, capacity: int, total_steps: int, test_every: int,
                  complete: bool = True) -> dict:
    k = int(pop_size)
    ne = max(1, int(elite_fraction * k))
    events = [e for e in events if e.get("kind") in ("generation", "test", "algorithm", "budget")]
    games = 0
    prev_after = None
    prev_champion = None
    injections = updates_total = 0
    for idx, ev in enumerate(events):
        if ev["kind"] == "algorithm":
            s = ev["settings"]
            expect(s["pop_size"] == k and s["num_evals"] == num_evals and s["synch_period"] == synch_period
                   and s["elite_fraction"] == elite_fraction, "settings differ from the run's", idx, ev)
            expect(ev["rl_individual"] == k and ev["ea_individuals"] == list(range(k)), "roles", idx, ev)
            continue
        if ev["kind"] != "generation":
            continue
        f = ev["fitness"]
        expect(len(f) == k and len(ev["member_steps"]) == k, "one fitness per EA member", idx, ev)
        if prev_after is not None:
            expect(ev["digests_before"] == prev_after, "the population is not the previous generation's", idx, ev)
        if ev.get("cut_by_budget"):  # the budget stopped it: episodes in job order, the champion, nothing else
            partial = [sum(r) / len(r) if r else None for r in ev["member_returns"]]
            counts = check_cut_generation(ev, idx, [num_evals] * k + [1], partial, prev_champion)
            for r, fi in zip(ev["member_returns"], f):
                if fi is not None:
                    expect(abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean of num_evals returns", idx, ev)
            games += sum(counts)
            expect(ev["num_games"] == games, "episode count", idx, ev)
            expect(not any(x in ev for x in ("rank", "updates", "injected", "digests_after")),
                   "a cut generation ran its epoch, training or injection", idx, ev)
            prev_champion = ev["champion"]
            continue
        for r, fi in zip(ev["member_returns"], f):
            if r is None:  # a call retried after a restore: its first attempt's fitness and steps
                continue
            expect(len(r) == num_evals and abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean of num_evals returns",
                   idx, ev)
        # ranking, elites, champion, worst
        rank = sorted(range(k), key=lambda i: (f[i], i), reverse=True)
        expect(ev["rank"] == rank, f"rank {ev['rank']}, replay {rank}", idx, ev)
        expect(ev["elites"] == rank[:ne], "elites are not the top by fitness", idx, ev)
        expect(ev["champion"] == f.index(max(f)) and ev["worst"] == f.index(min(f)), "champion / worst", idx, ev)
        # tournament selection
        draws = ev["draws"]
        expect(len(draws) == k - ne and all(len(d) == tournament_size and all(0 <= v < k for v in d) for d in draws),
               "tournament draws", idx, ev)
        winners = sorted({rank[min(d)] for d in draws})
        sel = ev["selected"]
        expect(sel[: len(winners)] == winners and len(sel) % 2 == 0 and len(sel) - len(winners) in (0, 1)
               and set(sel) == set(winners), f"selected {sel}, winners {winners}", idx, ev)
        unsel = ev["unselected"]
        expect(sorted(unsel) == sorted(set(range(k)) - set(sel) - set(rank[:ne])), "unselected", idx, ev)
        # elitism: replay the pops
        u, o = list(unsel), list(sel)
        new_elites = [u.pop(0) if u else o.pop(0) for _ in range(ne)]
        expect(ev["new_elites"] == new_elites, f"new elites {ev['new_elites']}, replay {new_elites}", idx, ev)
        clones = ev["clones"]
        expect(clones[:ne] == [[e, r] for e, r in zip(rank[:ne], new_elites)], "elite clones", idx, ev)
        # crossover of the remaining unselected (one repeated if odd)
        npairs = (len(u) + 1) // 2
        cross = ev["crossovers"]
        pair_clones = clones[ne:]
        expect(len(pair_clones) == 2 * npairs, "two clones per crossover pair", idx, ev)
        expect(len(cross) >= npairs, "every unselected pair is crossed", idx, ev)
        padded = list(u)
        if len(u) % 2:
            expect(cross[npairs - 1][1] in u, "the odd unselected pairs with one of them", idx, ev)
            padded.append(cross[npairs - 1][1])
        for p in range(npairs):
            i, j = padded[2 * p], padded[2 * p + 1]
            expect(cross[p] == [i, j], f"pair {p} is {cross[p]}, replay {[i, j]}", idx, ev)
            (mi, ri), (mj, rj) = pair_clones[2 * p], pair_clones[2 * p + 1]
            expect(ri == i and rj == j and mi in new_elites and mj in o, "a child pair gets an elite copy and a "
                   "selected member", idx, ev)
            expect(ev["op"][i] == "crossover" or i == j or padded.count(i) > 1, "op of a crossover child", idx, ev)
        extra = cross[npairs:]
        opairs = list(zip(o[0::2], o[1::2]))
        expect(all(tuple(c) in opairs for c in extra), "a selected pair crossed that is not a pair", idx, ev)
        # mutation spares the new elites
        expect(not set(ev["mutated"]) & set(new_elites), "a new elite was mutated", idx, ev)
        # digests: replay clones; crossed and mutated slots become unknown
        d = list(ev["digests_before"])
        order = [("clone", c) for c in clones[:ne]]
        for p in range(npairs):
            order += [("clone", pair_clones[2 * p]), ("clone", pair_clones[2 * p + 1]), ("cross", cross[p])]
        order += [("cross", c) for c in extra] + [("mut", [m]) for m in ev["mutated"]]
        for op, args in order:
            if op == "clone":
                d[args[1]] = d[args[0]]
            else:
                for s in args:
                    d[s] = None
        for s in range(k):
            if d[s] is not None:
                expect(ev["digests_epoch"][s] == d[s], f"slot {s} should hold {d[s]} after the epoch", idx, ev)
        for j, s in enumerate(new_elites):  # elites copied unchanged
            expect(ev["digests_epoch"][s] is not None and d[s] is not None, "elite copy", idx, ev)
            if all(r != rank[j] for _, r in clones[:j]):
                expect(ev["digests_epoch"][s] == ev["digests_before"][rank[j]], "an elite copy changed", idx, ev)
        # RL agent: one noisy episode, trains one update per generation step, injection
        games += k * num_evals + 1
        expect(ev["num_games"] == games, "episode count", idx, ev)
        expect(ev["rl"]["individual"] == k and ev["rl"]["steps"] > 0, "the RL agent's episode", idx, ev)
        trained = min(ev["t"], capacity) > learning_starts
        expect(ev["trained"] == trained, f"trained = {ev['trained']}, replay {trained}", idx, ev)
        want_updates = ev["t"] - ev["t_start"] if trained else 0
        expect(ev["updates"] == want_updates, f"updates {ev['updates']}, replay {want_updates}", idx, ev)
        updates_total += want_updates
        inject = trained and games % synch_period == 0
        if inject:
            injections += 1
            w = ev["worst"]
            expect(ev["injected"] == w, f"the RL actor must replace the worst member {w}", idx, ev)
            expect(ev["digests_after"][w] == ev["rl_digest"], "the injected slot does not hold the RL actor", idx, ev)
            expect(all(a == b for s, (a, b) in enumerate(zip(ev["digests_after"], ev["digests_epoch"])) if s != w),
                   "only the worst slot changes at injection", idx, ev)
        else:
            expect(ev["injected"] is None and ev["digests_after"] == ev["digests_epoch"], "no injection due", idx, ev)
        prev_after = ev["digests_after"]
        prev_champion = ev["champion"]

    def deployed(g):
        return "champion", g["champion"]

    out = check_protocol(events, total_steps, test_every, deployed, complete=complete, also=("rl", k))
    out.update(injections=injections, updates=updates_total)
    return out


__all__ = ["ReplayError", "check_erl_log"]
