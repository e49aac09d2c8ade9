#!/usr/bin/env bash
# Prints the directory where cargo puts this workspace's build output: `cargo metadata`'s
# `target_directory`, which honours CARGO_TARGET_DIR, `build.target-dir` in .cargo/config.toml
# and the like (the scripts find the release binary at "$(bash tests/target-dir.sh)/release/rally",
# not at a hard-coded target/). No dependency is resolved or fetched (--no-deps, --offline).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo metadata --format-version 1 --no-deps --offline \
    | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])'
