#!/usr/bin/env bash
# The Python venv of the comparison: the one torch venv shared with the Python face's tests
# (tests/py-venv.sh: torch, MPE2 (PettingZoo), VMAS, Ray, cached under ~/.cache/rally-py/), with
# the rally_swarm wheel of this checkout installed into it. Prints the venv's path on stdout.
set -euo pipefail
cd "$(dirname "$0")/../.."

VENV="$(bash tests/py-venv.sh)"
PATH="$VENV/bin:$PATH" "$VENV/bin/pip" install --quiet --no-build-isolation --no-deps --force-reinstall ./python >&2
echo "$VENV"
