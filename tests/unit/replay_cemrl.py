"""An independent replay of CEM-RL's generation records (terl_ray.algorithms.cemrl).

Re-derives from the fitnesses what ``es_grad.py`` and ``sepCEM`` (apourchot/CEM-RL) must
have done: which members were trained and with how many critic and actor steps (from the
previous generation's steps), the ranking, the parents, the best member kept as the
elite, the damping sequence, that the variance never falls below the damping, that the
antithetic pairs sum to 2 mu, that untrained members were evaluated as sampled, the
elitism carry-over, and (replay_protocol) every step counted and tests of mu at the right
points. Imports nothing from terl_ray.
"""

from __future__ import annotations

from .replay_protocol import ReplayError, check_cut_generation, check_protocol, expect


def check_cemrl_log(events: list[dict], pop_size: int, n_grad: int, parents: int, damp: float, damp_limit: float,
                    damp_tau: float, antithetic: bool, elitism: bool, learning_starts: int, total_steps: int,
                    test_every: int, n_episodes: int = 1, complete: bool = True) -> dict:
    n = int(pop_size)
    events = [e for e in events if e.get("kind") in ("generation", "test", "algorithm", "budget")]
    prev = None
    trained_gens = 0
    for idx, ev in enumerate(events):
        if ev["kind"] == "algorithm":
            s = ev["settings"]
            expect(s["pop_size"] == n and s["n_grad"] == n_grad and s["parents"] == parents
                   and s["antithetic"] == antithetic and s["elitism"] == elitism, "settings", idx, ev)
            expect(ev["critic_holder"] == 0, "the critic lives on individual 0", idx, ev)
            continue
        if ev["kind"] != "generation":
            continue
        f = ev["fitness"]
        expect(len(f) == n and len(ev["member_steps"]) == n, "one fitness per member", idx, ev)
        cut = bool(ev.get("cut_by_budget"))
        if cut:  # the budget stopped the evaluation: episodes in job order, no refit (mu stays)
            check_cut_generation(ev, idx, [n_episodes] * n, [None] * n, None, has_champion=False)
            if prev is not None:
                expect(ev["mu_digest"] == prev["mu_digest"], "mu changed in a cut generation", idx, ev)
            expect(not any(x in ev for x in ("order", "damp", "elite")), "a cut generation refit mu", idx, ev)
        for r, fi in zip(ev["member_returns"], f):
            if cut and fi is None:
                continue
            if r is None:  # a call retried after a restore: its first attempt's fitness and steps
                continue
            expect(len(r) == n_episodes and abs(sum(r) / len(r) - fi) < 1e-9, "fitness = mean return", idx, ev)
        # gradient phase: if total_steps > start_steps, with the previous generation's steps
        t0 = ev["t_start"]
        if t0 > learning_starts and n_grad:
            prev_steps = prev["t"] - prev["t_start"]
            expect(ev["trained"] == list(range(n_grad)), "the first n_grad members train", idx, ev)
            expect(ev["actor_steps_each"] == prev_steps, "actor steps = the previous generation's steps", idx, ev)
            expect(ev["critic_steps_each"] == prev_steps // n_grad, "critic steps = actor steps // n_grad", idx, ev)
            trained_gens += 1
        else:
            expect(ev["trained"] == [] and ev["critic_steps_each"] == 0, "no training before the threshold", idx, ev)
        for i in range(n):
            same = ev["member_digests"][i] == ev["sampled_digests"][i]
            expect(same != (i in ev["trained"]), f"member {i}: evaluated as sampled iff untrained", idx, ev)
        if cut:
            prev = ev
            continue
        # ranking and refit bookkeeping
        order = sorted(range(n), key=lambda i: (-f[i], i))
        expect(ev["order"] == order and ev["parents"] == order[:parents] and ev["elite"] == order[0],
               "ranking / parents / elite", idx, ev)
        damp = damp * damp_tau + (1 - damp_tau) * damp_limit
        expect(abs(ev["damp"] - damp) <= 1e-15 + 1e-12 * damp, f"damp {ev['damp']}, replay {damp}", idx, ev)
        tol = 1e-12 * ev["cov_max"]
        expect(ev["cov_min"] >= damp * (1 - 1e-9) and ev["cov_max"] + tol >= ev["cov_mean"] >= ev["cov_min"] - tol,
               "the variance is at least the damping", idx, ev)
        if antithetic and n % 2 == 0 and (n // 2 - elitism) > 0:
            expect(ev["antithetic_max_dev"] is not None and ev["antithetic_max_dev"] < 1e-9,
                   "antithetic pairs must sum to 2 mu", idx, ev)
        if elitism and prev is not None:
            expect(ev["sampled_digests"][-1] == prev["member_digests"][prev["elite"]],
                   "with elitism the last sample is the previous generation's best", idx, ev)
        prev = ev

    out = check_protocol(events, total_steps, test_every, lambda g: ("mu", -1), complete=complete)
    out["trained_generations"] = trained_gens
    return out


__all__ = ["ReplayError", "check_cemrl_log"]
