#!/usr/bin/env bash
# Flower integration test (loopback only, bounded in time): installs flwr==1.42.0 into a
# venv under target/, finds the Rust fed-client and runs ci/integration.py.
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV="${FLWR_VENV:-target/flwr-venv}"
if ! "$VENV/bin/flwr" --version 2>/dev/null | grep -q "1.42.0" || ! "$VENV/bin/python" -c "import pytest" 2>/dev/null; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -r federated/flower/requirements.txt
fi
# The fed-client binary (crate oct-fed-client) that the README's test command
# (`cargo test --workspace`) builds for its own integration test: a stable path. Asking the
# same command again reuses that build (a plain `cargo build` resolves other features and
# rebuilds the Burn stack).
cargo test --workspace --locked --no-run >/dev/null 2>&1 || cargo test --workspace --locked --no-run
TARGET="${CARGO_TARGET_DIR:-target}"
case "$TARGET" in /*) ;; *) TARGET="$(pwd)/$TARGET" ;; esac
BIN="$TARGET/debug/fed-client"
if [ ! -x "$BIN" ]; then
  echo "no fed-client at $BIN after the test build" >&2
  exit 1
fi
VENV="$(cd "$VENV" && pwd)"
export PATH="$VENV/bin:$PATH"
# The server's update checks and its FedAvg against the Rust one, without a network.
FED_CLIENT="$BIN" timeout 300 python -m pytest -q -p no:cacheprovider federated/flower/tests
timeout 600 python federated/flower/ci/integration.py "$BIN"
