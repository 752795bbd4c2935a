#!/usr/bin/env bash
# Runs every test of the bench on a fresh machine: installs what the tests need (socat, tmux, a headless
# Chromium, a pinned Python venv with pymavlink, MAVProxy, MAVSDK and mcap), checks formatting and clippy,
# builds the binaries the cross-process tests start, then runs the suite (the real-PX4 tests fly the PX4 SITL
# build PX4_SITL_BIN names, if any).
set -euo pipefail
cd "$(dirname "$0")/.."

# socat: cross-process pty pairs for the serial tests; tmux: a real terminal for the monitor's tests;
# chromium-headless-shell: the browser that shows the bench's report in its test.
missing=()
for tool in socat tmux chromium-headless-shell; do
    command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ]; then
        echo "test.sh: installing ${missing[*]}"
        apt-get update -qq && apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "test.sh: ${missing[*]} missing and this is not root: install them (apt-get install ${missing[*]})" >&2
        exit 1
    fi
fi

scripts/python-env.sh

cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo build --workspace --bins
cargo test --workspace --no-fail-fast "$@"
