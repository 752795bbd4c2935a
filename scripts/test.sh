#!/usr/bin/env bash
# Runs every test of the bench on a fresh machine: installs what the tests need (socat, a pinned Python venv
# with pymavlink, MAVProxy and mcap), checks formatting and clippy, builds the binaries the cross-process tests
# start, then runs the suite.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v socat >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ]; then
        echo "test.sh: installing socat (cross-process pty pairs for the serial tests)"
        apt-get update -qq && apt-get install -y -qq socat >/dev/null
    else
        echo "test.sh: socat is missing and this is not root: install it (apt-get install socat)" >&2
        exit 1
    fi
fi

scripts/python-env.sh

cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo build --workspace --bins
cargo test --workspace --no-fail-fast "$@"
