#!/usr/bin/env bash
# Builds the Python wheel offline (maturin from pip) into a fresh venv and runs the pytest
# suite. Called by .ci/run after `cargo test --workspace`: the wheel is built with the dev
# profile, whose settings equal the test build's, so it reuses every compiled dependency and
# only compiles PyO3, numpy and oct-py.
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=target/py-venv
WHEELS=target/wheels
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
fi
"$VENV/bin/pip" install -q --disable-pip-version-check maturin==1.16.0 numpy==2.4.6 pytest==9.2.0
rm -rf "$WHEELS"
"$VENV/bin/maturin" build --manifest-path oct-py/Cargo.toml --profile dev --locked -o "$WHEELS"
"$VENV/bin/pip" install -q --disable-pip-version-check --force-reinstall --no-deps "$WHEELS"/endoscopic_oct-*.whl
cd oct-py
"../$VENV/bin/python" -m pytest -q tests
