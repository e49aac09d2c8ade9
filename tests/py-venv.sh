#!/usr/bin/env bash
# Builds (once) the one Python venv with torch that the Python face's tests (tests/python.sh: the
# rally_swarm wheel, PettingZoo's API tests, Ray RLlib) and the comparison with MPE2 and VMAS
# (benches/compare) share, and prints its path on stdout. It lives under ~/.cache/rally-py/
# keyed by the versions, so a machine that keeps it builds it once. torch comes from PyPI, which
# also pulls its CUDA runtime wheels (~3 GB; installed, never used on this CPU machine).
set -euo pipefail

TORCH_VERSION="2.15.0"
RAY_VERSION="2.52.1"
MPE2_VERSION="1.2.0"
VMAS_VERSION="1.5.2"
PETTINGZOO_VERSION="1.25.0"
GYMNASIUM_VERSION="1.1.1"   # the version ray[rllib] 2.52.1 pins
NUMPY_VERSION="2.2.6"
PYTEST_VERSION="8.4.2"
MATURIN_VERSION="1.9.6"
PYTHON="${PYTHON:-python3}"
PY_TAG="$("$PYTHON" -c 'import sys; print(f"py{sys.version_info[0]}{sys.version_info[1]}")')"
VENV="${RALLY_PY_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/rally-py/torch-${TORCH_VERSION}-ray-${RAY_VERSION}-pz-${PETTINGZOO_VERSION}-mpe2-${MPE2_VERSION}-vmas-${VMAS_VERSION}-${PY_TAG}}"

if [ ! -f "$VENV/.ready" ]; then
    echo "tests/py-venv.sh: building the venv in $VENV (first run: a few minutes, ~6 GB)" >&2
    rm -rf "$VENV"
    mkdir -p "$(dirname "$VENV")"
    "$PYTHON" -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --upgrade pip >&2
    "$VENV/bin/pip" install --quiet "torch==${TORCH_VERSION}" "ray[rllib]==${RAY_VERSION}" \
        "mpe2==${MPE2_VERSION}" "vmas==${VMAS_VERSION}" "pettingzoo==${PETTINGZOO_VERSION}" \
        "gymnasium==${GYMNASIUM_VERSION}" "numpy==${NUMPY_VERSION}" "pytest==${PYTEST_VERSION}" \
        "maturin==${MATURIN_VERSION}" >&2
    touch "$VENV/.ready"
fi
echo "$VENV"
