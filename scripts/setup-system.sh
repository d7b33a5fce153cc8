#!/usr/bin/env bash
# Installs the system libraries resmon links against (Debian/Ubuntu): OpenBLAS for clarabel's
# SDP cones; and iproute2's `ip`, with which `resmon run --hosts` makes its simulated hosts
# (network namespaces). Idempotent; a no-op when everything is present.
set -euo pipefail
bash "$(dirname "$0")/apt-install.sh" setup libopenblas-dev pkg-config iproute2
