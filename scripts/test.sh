#!/usr/bin/env bash
# Every test on a fresh machine: install system libraries, build, run the whole workspace's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
export OPENBLAS_NUM_THREADS=1
# A fresh clone gains nothing from incremental caches; they are a third of its target dir.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
cargo build --workspace --bins
cargo test --workspace "$@"
