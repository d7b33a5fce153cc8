#!/usr/bin/env bash
# Every test on a fresh machine: install system libraries, build, run the whole workspace's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
export OPENBLAS_NUM_THREADS=1
cargo build --workspace --bins
cargo test --workspace "$@"
