#!/usr/bin/env bash
# What the `local-llm` feature needs to build beyond the Rust toolchain and gcc: llama-cpp-sys-2
# compiles llama.cpp from source with cmake and generates its bindings with bindgen, which loads
# libclang. A new machine has neither; Debian has both. Used by tests/run.sh and .ci/run.
set -euo pipefail
if command -v cmake > /dev/null && ls /usr/lib/llvm-*/lib/libclang.so > /dev/null 2>&1; then
    exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "tests/build-deps.sh: installing cmake and libclang-dev (for llama.cpp)" >&2
$SUDO apt-get update -q > /dev/null
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q cmake libclang-dev > /dev/null
