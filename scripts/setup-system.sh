#!/usr/bin/env bash
# Installs the system libraries resmon links against (Debian/Ubuntu): OpenBLAS for clarabel's
# SDP cones; and iproute2's `ip`, with which `resmon run --hosts` makes its simulated hosts
# (network namespaces). Idempotent; a no-op when everything is present.
set -euo pipefail
missing=()
dpkg -s libopenblas-dev >/dev/null 2>&1 || missing+=(libopenblas-dev)
dpkg -s pkg-config >/dev/null 2>&1 || missing+=(pkg-config)
dpkg -s iproute2 >/dev/null 2>&1 || missing+=(iproute2)
if [ ${#missing[@]} -gt 0 ]; then
  echo "resmon setup: installing ${missing[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
