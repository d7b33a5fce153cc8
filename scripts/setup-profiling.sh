#!/usr/bin/env bash
# Installs the profilers the benchmarks' notes use (Debian/Ubuntu): perf (`linux-perf`) and
# valgrind (callgrind). Idempotent; a no-op when both are present. In a VM without a virtual
# PMU, `perf stat -e instructions true` prints "<not supported>": sample with
# `perf record -e cpu-clock` instead.
set -euo pipefail
missing=()
dpkg -s linux-perf >/dev/null 2>&1 || missing+=(linux-perf)
dpkg -s valgrind >/dev/null 2>&1 || missing+=(valgrind)
if [ ${#missing[@]} -gt 0 ]; then
  echo "resmon profiling setup: installing ${missing[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
perf stat -e instructions true 2>&1 | grep -E "instructions" || true
