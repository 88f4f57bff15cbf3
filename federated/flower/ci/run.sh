#!/usr/bin/env bash
# Flower integration test (loopback only, bounded in time): installs flwr==1.42.0 into a
# venv under target/, finds the Rust fed-client and runs ci/integration.py.
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV="${FLWR_VENV:-target/flwr-venv}"
if ! "$VENV/bin/flwr" --version 2>/dev/null | grep -q "1.42.0"; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -r federated/flower/requirements.txt
fi
# The fed-client that the README's test command (`cargo test --workspace`) already built:
# asking that same command for it reuses its build. A plain `cargo build --example` resolves
# other features and rebuilds the Burn stack (5 min on CI).
BIN="$(cargo test --workspace --locked --no-run --message-format=json 2>/dev/null | python3 -c '
import json, sys
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "fed-client" and m.get("executable"):
        print(m["executable"])
')"
if [ -z "$BIN" ]; then
  echo "could not find the fed-client example in the cargo test build" >&2
  exit 1
fi
VENV="$(cd "$VENV" && pwd)"
export PATH="$VENV/bin:$PATH"
timeout 600 python federated/flower/ci/integration.py "$BIN"
