#!/usr/bin/env bash
# Flower integration test (loopback only, bounded in time): installs flwr==1.42.0 into a
# venv under target/, builds the Rust fed-client and runs ci/integration.py.
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV="${FLWR_VENV:-target/flwr-venv}"
if ! "$VENV/bin/flwr" --version 2>/dev/null | grep -q "1.42.0"; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -r federated/flower/requirements.txt
fi
cargo build --profile test --locked --example fed-client
VENV="$(cd "$VENV" && pwd)"
export PATH="$VENV/bin:$PATH"
timeout 600 python federated/flower/ci/integration.py target/debug/examples/fed-client
