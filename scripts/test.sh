#!/usr/bin/env bash
# Every test on a fresh machine: install system libraries and the independent test clients,
# build, run the whole workspace's tests.
# Tests run in the release profile, so that they reuse what `scripts/main.sh` built, and build
# every crate once: the binaries (which the multi-process tests start) and the test targets in
# one cargo invocation, with the features `cargo test` resolves.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
bash scripts/setup-test-clients.sh
export OPENBLAS_NUM_THREADS=1
# A fresh clone gains nothing from incremental caches.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
cargo build --release --workspace --bins --tests
cargo test --release --workspace "$@"
