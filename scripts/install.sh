#!/usr/bin/env bash
# Install terl_ray into the active Python environment (a virtualenv is recommended).
#
# torch on PyPI for Linux is a multi-GB CUDA build. On a machine without an NVIDIA GPU
# this script installs a CPU build of torch first, so the project's `torch>=2.3`
# requirement is already met and pip pulls no CUDA wheels. With a GPU (nvidia-smi works)
# or with TERL_TORCH=skip it leaves torch to pip, which takes the CUDA build.
#
# Every other package is pinned by constraints/py<major><minor>.txt (pip -c), so an install
# is the same set of versions every time and pip has no versions to backtrack over; the
# file leaves torch out (see above) and is made by scripts/update_constraints.sh. A Python
# without such a file installs unpinned, with a note.
#
#   scripts/install.sh            # the package and its runtime dependencies (pinned)
#   scripts/install.sh test       # ... plus the test tools (pytest)
#   scripts/install.sh --unpinned test     # newest versions pip finds, no constraints
#   TERL_UNPINNED=1 scripts/install.sh     # the same as --unpinned
#   TERL_CONSTRAINTS=my.txt scripts/install.sh   # another constraints file
#   TERL_TORCH_VERSION=2.13.0 scripts/install.sh   # CPU torch version to take
set -euo pipefail
cd "$(dirname "$0")/.."
unpinned="${TERL_UNPINNED:-0}"
if [ "${1:-}" = "--unpinned" ]; then
  unpinned=1
  shift
fi
extras="${1:-}"
PIP="python -m pip"
torch_version="${TERL_TORCH_VERSION:-2.13.0}"

pins=()
if [ "$unpinned" != "0" ]; then
  echo "install: unpinned (newest versions pip finds)"
else
  constraints="${TERL_CONSTRAINTS:-constraints/$(python -c 'import sys; print(f"py{sys.version_info[0]}{sys.version_info[1]}")').txt}"
  if [ -f "$constraints" ]; then
    echo "install: pinned by $constraints (scripts/install.sh --unpinned for the newest versions)"
    pins=(-c "$constraints")
  elif [ -n "${TERL_CONSTRAINTS:-}" ]; then
    echo "install: TERL_CONSTRAINTS=$constraints does not exist" >&2
    exit 2
  else
    echo "install: no $constraints for this Python: installing unpinned"
  fi
fi

if python -c "import torch" 2>/dev/null; then
  echo "install: torch $(python -c 'import torch; print(torch.__version__)') already present, keeping it"
elif [ "${TERL_TORCH:-}" = "skip" ] || { command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; }; then
  echo "install: GPU found (or TERL_TORCH=skip): torch comes from the default index"
else
  echo "install: no GPU: installing a CPU build of torch ${torch_version}"
  # 1) a CPU wheel already on this machine (pip's find-links), then its dependencies;
  # 2) else PyTorch's own CPU wheel index.
  if $PIP install --no-index --no-deps "torch==${torch_version}" >/dev/null 2>&1; then
    $PIP install "torch==${torch_version}" ${pins[@]+"${pins[@]}"}
  else
    $PIP install "torch==${torch_version}" ${pins[@]+"${pins[@]}"} --index-url https://download.pytorch.org/whl/cpu \
      --extra-index-url https://pypi.org/simple
  fi
fi

if [ -n "$extras" ]; then
  $PIP install -e ".[${extras}]" ${pins[@]+"${pins[@]}"}
else
  $PIP install -e . ${pins[@]+"${pins[@]}"}
fi
echo "install: done ($(python -c 'import torch, ray, gymnasium; print("torch", torch.__version__, "ray", ray.__version__, "gymnasium", gymnasium.__version__)'))"
