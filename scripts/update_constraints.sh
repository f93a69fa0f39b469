#!/usr/bin/env bash
# Regenerate the pinned constraints that scripts/install.sh uses by default.
#
#   scripts/update_constraints.sh            # writes constraints/py<major><minor>.txt
#   TERL_VENV=/tmp/x scripts/update_constraints.sh   # where the throw-away venv goes
#   TERL_VENV=/tmp/x scripts/update_constraints.sh --reuse   # re-filter that venv, no install
#
# It makes a fresh virtual environment with the python3 on PATH, runs an *unpinned*
# `scripts/install.sh test,bench` in it (so the CPU torch step runs exactly as a user's
# install does), then writes `pip freeze` filtered to what the project needs:
#   - the dependency closure of terl_ray's requirements, all extras included, walked
#     through the installed metadata;
#   - minus terl_ray itself and torch, and minus the packages that only torch needs
#     (sympy, mpmath, networkx, ...): scripts/install.sh installs torch on its own (the
#     CPU build 2.13.0 without a GPU, PyPI's CUDA build with one), so the pins must
#     never choose a torch build or hold back what a newer CUDA torch asks for.
# Run it on the oldest Python you support for each file you keep; review the diff.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"
venv="${TERL_VENV:-$(mktemp -d /tmp/terl-constraints.XXXXXX)/venv}"
py="${PYTHON:-python3}"
tag="$("$py" -c 'import sys; print(f"py{sys.version_info[0]}{sys.version_info[1]}")')"
out="constraints/${tag}.txt"

if [ "${1:-}" = "--reuse" ]; then
  # shellcheck disable=SC1091
  . "$venv/bin/activate"
else
  rm -rf "$venv"
  "$py" -m venv "$venv"
  # shellcheck disable=SC1091
  . "$venv/bin/activate"
  scripts/install.sh --unpinned test,bench
fi

mkdir -p constraints
python - "$out" <<'PY'
import re
import sys
from importlib import metadata

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

out = sys.argv[1]
SKIP = {"terl-ray", "torch"}                      # installed by scripts/install.sh itself
dists = {canonicalize_name(d.metadata["Name"]): d for d in metadata.distributions()}


def requires(name: str, extras: set[str]) -> list[tuple[str, set[str]]]:
    """Installed requirements of `name` with `extras`, markers evaluated here."""
    res = []
    for line in dists[name].requires or []:
        req = Requirement(line)
        if req.marker is not None and not any(
                req.marker.evaluate({"extra": e}) for e in (extras or {""})):
            continue
        res.append((canonicalize_name(req.name), set(req.extras)))
    return res


root_extras = set(dists["terl-ray"].metadata.get_all("Provides-Extra") or [])
seen: dict[str, set[str]] = {}
todo = [("terl-ray", root_extras)]
while todo:
    name, extras = todo.pop()
    if name not in dists:              # an extra's requirement this platform does not take
        continue
    if name in seen and extras <= seen[name]:
        continue
    seen[name] = seen.get(name, set()) | extras
    if name == "torch":                # torch's own subtree is torch's business
        continue
    todo.extend(requires(name, seen[name]))

pins = sorted((n, dists[n].version) for n in seen if n not in SKIP)
import platform

head = [
    "# Pinned versions for scripts/install.sh (pip -c); regenerate with scripts/update_constraints.sh.",
    f"# Made on Python {platform.python_version()} ({platform.machine()}) from an unpinned install of",
    "# terl_ray with all extras: its dependency closure minus terl_ray, torch and what only torch",
    "# needs (torch is installed by scripts/install.sh: CPU 2.13.0 without a GPU, PyPI's with one).",
]
with open(out, "w") as fh:
    fh.write("\n".join(head) + "\n")
    fh.writelines(f"{n}=={v}\n" for n, v in pins)
print(f"update_constraints: wrote {out} ({len(pins)} pins)")
PY
echo "update_constraints: torch in that venv: $(python -c 'import torch; print(torch.__version__)')"
