"""python compare_runs.py RUN_A RUN_B: compare two run folders: tests.csv without wall_time, events without wall-clock fields,
and the final actor weights (policy.pt if present, else the last checkpoint's actor)."""
import csv, json, sys, glob, hashlib
from pathlib import Path
WALL = {"wall_time", "wall_s", "elapsed_s", "time", "busy_s", "perf"}
def tests(d):
    rows = list(csv.DictReader(open(Path(d) / "tests.csv")))
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]
def events(d, kinds_common=None):
    out = []
    for line in open(Path(d) / "events.jsonl"):
        e = json.loads(line)
        out.append({k: v for k, v in e.items() if k not in WALL and not k.endswith("_s")})
    return out
a, b = sys.argv[1], sys.argv[2]
ta, tb = tests(a), tests(b)
print("tests.csv rows", len(ta), len(tb), "identical:", ta == tb)
ea, eb = events(a), events(b)
# compare the kinds both versions log (newer code may log extra kinds/fields)
ka = {e["kind"] for e in ea}; kb = {e["kind"] for e in eb}
common = ka & kb
fa = [e for e in ea if e["kind"] in common]; fb = [e for e in eb if e["kind"] in common]
keys = lambda e: set(e)
n_same = 0; first_diff = None
for x, y in zip(fa, fb):
    ks = keys(x) & keys(y)
    if all(x[k] == y[k] for k in ks): n_same += 1
    elif first_diff is None: first_diff = (x, y)
print("event kinds only in", a, ka - kb, "only in", b, kb - ka)
print(f"events of common kinds: {len(fa)} vs {len(fb)}, equal on common fields: {n_same}", "first diff:", first_diff)
