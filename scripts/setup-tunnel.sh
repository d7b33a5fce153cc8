#!/usr/bin/env bash
# Installs iceoryx2's zenoh link tunnel (crate iceoryx2-integrations-zenoh-link-tunnel-cli 0.10.0,
# binary iox2-link-tunnel-zenoh) into target/tools/bin: multi-host runs (`resmon run --hosts`,
# `resmon host`) start one per host, and their tests need it. Built from crates.io with its own
# lock file; idempotent, a no-op when that version is installed.
set -euo pipefail
cd "$(dirname "$0")/.."
root=target/tools
bin="$root/bin/iox2-link-tunnel-zenoh"
if [ -x "$bin" ] && "$bin" --version 2>/dev/null | grep -qx "iox2 link tunnel zenoh 0.10.0"; then
  exit 0
fi
echo "resmon setup: building iceoryx2's zenoh link tunnel into $root (once; several minutes)" >&2
CARGO_TARGET_DIR=target/tools-build cargo install --locked --root "$root" \
  iceoryx2-integrations-zenoh-link-tunnel-cli --version 0.10.0
