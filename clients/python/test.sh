#!/usr/bin/env bash
# Runs the Python client's tests against a real daemon: builds the binary, installs the package
# and pytest into a virtual environment under target/ (PyPI: iceoryx2 0.10.0, numpy, pytest).
set -euo pipefail
cd "$(dirname "$0")/../.."
# The binary as `cargo test` builds it (same features, so nothing is rebuilt after the tests).
cargo test --workspace --no-run --quiet
venv=target/pyvenv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check "./clients/python[test]"
target_dir=${CARGO_TARGET_DIR:-$PWD/target}
LATTICEDB_BIN="$target_dir/debug/latticedb" "$venv/bin/python" -m pytest -q clients/python/tests
