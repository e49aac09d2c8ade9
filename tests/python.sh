#!/usr/bin/env bash
# The Python face (python/, the `rally_swarm` package): builds the wheel from this checkout with
# maturin (PyO3, abi3) into the shared torch venv (tests/py-venv.sh, cached), installs it, and
# runs its pytest suite: PettingZoo's own parallel_api_test and parallel_seed_test, the Python
# episode against the CLI's results.json for the same seed, VecEnv against single environments,
# bad input as ValueError, rendering, and Ray RLlib training shared-parameter PPO on it. The
# wheel is rebuilt every run (cargo's incremental build in target/ makes that quick).
set -euo pipefail
cd "$(dirname "$0")/.."

VENV="$(bash tests/py-venv.sh)"

# The wheel, as a user gets it with `pip install ./python` (no build isolation: the venv's
# maturin, so nothing is fetched at test time).
PATH="$VENV/bin:$PATH" "$VENV/bin/pip" install --quiet --no-build-isolation --no-deps --force-reinstall ./python
# The CLI the episode test compares with (a no-op after tests/run.sh built it).
cargo build --release --features local-llm --bin rally
# RALLY_REQUIRE_RLLIB: the RLlib test fails, rather than skips, if ray cannot be imported.
RALLY_REQUIRE_RLLIB=1 RALLY_BIN="$(bash tests/target-dir.sh)/release/rally" "$VENV/bin/python" -m pytest -q python/tests "$@"
