#!/usr/bin/env bash
# Installs the independent clients the tests check resmon's Foxglove output with, inside the
# repository (nothing system-wide): Python's `mcap` reader with its protobuf decoder in a virtual
# environment at target/test-clients/venv, and Foxglove's WebSocket client (`@foxglove/ws-protocol`)
# with `ws` and `protobufjs` in tests/clients/node_modules, at the versions of its lock file.
# Idempotent; a no-op when both are present.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/test-clients/venv
if ! "$venv/bin/python" -c 'import mcap, mcap_protobuf' 2>/dev/null; then
  echo "resmon setup: installing the Python test clients into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r tests/clients/requirements.txt
fi
if [ ! -f tests/clients/node_modules/.package-lock.json ] || [ tests/clients/package-lock.json -nt tests/clients/node_modules/.package-lock.json ]; then
  echo "resmon setup: installing the Node test clients into tests/clients/node_modules" >&2
  (cd tests/clients && npm ci --no-audit --no-fund --loglevel=error)
fi
