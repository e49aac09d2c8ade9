#!/usr/bin/env bash
# Builds (once) the one Python venv with torch that the Python face's tests (tests/python.sh: the
# rally_swarm wheel, PettingZoo's API tests, Ray RLlib) and the comparison with MPE2 and VMAS
# (benches/compare) and the distillation loop with LLaMA-Factory (tests/distill-smoke.sh,
# benches/distill.sh: llamafactory-cli, transformers' GGUF loader via gguf) share, and prints its
# path on stdout. It lives under ~/.cache/rally-py/ keyed by the versions, so a machine that
# keeps it builds it once (2.5-8 min from PyPI, ~7 GB). torch comes from PyPI, which also pulls its
# CUDA runtime wheels (~3 GB; installed, never used on this CPU machine).
set -euo pipefail

TORCH_VERSION="2.15.0"
RAY_VERSION="2.52.1"
MPE2_VERSION="1.2.0"
VMAS_VERSION="1.5.2"
PETTINGZOO_VERSION="1.25.0"
GYMNASIUM_VERSION="1.1.1"   # the version ray[rllib] 2.52.1 pins
NUMPY_VERSION="2.2.6"
PYTEST_VERSION="8.4.2"
# LLaMA-Factory and the stack under it (llamafactory 0.9.5 caps each at these versions; pinned so
# a rebuild trains the same way). gguf: transformers' GGUF loader (benches/distill/gguf_to_hf.py).
LLAMAFACTORY_VERSION="0.9.5"
TRANSFORMERS_VERSION="5.6.0"
PEFT_VERSION="0.18.1"
TRL_VERSION="0.24.0"
DATASETS_VERSION="4.0.0"
ACCELERATE_VERSION="1.11.0"
GGUF_VERSION="0.19.0"
MATURIN_VERSION="1.9.6"
PYTHON="${PYTHON:-python3}"
PY_TAG="$("$PYTHON" -c 'import sys; print(f"py{sys.version_info[0]}{sys.version_info[1]}")')"
VENV="${RALLY_PY_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/rally-py/torch-${TORCH_VERSION}-ray-${RAY_VERSION}-pz-${PETTINGZOO_VERSION}-mpe2-${MPE2_VERSION}-vmas-${VMAS_VERSION}-lf-${LLAMAFACTORY_VERSION}-${PY_TAG}}"

if [ ! -f "$VENV/.ready" ]; then
    echo "tests/py-venv.sh: building the venv in $VENV (first run: a few minutes, ~7 GB)" >&2
    rm -rf "$VENV"
    mkdir -p "$(dirname "$VENV")"
    "$PYTHON" -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --upgrade pip >&2
    "$VENV/bin/pip" install --quiet "torch==${TORCH_VERSION}" "ray[rllib]==${RAY_VERSION}" \
        "mpe2==${MPE2_VERSION}" "vmas==${VMAS_VERSION}" "pettingzoo==${PETTINGZOO_VERSION}" \
        "gymnasium==${GYMNASIUM_VERSION}" "numpy==${NUMPY_VERSION}" "pytest==${PYTEST_VERSION}" \
        "maturin==${MATURIN_VERSION}" "llamafactory==${LLAMAFACTORY_VERSION}" \
        "transformers==${TRANSFORMERS_VERSION}" "peft==${PEFT_VERSION}" "trl==${TRL_VERSION}" \
        "datasets==${DATASETS_VERSION}" "accelerate==${ACCELERATE_VERSION}" "gguf==${GGUF_VERSION}" >&2
    touch "$VENV/.ready"
fi
echo "$VENV"
