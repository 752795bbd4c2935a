#!/usr/bin/env bash
# Creates (or refreshes) the pinned Python venv at .venv/ in the repository root from scripts/requirements.txt.
# Idempotent: does nothing when the venv already matches the requirements. Usage: scripts/python-env.sh
# The requirements are installed without their declared dependencies: the file pins the complete set.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
requirements="$root/scripts/requirements.txt"
stamp="$venv/.requirements.sha256"
python="${PYTHON:-python3}"

want="$(sha256sum "$requirements" | cut -d' ' -f1)"
if [[ -x "$venv/bin/python" && -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
    echo "python-env: $venv is up to date"
    exit 0
fi

if ! "$python" -c 'import sys; sys.exit(sys.version_info < (3, 9))' 2>/dev/null; then
    echo "python-env: need Python >= 3.9 as '$python' (set PYTHON=...)" >&2
    exit 1
fi
if [[ ! -x "$venv/bin/python" ]]; then
    echo "python-env: creating $venv"
    "$python" -m venv "$venv" || {
        echo "python-env: '$python -m venv' failed; on Debian/Ubuntu install python3-venv" >&2
        exit 1
    }
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
# --no-deps: requirements.txt is the complete, pinned set (MAVProxy's declared GUI dependencies stay out).
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -r "$requirements"
# What the tests use must import and run, or the venv is not marked up to date.
"$venv/bin/python" -c 'import pymavlink.mavutil, mcap.reader, zstandard, serial, websockets, google.protobuf.message_factory' || {
    echo "python-env: an installed package does not import (see above)" >&2
    exit 1
}
# MAVSDK's native library must load here (the wheel bundles it; a libc or CPU it was not built for fails now).
"$venv/bin/python" -c '
from mavsdk.mavsdk import Configuration, Mavsdk
from mavsdk.component_type import ComponentType
Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)).version()
' 2>/dev/null || {
    echo "python-env: MAVSDK's native library does not load (see above)" >&2
    exit 1
}
"$venv/bin/mavproxy.py" --version >/dev/null || {
    echo "python-env: mavproxy.py does not run (see above)" >&2
    exit 1
}
echo "$want" > "$stamp"
echo "python-env: installed $(grep -cvE '^\s*(#|$)' "$requirements") pinned packages into $venv"
