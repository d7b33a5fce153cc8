#!/usr/bin/env bash
# Every test on a fresh machine: install system libraries and the zenoh link tunnel, build, run
# the whole workspace's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
# The zenoh link tunnel of the multi-host tests (built once, into target/tools).
bash scripts/setup-tunnel.sh
export OPENBLAS_NUM_THREADS=1
cargo build --workspace --bins
cargo test --workspace "$@"
