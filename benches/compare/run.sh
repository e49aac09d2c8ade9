#!/usr/bin/env bash
# Side-by-side env-steps/s of MPE2, VMAS, rally and rally from Python (rally_swarm) on the same
# machine in the same run, for
# `simple_tag`-sized scenes: GOOD good agents (rally: UAVs), 1 adversary (rally: the pursuer) and
# OBSTACLES obstacles. Builds the Python venv first (benches/compare/setup.sh, cached).
#   bash benches/compare/run.sh [GOOD] [OBSTACLES] [SECONDS]      (defaults 8 12 5)
# Env vars: BATCHES (VMAS batch sizes, default "1 64 256 1024 4096"); torch and rally run on one
# thread each, so the figures are per core.
set -euo pipefail
cd "$(dirname "$0")/../.."

GOOD="${1:-8}"
OBSTACLES="${2:-12}"
SECONDS_EACH="${3:-5}"
BATCHES="${BATCHES:-1 64 256 1024 4096}"
OUT="target/compare"
mkdir -p "$OUT"

VENV="$(bash benches/compare/setup.sh)"
echo "machine: $(uname -m), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)" | tee "$OUT/machine.txt"
echo "python: $("$VENV/bin/python" -c 'import torch, vmas, mpe2, sys; from importlib.metadata import version as v; print(sys.version.split()[0], "torch", torch.__version__, "vmas", v("vmas"), "mpe2", v("mpe2"))')" | tee -a "$OUT/machine.txt"

cargo bench --quiet --bench compare --no-run 2>/dev/null || cargo bench --bench compare --no-run
OMP_NUM_THREADS=1 "$VENV/bin/python" benches/compare/peers.py "$GOOD" 1 "$OBSTACLES" "$SECONDS_EACH" $BATCHES \
    | tee "$OUT/peers.jsonl"
RAYON_NUM_THREADS=1 cargo bench --quiet --bench compare -- compare --agents "$GOOD" --obstacles "$OBSTACLES" \
    --seconds "$SECONDS_EACH" | tee "$OUT/rally.jsonl"
# rally from Python (rally_swarm: the PettingZoo env and VecEnv at each batch, 1 and 2 threads).
(cd benches/compare && OMP_NUM_THREADS=1 "$VENV/bin/python" rally_py.py "$GOOD" "$OBSTACLES" "$SECONDS_EACH" $BATCHES) \
    | tee "$OUT/rally_py.jsonl"
"$VENV/bin/python" benches/compare/table.py "$OUT/peers.jsonl" "$OUT/rally.jsonl" "$OUT/rally_py.jsonl" | tee "$OUT/table.md"
