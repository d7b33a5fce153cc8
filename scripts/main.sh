#!/usr/bin/env bash
# The main job on a fresh machine: install system libraries, build, and run the paper's
# experiment end to end on the embedded default scenario. Extra arguments go to `resmon`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
cargo build --release --workspace --bins
# clarabel's dense blocks are small: threaded OpenBLAS only adds contention.
export OPENBLAS_NUM_THREADS=1
if [ $# -eq 0 ]; then set -- run; fi
exec target/release/resmon "$@"
