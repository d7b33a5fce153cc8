#!/usr/bin/env bash
# The main job on a fresh machine: install system libraries, build the single-host binaries, and
# run the paper's experiment end to end on the embedded default scenario. Extra arguments go to
# `resmon`. The zenoh link tunnel of `resmon run --hosts` is built by `scripts/test.sh`, or alone
# with `cargo build --release -p tunnel`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-system.sh
cargo build --release --bins -p deploy -p process_sim -p robot_agent -p base_station -p recorder
# clarabel's dense blocks are small: threaded OpenBLAS only adds contention.
export OPENBLAS_NUM_THREADS=1
if [ $# -eq 0 ]; then set -- run; fi
exec target/release/resmon "$@"
