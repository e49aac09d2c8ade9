#!/usr/bin/env bash
# RMIX update throughput against pymarl-style QMIX in PyTorch, same sizes, same machine, one
# thread each: `cargo bench --bench rmix` (rally, candle) then benches/qmix_torch.py (torch from
# PyPI, in the venv of benches/compare/setup.sh, built once and cached).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="$(bash benches/compare/setup.sh)"
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=1 CANDLE_NUM_THREADS=1 cargo bench --bench rmix
OMP_NUM_THREADS=1 "$VENV/bin/python" benches/qmix_torch.py
