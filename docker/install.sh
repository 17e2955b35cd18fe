#!/usr/bin/env bash
# The image's install steps, kept here so CI runs them too (no Docker engine runs in CI).
#   docker/install.sh [PROJECT_DIR] [EXTRAS]    e.g.  docker/install.sh /app     or   docker/install.sh . test
# With the rl extra among EXTRAS (docker/install.sh /app rl), torch is installed first as its CPU build from
# TORCH_INDEX_URL (default PyTorch's CPU wheel index; a mirror of it works too), so the extra's torch>=2.2 is
# already met and pip never pulls the multi-GB CUDA build; the install fails if a CUDA torch ends up there.
# PYTHON selects the interpreter (default python3); SUMO comes from PyPI wheels. From apt (Debian) only a virtual
# X display for sumo-gui (`xvfb-run ringsumo watch`, tests/test_watch.py), skipped when Xvfb is there already.
set -euo pipefail
project="${1:-.}"
extras="${2:-}"
py="${PYTHON:-python3}"
spec="$project"
[ -n "$extras" ] && spec="$project[$extras]"
if ! command -v Xvfb >/dev/null || ! command -v xauth >/dev/null; then
    # Xvfb and xvfb-run's xauth; the X and OpenGL libraries the wheel's sumo-gui loads from the system, with
    # Mesa's software renderer (without it Xvfb has no GLX and sumo-gui no view)
    sudo=""
    [ "$(id -u)" -ne 0 ] && sudo="sudo"
    $sudo apt-get update -qq
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        xvfb xauth libgl1 libglx-mesa0 libgl1-mesa-dri libxext6 libxrender1 >/dev/null
fi
"$py" -m pip install --no-cache-dir --upgrade pip >/dev/null
rl=0
[[ ",$extras," == *",rl,"* ]] && rl=1
if [ "$rl" = 1 ]; then
    "$py" -m pip install --no-cache-dir torch --index-url "${TORCH_INDEX_URL:-https://download.pytorch.org/whl/cpu}"
fi
"$py" -m pip install --no-cache-dir "$spec"
if [ "$rl" = 1 ]; then
    "$py" -c 'import sys, torch; sys.exit(f"torch {torch.__version__} is a CUDA build" if torch.version.cuda else 0)'
fi
# smoke check: the console script, numpy/scipy, and SUMO's wheel, netconvert and libsumo all load
"$py" - <<'PY'
import libsumo, sumo, numpy, scipy, matplotlib  # noqa: F401
from ringsumo.sumo.netgen import binary
from ringsumo.sumo.runner import check_version
print("ringsumo install ok: SUMO", ".".join(map(str, check_version())), "netconvert at", binary("netconvert"))
PY
# compile every kernel once into numba's disk cache, two processes side by side (the cold compile: the tests
# call them all; a user's plain `ringsumo warm` compiles only what simulate and validate run). RINGSUMO_NO_WARM=1
# leaves it to the caller (.ci/run runs it beside another install)
if [ -z "${RINGSUMO_NO_WARM:-}" ]; then
    (cd "$project" && "$py" -m ringsumo warm --all)
fi
