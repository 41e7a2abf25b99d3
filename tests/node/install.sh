#!/usr/bin/env bash
# The Node clients of the suite (package.json, pinned in package-lock.json) from the npm registry,
# into tests/node/node_modules: the Foxglove WebSocket protocol's reference client
# (tests/test_live_view.py). .ci/run runs it; by hand: tests/node/install.sh. Needs node and npm
# (Node 18 or newer); about a second.
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v npm > /dev/null; then
    echo "tests/node/install.sh: needs node and npm (Debian: apt-get install nodejs npm)" >&2
    exit 1
fi
npm ci --no-audit --no-fund --loglevel=error
