#!/usr/bin/env bash
# Builds (once) the Python venv the comparison needs: MPE2 (PettingZoo) and VMAS with torch.
# The venv lives under ~/.cache/rally-compare/ keyed by the versions, so a machine that keeps it
# builds it once. torch comes from PyTorch's CPU index when that is reachable (a ~200 MB wheel),
# else from PyPI (which also pulls the CUDA runtime wheels; they are installed but never used).
# Prints the venv's path on stdout.
set -euo pipefail

MPE2_VERSION="${MPE2_VERSION:-1.2.0}"
VMAS_VERSION="${VMAS_VERSION:-1.5.2}"
PYTHON="${PYTHON:-python3}"
PY_TAG="$("$PYTHON" -c 'import sys; print(f"py{sys.version_info[0]}{sys.version_info[1]}")')"
VENV="${RALLY_COMPARE_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/rally-compare/mpe2-${MPE2_VERSION}-vmas-${VMAS_VERSION}-${PY_TAG}}"

if [ ! -f "$VENV/.ready" ]; then
    echo "benches/compare/setup.sh: building the venv in $VENV" >&2
    rm -rf "$VENV"
    mkdir -p "$(dirname "$VENV")"
    "$PYTHON" -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --upgrade pip >&2
    CPU_INDEX="https://download.pytorch.org/whl/cpu"
    if "$VENV/bin/python" -c "import urllib.request; urllib.request.urlopen('$CPU_INDEX/', timeout=10)" 2>/dev/null; then
        echo "benches/compare/setup.sh: torch from the CPU index" >&2
        "$VENV/bin/pip" install --quiet --index-url "$CPU_INDEX" torch >&2
    else
        echo "benches/compare/setup.sh: CPU index unreachable, torch from PyPI" >&2
        "$VENV/bin/pip" install --quiet torch >&2
    fi
    "$VENV/bin/pip" install --quiet "mpe2==${MPE2_VERSION}" "vmas==${VMAS_VERSION}" >&2
    touch "$VENV/.ready"
fi
echo "$VENV"
