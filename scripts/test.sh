#!/usr/bin/env bash
# Every test on a fresh machine: install system libraries and the independent test clients,
# build, run the whole workspace's tests.
# Tests build in the `ci` profile (Cargo.toml): dependencies as in release, the workspace's own
# crates less optimised and with debug assertions. The binaries the multi-process tests start
# and the test targets come from one cargo invocation, with the features `cargo test` resolves.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
bash scripts/setup-test-clients.sh
export OPENBLAS_NUM_THREADS=1
# A fresh clone gains nothing from incremental caches.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
cargo build --profile ci --workspace --bins --tests
cargo test --profile ci --workspace "$@"
