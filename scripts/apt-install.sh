#!/usr/bin/env bash
# Installs those of the Debian packages named that are missing (apt-get, with sudo unless root).
# Usage: apt-install.sh WHAT PACKAGE...  (WHAT names the set-up in the message).
set -euo pipefail
what=$1
shift
missing=()
for p in "$@"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "resmon $what: installing ${missing[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
