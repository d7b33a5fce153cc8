#!/usr/bin/env bash
# Installs the profilers the benchmarks' notes use (Debian/Ubuntu): perf (`linux-perf`) and
# valgrind (callgrind). Idempotent; a no-op when both are present. In a VM without a virtual
# PMU, `perf stat -e instructions true` prints "<not supported>": sample with
# `perf record -e cpu-clock` instead.
set -euo pipefail
bash "$(dirname "$0")/apt-install.sh" "profiling setup" linux-perf valgrind
perf stat -e instructions true 2>&1 | grep -E "instructions" || true
